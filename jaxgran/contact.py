"""The contact law, composed of named sub-models at trace time.

As in LAMMPS GRANULAR a contact law is a normal model, a normal damping model,
a tangential (viscous-Coulomb) model and a history (restoring spring) model,
each with a ``none`` choice.  Composition happens in Python while tracing: a
sub-model that is off contributes no operation to the compiled step.  Pair and
wall contacts call the *same* :class:`ContactLaw`.

Each sub-model runs under ``jax.named_scope(<name>)`` so that the lowered
program can be checked for which effects it contains.
"""
from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from .submodels import DAMPING, FRICTION, HISTORY, LJ_RC, NORMAL, coulomb_cap, safe_norm  # noqa: F401


@dataclass(frozen=True)
class Coeffs:
    """Per-contact coefficient arrays, gathered from the species tables."""
    k_n: jax.Array
    gamma_n: jax.Array
    gamma_s: jax.Array
    mu: jax.Array
    k_s: jax.Array


@dataclass(frozen=True)
class ContactLaw:
    """normal in {'linear','hertz','lj'}; damping, friction: bool;
    history in {'spring','spring_projected','lammps','none'} (static, trace-time).

    ``lammps`` is LAMMPS GRANULAR's ``tangential linear_history`` with ``damping
    velocity``: one force -k_t xi - gamma_t v_s (k_t = k_s, gamma_t = gamma_s when
    friction is on), capped as a whole at mu |f_n| with the spring rescaled to the cap,
    the history rotated into the tangent plane and never reset."""
    normal: str = "linear"
    damping: bool = True
    friction: bool = False
    history: str = "none"
    damping_model: str = "viscous"     # which damping sub-model when ``damping`` is on
    friction_model: str = "viscous_coulomb"   # which friction sub-model when ``friction`` is on

    @property
    def tangential(self) -> bool:
        return self.friction or self.history != "none"

    def normal_force(self, c: Coeffs, overlap, dist, reach, v_n, epsilon):
        """Signed normal force magnitude along n (positive = repulsive): the normal
        sub-model (Eq. 1: linear; hertz; lj) plus the damping sub-model (Eq. 2)."""
        pos = overlap > 0
        ov = jnp.where(pos, overlap, 0.0)
        with jax.named_scope(f"normal_{self.normal}"):
            f = NORMAL[self.normal].fn(c, ov, dist, reach, epsilon)
        if self.damping:
            with jax.named_scope("damping"):
                f = DAMPING[self.damping_model].fn(c, f, v_n, ov)
        return jnp.where(pos, f, 0.0)

    def tangential_force(self, c: Coeffs, v_s, fn_abs, u, in_contact, dt, u_reset, n):
        """Transverse force f_t = f_v + f_h and the updated history u: the friction
        sub-model (Eq. 3) and the history sub-model (Eq. 5, its projected variant, or
        LAMMPS's, which replaces the viscous friction; jaxgran.submodels)."""
        limit = c.mu * fn_abs
        f_t = jnp.zeros_like(v_s)
        hist = HISTORY[self.history]
        if hist.replaces_friction:      # one tangential force of its own (LAMMPS's)
            with jax.named_scope(hist.effect):
                f_t, u_new = hist.fn(c, f_t, v_s, limit, u, in_contact, dt, u_reset, n, self.friction)
            return jnp.where(in_contact[..., None], f_t, 0.0), u_new
        if self.friction:
            fr = FRICTION[self.friction_model]
            with jax.named_scope(fr.effect):
                f_t = fr.fn(c, v_s, limit)
        u_new = None
        if self.history != "none":
            with jax.named_scope("history"):
                f_t, u_new = HISTORY[self.history].fn(c, f_t, v_s, limit, u, in_contact, dt, u_reset, n,
                                                      self.friction)
        f_t = jnp.where(in_contact[..., None], f_t, 0.0)
        return f_t, u_new

    def without_tangential(self) -> "ContactLaw":
        return ContactLaw(self.normal, self.damping, False, "none", self.damping_model, self.friction_model)


def law_for(scene) -> ContactLaw:
    c = scene.contact
    return ContactLaw(scene.normal, scene.damping, scene.friction, scene.history,
                      c.damping if scene.damping else "viscous",
                      c.friction if scene.friction else "viscous_coulomb")


from .submodels import COEFFS  # noqa: E402  (the coefficient order, shared with the native tables)


def gather_coeffs(params, code_a, code_b) -> Coeffs:
    """Coefficients for contacts between species ``code_a`` and ``code_b``."""
    return Coeffs(**{k: getattr(params, k)[code_a, code_b] for k in COEFFS})   # by name: no order to get wrong


def gather_wall_coeffs(params, code) -> Coeffs:
    """Coefficients for contacts of particles of species ``code`` with a wall
    (the ``wall_*`` tables of :class:`~jaxgran.scene.Params`)."""
    return Coeffs(**{k: params.wall_table(k)[code] for k in COEFFS})
