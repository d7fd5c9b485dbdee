"""Initial states: particles on a lattice inside the drum.

Protocol (MODEL.md "Initial states", made concrete):

1. a simple cubic lattice of spacing ``a = d_small + 0.02`` filling the cylinder
   from the bottom up (lowest sites first) with N sites;
2. species assigned at random by number fraction (``mixed``); or, ``presegregated``,
   the drum is split at z = L/2 into two halves of equal solid volume (equal volume
   fractions of the drawn sizes, so the big count is set by the mean drawn volumes): the
   small particles fill the lower-z half on the small lattice, the big
   ones the upper half on a lattice of spacing ``d_big + 0.02`` (each big particle
   takes one site of its own size), both from the bottom up, so that each half is
   filled to the same level and the interface is sharp at L/2;
3. sizes uniform in [d - spread, d] per species, small random velocities;
4. because a big particle does not fit one lattice site, big particles start at
   the site size and are *inflated* to their drawn diameter during a short
   settling run under gravity with the drum at rest (``settle``), in stages, so
   overlaps stay below a few per cent of a diameter at every stage.

Everything follows from one integer seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import jax
import jax.numpy as jnp

from .scene import ConfigError
from .precision import x64
from .errors import check_interrupt
from .state import make_particles

TABLE1_DENSITY = 0.74   # N / (fill * pi (D/2)^2 L) of the paper's Table I at fill 0.3


def big_fraction(b: float) -> float:
    """Number fraction of big particles for equal volume fractions: 1/(1+b^3)."""
    return 1.0 / (1.0 + b ** 3)


def n_from_fill(fill: float, D: float, L: float) -> int:
    if not (0 < fill <= 1):
        raise ConfigError(f"fill = {fill!r} is not allowed: expected 0 < fill <= 1")
    return int(round(TABLE1_DENSITY * fill * math.pi * (D / 2) ** 2 * L))


SITE_GAP = 0.02   # lattice spacing = small diameter + SITE_GAP


def lattice_capacity(D: float, L: float, ends: str, spacing: float) -> int:
    """How many sites :func:`lattice_sites` finds in a drum, without placing any (so that a
    configuration can be refused before anything of size N is allocated)."""
    R = 0.5 * D - 0.5 * spacing - 0.05
    if R < 0:
        return 0
    nx = int(math.floor(2 * R / spacing)) + 1
    xs = (np.arange(nx) - (nx - 1) / 2) * spacing
    n_xy = int(np.count_nonzero(xs[:, None] ** 2 + xs[None, :] ** 2 <= R ** 2))
    nz = int(math.floor((L - spacing) / spacing)) + 1 if ends == "caps" else int(math.floor(L / spacing))
    return n_xy * max(nz, 0)


def lattice_sites(scene, spacing: float, z_range=None):
    """Lattice sites inside the cylinder, lowest (most negative y) first.

    ``z_range = (z0, z1)``: only the part of the drum between z0 and z1, with the same
    wall clearance at both ends as at a cap (used for the presegregated halves)."""
    cyl = scene.cylinder
    R = cyl.R - 0.5 * spacing - 0.05
    nx = int(math.floor(2 * R / spacing)) + 1
    xs = (np.arange(nx) - (nx - 1) / 2) * spacing
    if z_range is not None or cyl.ends == "caps":
        z0, z1 = (0.0, cyl.L) if z_range is None else z_range
        nz = int(math.floor((z1 - z0 - spacing) / spacing)) + 1
        zs = z0 + 0.5 * spacing + np.arange(nz) * spacing + 0.5 * ((z1 - z0 - spacing) - (nz - 1) * spacing)
    else:
        nz = int(math.floor(cyl.L / spacing))
        zs = (np.arange(nz) + 0.5) * (cyl.L / nz)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    inside = X ** 2 + Y ** 2 <= R ** 2
    xy = np.stack([X[inside], Y[inside]], -1)
    xy = xy[np.lexsort((xy[:, 0], xy[:, 1]))]   # by y, then x
    sites = np.concatenate([np.column_stack([np.repeat(xy, nz, 0), np.tile(zs, len(xy))])])
    return sites


@dataclass
class Initial:
    position: np.ndarray
    velocity: np.ndarray
    diameter: np.ndarray      # final (drawn) diameters
    species: np.ndarray
    start_diameter: np.ndarray  # diameters at placement (big ones shrunk to fit a site)


@x64
def drum_initial(scene, n: int, seed: int = 0, big_number_fraction: float | None = None,
                 arrangement: str = "mixed", v_scale: float = 0.1) -> Initial:
    """Lattice placement of ``n`` particles of the scene's two species (0 small, 1 big)."""
    if scene.cylinder is None:
        raise ConfigError("drum_initial needs a scene with a cylinder")
    if arrangement not in ("mixed", "presegregated"):
        raise ConfigError(f"initial = {arrangement!r} is not allowed: expected 'mixed' or 'presegregated'")
    n = int(n)
    if n < 1:
        raise ConfigError(f"N = {n} is not allowed: expected N >= 1")
    sp_small, sp_big = scene.species[0], scene.species[-1]
    b = sp_big.d / sp_small.d
    fb = big_fraction(b) if big_number_fraction is None else float(big_number_fraction)
    if not 0 <= fb <= 1:
        raise ConfigError(f"big_fraction = {fb} is not allowed: expected 0 <= big_fraction <= 1")
    a = sp_small.d + SITE_GAP
    cyl = scene.cylinder
    n_big = int(round(fb * n)) if scene.n_species > 1 else 0
    rng = np.random.default_rng(seed)
    species = np.zeros(n, np.int32)

    def take(sites, k, what):
        if k > len(sites):
            raise ConfigError(
                f"N = {n} does not fit: the lattice{what} holds at most {len(sites)} of its {k} particles "
                f"in a cylinder with D = {cyl.D}, L = {cyl.L} (use a larger drum or a lower fill)")
        return sites[:k]

    if arrangement == "mixed" or n_big in (0, n):
        pos = take(lattice_sites(scene, a), n, f" of spacing {a:.3f}").copy()
        species[rng.permutation(n)[:n_big]] = scene.n_species - 1
        site = np.full(n, a - 0.02)
    else:
        # equal *solid* volumes in the two halves, so that they settle to the same level:
        # the big count from the mean drawn volumes (uniform diameters in [d - spread, d]),
        # 0.132 of the particles for b = 1.8 instead of the nominal 1/(1 + b^3) = 0.146
        if big_number_fraction is None:
            def mean_vol(sp):
                lo = sp.d - sp.spread
                return sp.d ** 3 if sp.spread == 0 else (sp.d ** 4 - lo ** 4) / (4 * sp.spread)
            n_big = int(round(n * mean_vol(sp_small) / (mean_vol(sp_small) + mean_vol(sp_big))))
            species[:] = 0
        a_big = sp_big.d + 0.02
        half = 0.5 * cyl.L
        small = take(lattice_sites(scene, a, (0.0, half)), n - n_big, f" of the small half (spacing {a:.3f})")
        big = take(lattice_sites(scene, a_big, (half, cyl.L)), n_big, f" of the big half (spacing {a_big:.3f})")
        pos = np.concatenate([small, big])
        species[n - n_big:] = scene.n_species - 1
        site = np.where(species == 0, a - 0.02, a_big - 0.02)
    d_nom = np.array([s.d for s in scene.species])
    spread = np.array([s.spread for s in scene.species])
    diameter = d_nom[species] - spread[species] * rng.random(n)
    start = np.minimum(diameter, site)
    pos = pos + rng.uniform(-0.005, 0.005, pos.shape)
    vel = rng.normal(0.0, v_scale, (n, 3))
    return Initial(pos, vel, diameter, species, start)


@x64
def settle(sim, init, stages: int = 10, steps_per_stage: int = 200, final_steps: int = 500,
           callback=None, params=None, place=None):
    """Inflate the big particles to their drawn size while the bed settles (drum at rest).

    ``init`` is one :class:`Initial` or a list of them (an ensemble, settled as one
    batch; ``params`` may then carry a leading member axis, ``place`` puts arrays on
    the devices).  Returns the settled state at time zero, velocities and spins zeroed,
    the pair array fitted to the settled bed.  The drum's Omega is zero while settling."""
    sc = sim.scene
    batched = isinstance(init, (list, tuple))
    inits = list(init) if batched else [init]
    place = place or (lambda tree: tree)
    params = sc.params if params is None else params
    params = params.replace(omega=jnp.zeros_like(jnp.asarray(params.omega)))
    per_member = batched and jnp.ndim(params.omega) > 0

    def particles_at(frac):
        ps = [make_particles(sc, i.start_diameter + (i.diameter - i.start_diameter) * frac, i.species)
              for i in inits]
        return place(jax.tree_util.tree_map(lambda *a: jnp.stack(a), *ps)) if batched else ps[0]

    states = [sim.init_state(i.position, i.velocity, particles=make_particles(sc, i.start_diameter, i.species))
              for i in inits]
    state = place(sim.stack(states)) if batched else states[0]
    grow = any(np.any(i.diameter > i.start_diameter) for i in inits)
    for k in range(1, stages + 1 if grow else 1):
        check_interrupt()
        state = state.replace(particles=particles_at(k / stages))
        state = sim.run(state, steps_per_stage, params=params, params_batched=per_member)
        if callback:
            callback(k, stages)
    state = sim.run(state, final_steps, params=params, params_batched=per_member)
    state = place(sim.fit(state))
    # time zero: the bed at rest (translation and spin), the drum about to start
    return state.replace(step=state.step * 0, velocity=state.velocity * 0.0,
                         omega=None if state.omega is None else state.omega * 0.0)
