"""Simulation state: frozen pytree dataclasses, changed with ``.replace``.

Arrays that an effect needs exist only when the scene calls for that effect:
``omega`` is ``None`` without tangential forces, ``pairs.u`` and ``wall_u``
are ``None`` without the restoring spring.  ``None`` leaves vanish from the
pytree, so they are absent from the compiled program, not multiplied by zero.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import jax
import jax.numpy as jnp

from .errors import ConfigError
from .precision import x64

# error bits carried through the scan (sticky, OR-ed)
ERR_NEIGHBOUR_OVERFLOW = 1   # jax-md neighbour-list capacity
ERR_CELL_OVERFLOW = 2        # jax-md cell-list capacity
ERR_PAIR_OVERFLOW = 4        # jaxgran pruned pair-array capacity
ERR_NAMES = {ERR_NEIGHBOUR_OVERFLOW: "neighbour list", ERR_CELL_OVERFLOW: "cell list",
             ERR_PAIR_OVERFLOW: "pair array"}


class _Replace:
    def replace(self, **kw):
        return dataclasses.replace(self, **kw)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Particles(_Replace):
    """Per-particle constants (per system: each seed may draw its own sizes)."""
    diameter: jax.Array   # (N,)
    species: jax.Array    # (N,) int32
    mass: jax.Array       # (N,)  m = density * pi d^3 / 6
    inertia: jax.Array    # (N,)  I = m d^2 / 10 (solid sphere)
    spin_free: Optional[jax.Array] = None   # (N,) bool: False = spin frozen (None: all spin)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Pairs(_Replace):
    """Fixed-capacity padded pair array: one slot per candidate pair (i > j).

    Padding slots hold ``i = j = N``.  ``u`` is the tangential displacement of
    Eq. 5, aligned with the slots and carried over by pair identity when the
    array is rebuilt."""
    i: jax.Array                  # (P,) int32
    j: jax.Array                  # (P,) int32
    u: Optional[jax.Array]        # (P, 3) or None


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class State(_Replace):
    position: jax.Array           # (N, 3) at time t
    velocity: jax.Array           # (N, 3) leapfrog half-step velocity v(t - dt/2)
    omega: Optional[jax.Array]    # (N, 3) half-step spin, or None
    particles: Particles
    pairs: Pairs
    wall_u: Optional[jax.Array]   # (N, 3) history against the cylinder wall, or None
    plane_u: Optional[jax.Array]  # (n_rough_planes, N, 3) or None
    ref_position: jax.Array       # (N, 3) positions at the last rebuild
    step: jax.Array               # () int32, steps done
    error: jax.Array              # () int32, sticky ERR_* bits
    bad: jax.Array                # (3,) int32: first bad step, particle, quantity code (-1: none)
    n_rebuilds: jax.Array         # () int32

    @property
    def n(self) -> int:
        return self.position.shape[-2]


# codes for State.bad[2]
BAD_QUANTITIES = {0: "position", 1: "velocity", 2: "omega", 3: "position outside the domain"}


@x64
def make_particles(scene, diameter, species, frozen_spin=None) -> Particles:
    """Masses from one density (m = rho pi d^3/6) and I = m d^2/10.

    ``frozen_spin``: indices (or a boolean mask) of particles whose spin is held fixed
    (their torques are ignored, they keep their initial angular velocity), e.g. a sphere
    held against rolling for a hold-angle check; ``None``: every particle spins."""
    d = np.asarray(diameter, dtype=np.float64)
    sp = np.asarray(species, dtype=np.int32)
    if d.ndim != 1 or d.size == 0:
        raise ConfigError(f"diameter has shape {d.shape}: expected a non-empty 1-D array")
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise ConfigError(f"diameter contains {d[~(np.isfinite(d) & (d > 0))][:3]}: expected finite values > 0")
    if sp.shape != d.shape:
        raise ConfigError(f"species has shape {sp.shape}: expected {d.shape} like diameter")
    if np.any((sp < 0) | (sp >= scene.n_species)):
        raise ConfigError(f"species contains {sorted(set(sp[(sp < 0) | (sp >= scene.n_species)]))[:3]}: "
                          f"expected values in [0, {scene.n_species - 1}]")
    if d.max() > scene.d_max + 1e-9:
        raise ConfigError(f"diameter max = {d.max():.4f} exceeds the largest species diameter "
                          f"{scene.d_max:.4f}: the neighbour cutoff would miss contacts")
    m = scene.density * math.pi * d ** 3 / 6.0
    dt = scene.jdtype
    free = None
    if frozen_spin is not None:
        f = np.asarray(frozen_spin)
        mask = np.zeros(d.shape, bool)
        if f.dtype == bool:
            if f.shape != d.shape:
                raise ConfigError(f"frozen_spin has shape {f.shape}: expected {d.shape} like diameter")
            mask = f
        else:
            if f.size and (f.min() < 0 or f.max() >= d.size):
                raise ConfigError(f"frozen_spin = {f.tolist()[:5]}: expected particle indices in [0, {d.size - 1}]")
            mask[f.astype(int)] = True
        free = jnp.asarray(~mask)
    return Particles(jnp.asarray(d, dt), jnp.asarray(sp), jnp.asarray(m, dt), jnp.asarray(m * d ** 2 / 10.0, dt),
                     free)
