"""Initial states: particles on a lattice inside the drum.

Protocol (MODEL.md "Initial states", made concrete):

1. a simple cubic lattice of spacing ``a = d_small + 0.02`` filling the cylinder
   from the bottom up (lowest sites first) with N sites;
2. species assigned at random by number fraction (``mixed``) or by axial
   position (``presegregated``: small in the lower-z half of the *volume*, big in
   the upper);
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

from .scene import ConfigError

TABLE1_DENSITY = 0.74   # N / (fill * pi (D/2)^2 L) of the paper's Table I at fill 0.3


def big_fraction(b: float) -> float:
    """Number fraction of big particles for equal volume fractions: 1/(1+b^3)."""
    return 1.0 / (1.0 + b ** 3)


def n_from_fill(fill: float, D: float, L: float) -> int:
    if not (0 < fill <= 1):
        raise ConfigError(f"fill = {fill!r} is not allowed: expected 0 < fill <= 1")
    return int(round(TABLE1_DENSITY * fill * math.pi * (D / 2) ** 2 * L))


def lattice_sites(scene, spacing: float):
    """Lattice sites inside the cylinder, lowest (most negative y) first."""
    cyl = scene.cylinder
    R = cyl.R - 0.5 * spacing - 0.05
    nx = int(math.floor(2 * R / spacing)) + 1
    xs = (np.arange(nx) - (nx - 1) / 2) * spacing
    if cyl.ends == "caps":
        nz = int(math.floor((cyl.L - spacing) / spacing)) + 1
        zs = 0.5 * spacing + np.arange(nz) * spacing + 0.5 * ((cyl.L - spacing) - (nz - 1) * spacing)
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
    a = sp_small.d + 0.02
    sites = lattice_sites(scene, a)
    if n > len(sites):
        cyl = scene.cylinder
        raise ConfigError(
            f"N = {n} does not fit: the lattice of spacing {a:.3f} holds at most {len(sites)} particles "
            f"in a cylinder with D = {cyl.D}, L = {cyl.L} (use a larger drum or a lower fill)")
    rng = np.random.default_rng(seed)
    pos = sites[:n].copy()
    n_big = int(round(fb * n)) if scene.n_species > 1 else 0
    species = np.zeros(n, np.int32)
    if arrangement == "mixed":
        species[rng.permutation(n)[:n_big]] = scene.n_species - 1
    else:
        # big particles need b^3 times the volume: choose the axial split so that each band
        # holds the same solid volume (equal volume fractions), big at high z
        order = np.argsort(pos[:, 2], kind="stable")
        species[order[n - n_big:]] = scene.n_species - 1
    d_nom = np.array([s.d for s in scene.species])
    spread = np.array([s.spread for s in scene.species])
    diameter = d_nom[species] - spread[species] * rng.random(n)
    start = np.minimum(diameter, a - 0.02)
    pos = pos + rng.uniform(-0.005, 0.005, pos.shape)
    vel = rng.normal(0.0, v_scale, (n, 3))
    return Initial(pos, vel, diameter, species, start)


def settle(sim, init: Initial, stages: int = 10, steps_per_stage: int = 200, final_steps: int = 500,
           callback=None):
    """Inflate the big particles to their drawn size while the bed settles (drum at rest).

    Returns the settled state.  The drum's Omega is set to zero during settling."""
    from .driver import make_particles
    sc = sim.scene
    params = sc.params.replace(omega=np.float64(0.0))
    d0, d1 = init.start_diameter, init.diameter
    parts = make_particles(sc, d0, init.species)
    state = sim.init_state(init.position, init.velocity, particles=parts)
    grow = np.any(d1 > d0)
    for k in range(1, stages + 1 if grow else 1):
        d = d0 + (d1 - d0) * k / stages
        state = state.replace(particles=make_particles(sc, d, init.species))
        state = sim.run(state, steps_per_stage, params=params)
        if callback:
            callback(k, stages)
    state = sim.run(state, final_steps, params=params)
    state = sim.fit(state)
    # time zero: the bed at rest (translation and spin), the drum about to start
    return state.replace(step=state.step * 0, velocity=state.velocity * 0.0,
                         omega=None if state.omega is None else state.omega * 0.0)
