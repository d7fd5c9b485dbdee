"""Segregation and flow measures, computed in JAX from a state (MODEL.md "Measures").

All functions are pure and jittable; :func:`measure_all` bundles them into one
compiled call per recorded time.  Species 0 is small, the last species is big;
``b`` is the nominal size ratio d_big/d_small.

Readings where the paper is ambiguous (also in docs/model.md):

* **S_a** (Eq. 6): slices of width ``w = 2.5`` normal to the axis;
  S_a = sum_q |b^3 n_b(q) - n_s(q)| / sum_q (b^3 n_b(q) + n_s(q)), 0 mixed, 1 fully banded.
* **S_r** (Eq. 7): r is the distance from the axis parallel to z through the bed's
  centre of mass (mass-weighted, m ~ d^3: a big particle weighs 5.8 small ones);
  S_r = (<r_b> - <r_s>) / <r>, the means over particles (unweighted).  Positive: a
  core of small particles.
* **Noise floors**: ``S_a_mixed`` and ``S_r_mixed`` are S_a and S_r of the same
  positions with the species labels shuffled (mean of 4 shuffles): the level a fully
  mixed bed of this size shows, against which segregation is judged.
* **Free surface**: the cross section (x, y) is cut into columns of width 1 and the
  drum length into axial slabs of width 2.5; the height of a (column, slab) cell is
  its highest particle top (y + d/2), and the surface height of a column is the
  median over its occupied slabs (one bouncing particle moves one slab, not the
  column; the maximum over the whole length was biased up by about a diameter).
  A line y = a x + c is fitted to the inner 2/3 (in x) of the occupied columns.
  The dynamic angle of repose is atan(|a|).
* **Radial profile**: slices parallel to that surface line, of width ``w``, by depth
  below it; only particles in a slab normal to the surface, centred on the bed's
  centre of mass and as wide as the fitted inner 2/3, are counted; volume-weighted
  big fraction per slice (NaN where empty).
* **Bands**: the axial big-volume fraction phi(q), smoothed over three slices, is
  classed big-rich (phi > 1/2 + delta), small-rich (phi < 1/2 - delta) or undecided;
  undecided slices take the class of the previous decided slice; the band count is
  the number of runs of equal class (both kinds counted).  delta = 0.15.  A mixed
  bed, whose phi stays within the dead zone, has 0 bands.
* **One species only** (a bed without big or without small particles): S_a, S_r and their
  mixed levels are NaN and the band count is -1: segregation is undefined there, not perfect.
* **Flowing-layer speed**: mean speed of the particles in the slab within ``w`` of
  the surface.
"""
from __future__ import annotations

import math

import numpy as np
import jax
import jax.numpy as jnp

from .precision import x64

SLICE = 2.5
BAND_DELTA = 0.15


def _big_small(species, n_species):
    big = species == (n_species - 1)
    small = species == 0
    return big, small


@x64
def axial_counts(z, species, L, n_species=2, width=SLICE, periodic=False):
    """(n_b(q), n_s(q)) in slices of ``width`` along z (q = 0 .. nq-1)."""
    nq = max(int(round(L / width)), 1)
    q = jnp.clip(jnp.floor(z / (L / nq)).astype(jnp.int32), 0, nq - 1)
    if periodic:
        q = jnp.mod(jnp.floor(jnp.mod(z, L) / (L / nq)).astype(jnp.int32), nq)
    big, small = _big_small(species, n_species)
    nb = jax.ops.segment_sum(big.astype(z.dtype), q, nq)
    ns = jax.ops.segment_sum(small.astype(z.dtype), q, nq)
    return nb, ns


@x64
def axial_segregation(z, species, L, b, n_species=2, width=SLICE, periodic=False):
    """S_a, Eq. 6 (MODEL.md reading)."""
    nb, ns = axial_counts(z, species, L, n_species, width, periodic)
    b3 = b ** 3
    den = jnp.sum(b3 * nb + ns)
    sa = jnp.sum(jnp.abs(b3 * nb - ns)) / jnp.maximum(den, 1e-30)
    # one species only: segregation is undefined, not perfect
    return jnp.where((jnp.sum(nb) > 0) & (jnp.sum(ns) > 0), sa, jnp.nan)


@x64
def axial_profile(z, diameter, species, L, n_species=2, width=SLICE, periodic=False):
    """Volume-weighted big fraction per axial slice (NaN where a slice is empty)."""
    nq = max(int(round(L / width)), 1)
    zz = jnp.mod(z, L) if periodic else z
    q = jnp.clip(jnp.floor(zz / (L / nq)).astype(jnp.int32), 0, nq - 1)
    big, small = _big_small(species, n_species)
    v = diameter ** 3
    vb = jax.ops.segment_sum(jnp.where(big, v, 0.0), q, nq)
    vs = jax.ops.segment_sum(jnp.where(small, v, 0.0), q, nq)
    tot = vb + vs
    return jnp.where(tot > 0, vb / jnp.where(tot > 0, tot, 1.0), jnp.nan)


@x64
def radial_segregation(position, species, n_species=2, mass=None):
    """S_r, Eq. 7 (MODEL.md reading), about the axis through the bed's centre of mass
    (``mass`` weights the centre; ``None``: equal masses)."""
    xy = position[:, :2]
    if mass is None:
        c = jnp.mean(xy, axis=0)
    else:
        c = jnp.sum(mass[:, None] * xy, axis=0) / jnp.sum(mass)
    d = xy - c
    r = jnp.sqrt(jnp.sum(d * d, axis=1) + 1e-30)
    big, small = _big_small(species, n_species)
    nb = jnp.maximum(jnp.sum(big), 1)
    ns = jnp.maximum(jnp.sum(small), 1)
    rb = jnp.sum(jnp.where(big, r, 0.0)) / nb
    rs = jnp.sum(jnp.where(small, r, 0.0)) / ns
    both = jnp.any(big) & jnp.any(small)
    return jnp.where(both, (rb - rs) / jnp.mean(r), jnp.nan)


def _slab_index(z, L, width=SLICE):
    nz = max(int(round(L / width)), 1)
    return jnp.clip(jnp.floor(jnp.mod(z, L) / (L / nz)).astype(jnp.int32), 0, nz - 1), nz


@x64
def column_heights(position, height, R, L=None, column=1.0, mask=None):
    """Surface height per x column: the median over axial slabs of each (column, slab)
    cell's highest ``height`` (NaN where a column is empty).  ``L=None``: one slab."""
    nx = max(int(math.ceil(2 * R / column)), 1)
    k = jnp.clip(jnp.floor((position[:, 0] + R) / column).astype(jnp.int32), 0, nx - 1)
    if L is None:
        q, nz = jnp.zeros_like(k), 1
    else:
        q, nz = _slab_index(position[:, 2], L)
    neg = jnp.asarray(-1e30, position.dtype)
    h = height if mask is None else jnp.where(mask, height, neg)
    cell = jax.ops.segment_max(h, k * nz + q, nx * nz).reshape(nx, nz)
    cell = jnp.where(cell > -1e29, cell, jnp.nan)
    return jnp.nanmedian(cell, axis=1)


@x64
def surface_line(position, diameter, R, column=1.0, L=None):
    """Fit y = a x + c to the inner 2/3 of the free surface; returns (a, c, heights, occupied, x_lo, x_hi).

    ``L``: drum length, for the median over axial slabs (:func:`column_heights`)."""
    nx = max(int(math.ceil(2 * R / column)), 1)
    top = position[:, 1] + 0.5 * diameter
    h = column_heights(position, top, R, L, column)
    occ = ~jnp.isnan(h)
    xc = -R + (jnp.arange(nx) + 0.5) * column
    xc = xc.astype(position.dtype)
    big = jnp.asarray(1e30, position.dtype)
    x_lo = jnp.min(jnp.where(occ, xc, big))
    x_hi = jnp.max(jnp.where(occ, xc, -big))
    span = x_hi - x_lo
    w = (occ & (xc >= x_lo + span / 6) & (xc <= x_hi - span / 6)).astype(position.dtype)
    hs = jnp.where(occ, h, 0.0)
    sw = jnp.maximum(jnp.sum(w), 1.0)
    mx = jnp.sum(w * xc) / sw
    my = jnp.sum(w * hs) / sw
    var = jnp.sum(w * (xc - mx) ** 2)
    a = jnp.sum(w * (xc - mx) * (hs - my)) / jnp.maximum(var, 1e-12)
    c = my - a * mx
    return a, c, jnp.where(occ, h, jnp.nan), occ, x_lo, x_hi


@x64
def radial_profile(position, diameter, species, R, n_species=2, width=SLICE, n_depth=None, L=None):
    """Volume-weighted big fraction in slices parallel to the free surface, by depth
    (depth in MD length units, slices of ``width``).

    Returns (profile (n_depth,), slope a)."""
    n_depth = n_depth or max(int(math.ceil(2 * R / width)), 1)
    a, c, _, _, x_lo, x_hi = surface_line(position, diameter, R, L=L)
    norm = jnp.sqrt(1 + a * a)
    x, y = position[:, 0], position[:, 1]
    depth = (a * x + c - y) / norm
    s = (x + a * y) / norm
    s_cm = jnp.mean(s)
    half = (x_hi - x_lo) / 3.0 * norm   # half of the inner 2/3, measured along the surface
    inslab = jnp.abs(s - s_cm) <= half
    q = jnp.clip(jnp.floor(depth / width).astype(jnp.int32), 0, n_depth - 1)
    big, small = _big_small(species, n_species)
    v = diameter ** 3
    vb = jax.ops.segment_sum(jnp.where(big & inslab, v, 0.0), q, n_depth)
    vs = jax.ops.segment_sum(jnp.where(small & inslab, v, 0.0), q, n_depth)
    tot = vb + vs
    return jnp.where(tot > 0, vb / jnp.where(tot > 0, tot, 1.0), jnp.nan), a


@x64
def band_count(profile, delta=BAND_DELTA, periodic=False):
    """Number of axial bands in a big-fraction profile (see module docstring)."""
    p = jnp.where(jnp.isnan(profile), 0.5, profile)
    if p.shape[0] >= 3:
        if periodic:
            p = (jnp.roll(p, 1) + p + jnp.roll(p, -1)) / 3
        else:
            pad = jnp.concatenate([p[:1], p, p[-1:]])
            p = (pad[:-2] + pad[1:-1] + pad[2:]) / 3
    cls = jnp.where(p > 0.5 + delta, 1, jnp.where(p < 0.5 - delta, -1, 0))
    idx = jnp.where(cls != 0, jnp.arange(cls.shape[0]), -1)
    last = jax.lax.cummax(idx)
    filled = jnp.where(last >= 0, cls[jnp.maximum(last, 0)], 0)
    change = (filled[1:] != filled[:-1]) & (filled[1:] != 0)
    n = (filled[0] != 0).astype(jnp.int32) + jnp.sum(change.astype(jnp.int32))
    if periodic:
        # a band that wraps around the period was counted twice
        first = filled[jnp.argmax(filled != 0)]
        n = jnp.where((n > 1) & (filled[-1] == first), n - 1, n)
    return n


@x64
def surface_profiles(position, diameter, species, R, n_species=2, column=1.0, L=None):
    """Surface profile of each species (paper Fig. 15): per x column, the height of the
    highest big (small) particle *centre*, median over axial slabs (NaN where none)."""
    big, small = _big_small(species, n_species)
    y = position[:, 1]
    return (column_heights(position, y, R, L, column, mask=big),
            column_heights(position, y, R, L, column, mask=small))


@x64
def shuffled_levels(position, species, mass, L, b, n_species=2, periodic=False, key=None, n_shuffles=4):
    """(S_a, S_r) of the same positions with the species labels shuffled: the mixed-state
    noise floor of a bed of this size (mean over ``n_shuffles`` permutations; the masses
    move with the labels)."""
    key = jax.random.PRNGKey(0) if key is None else key

    def one(k):
        perm = jax.random.permutation(k, species.shape[0])
        sp, m = species[perm], mass[perm]
        return (axial_segregation(position[:, 2], sp, L, b, n_species, periodic=periodic),
                radial_segregation(position, sp, n_species, mass=m))

    sa, sr = jax.vmap(one)(jax.random.split(key, n_shuffles))
    return jnp.mean(sa), jnp.mean(sr)


@x64
def kinetic_energy(state):
    """(translational, rotational) kinetic energy; the leapfrog half-step velocities."""
    m = state.particles.mass
    kt = 0.5 * jnp.sum(m * jnp.sum(state.velocity ** 2, axis=-1))
    if state.omega is None:
        return kt, jnp.zeros_like(kt)
    kr = 0.5 * jnp.sum(state.particles.inertia * jnp.sum(state.omega ** 2, axis=-1))
    return kt, kr


@x64
def flowing_layer_speed(position, velocity, diameter, R, width=SLICE, L=None):
    """Mean speed in the x-y plane of the particles within ``width`` of the free surface."""
    a, c, _, _, x_lo, x_hi = surface_line(position, diameter, R, L=L)
    norm = jnp.sqrt(1 + a * a)
    x, y = position[:, 0], position[:, 1]
    depth = (a * x + c - y) / norm
    s = (x + a * y) / norm
    inslab = (jnp.abs(s - jnp.mean(s)) <= (x_hi - x_lo) / 3.0 * norm) & (depth < width)
    sp = jnp.sqrt(jnp.sum(velocity[:, :2] ** 2, axis=1) + 1e-30)
    return jnp.sum(jnp.where(inslab, sp, 0.0)) / jnp.maximum(jnp.sum(inslab), 1)


def make_measure(scene, b=None):
    """A jitted ``measure(state) -> dict`` of scalars and profiles for a drum scene."""
    cyl = scene.cylinder
    if cyl is None:
        raise ValueError("drum measures need a scene with a cylinder")
    S = scene.n_species
    b = scene.species[-1].d / scene.species[0].d if b is None else b
    R, L, per = cyl.R, cyl.L, scene.periodic_z

    def measure(state):
        pos = state.position
        d, sp, m = state.particles.diameter, state.particles.species, state.particles.mass
        prof = axial_profile(pos[:, 2], d, sp, L, S, periodic=per)
        rprof, slope = radial_profile(pos, d, sp, R, S, L=L)
        kt, kr = kinetic_energy(state)
        hb, hs = surface_profiles(pos, d, sp, R, S, L=L)
        key = jax.random.fold_in(jax.random.PRNGKey(20070301), state.step)
        sa_mix, sr_mix = shuffled_levels(pos, sp, m, L, b, S, per, key)
        return dict(
            S_a=axial_segregation(pos[:, 2], sp, L, b, S, periodic=per),
            S_r=radial_segregation(pos, sp, S, mass=m),
            S_a_mixed=sa_mix, S_r_mixed=sr_mix,
            bands=jnp.where(jnp.any(sp == 0) & jnp.any(sp == S - 1), band_count(prof, periodic=per), -1),
            kinetic=kt, kinetic_rot=kr,
            repose_deg=jnp.degrees(jnp.arctan(jnp.abs(slope))),
            surface_speed=flowing_layer_speed(pos, state.velocity, d, R, L=L),
            axial=prof, radial=rprof, surface_big=hb, surface_small=hs)

    return x64(jax.jit(measure))


@x64
def band_retention(z0, z1, zc, half_width, L, periodic=False):
    """Whether each particle inside the band |z - zc| < half_width at the first time is
    still inside it at the second (numpy; the paper's tracking, Figs. 10-11)."""
    z0, z1 = np.asarray(z0, float), np.asarray(z1, float)
    if periodic:
        dz = lambda z: np.abs((z - zc + 0.5 * L) % L - 0.5 * L)   # noqa: E731
    else:
        dz = lambda z: np.abs(z - zc)   # noqa: E731
    return (dz(z0) < half_width) & (dz(z1) < half_width)


SERIES = ("S_a", "S_r", "S_a_mixed", "S_r_mixed", "bands", "kinetic", "kinetic_rot", "repose_deg", "surface_speed")
PROFILES = ("axial", "radial", "surface_big", "surface_small")


def append_record(series: dict, spacetime: dict, m: dict, pick=lambda a: a):
    """Append one evaluation ``m`` of :func:`make_measure` to a run's series and
    space-time lists (``pick`` selects, e.g. the real members of a padded batch)."""
    for k in SERIES:
        series[k].append(pick(np.asarray(m[k])))
    for k in PROFILES:
        spacetime[k].append(pick(np.asarray(m[k], np.float32)))
