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

import dataclasses
from dataclasses import dataclass
from typing import Optional

import jax
import jax.numpy as jnp

from .submodels import (COEFFS, CORE_COEFFS, DAMPING, FRICTION, HISTORY, LJ_RC, NORMAL, REGISTRY, ROLLING, coulomb_cap,  # noqa: F401
                        history_layout, safe_norm)

# Per-contact coefficient arrays gathered from the species tables: one field per table of the
# registry (submodels.COEFFS), so a sub-model's own coefficients arrive by name with the rest.
# The paper's five are required; a further sub-model's default to None (a hand-built Coeffs for
# the paper's law needs only those, and a sub-model that reads a missing table fails loudly).
Coeffs = dataclasses.make_dataclass(
    "Coeffs", [(k, jax.Array) if k in CORE_COEFFS else (k, Optional[jax.Array], dataclasses.field(default=None))
               for k in COEFFS], frozen=True)
Coeffs.__module__ = __name__
Coeffs.__doc__ = "Per-contact coefficient arrays, gathered from the species tables (fields: submodels.COEFFS)."


@dataclass(frozen=True)
class ContactLaw:
    """The jnp contact law of a set of sub-models, named as :class:`~jaxgran.scene.ContactModel`
    names them (one name per sub-model: the registry's, ``jaxgran.submodels``), static at trace
    time.  The defaults are a frictionless linear spring-dashpot; :meth:`of` gives a scene's.

    ``history="lammps"`` is LAMMPS GRANULAR's ``tangential linear_history`` with ``damping
    velocity``: one force -k_t xi - gamma_t v_s (k_t = k_s, gamma_t = gamma_s when friction is
    on), capped as a whole at mu |f_n| with the spring rescaled to the cap, the history rotated
    into the tangent plane and never reset."""
    normal: str = "linear"
    damping: str = "viscous"
    friction: str = "none"
    history: str = "none"
    rolling: str = "none"

    @classmethod
    def of(cls, contact) -> "ContactLaw":
        """The law of a ContactModel (or anything with its five names)."""
        return cls(**{slot: getattr(contact, slot) for slot in REGISTRY})

    @property
    def damps(self) -> bool:
        return self.damping != "none"

    @property
    def rubs(self) -> bool:
        """Whether a friction sub-model is on."""
        return self.friction != "none"

    @property
    def tangential(self) -> bool:
        return self.rubs or self.history != "none"

    @property
    def rolls(self) -> bool:
        return self.rolling != "none"

    def split_history(self, u):
        """{slot: its columns of the per-contact history ``u``} (tangential spring, rolling)."""
        if u is None:
            return {}
        return {slot: u[..., a:a + w] for slot, (a, w) in history_layout(self).items()}

    def join_history(self, parts: dict):
        """The per-contact history from its slots' columns (None: no history)."""
        cols = [parts[slot] for slot in history_layout(self) if parts.get(slot) is not None]
        return None if not cols else (cols[0] if len(cols) == 1 else jnp.concatenate(cols, -1))

    def rolling_force(self, c: Coeffs, v_rl, fn_abs, u, in_contact, dt, n):
        """The rolling force f_r (its torque R_eff n x f_r) and the rolling history: the rolling
        sub-model (jaxgran.submodels.ROLLING), zero out of contact."""
        m = ROLLING[self.rolling]
        with jax.named_scope(m.effect):
            f_r, u_new = m.fn(c, v_rl, fn_abs, u, in_contact, dt, n)
        return jnp.where(in_contact[..., None], f_r, 0.0), u_new

    def rolling_torque(self, c: Coeffs, w, n, reff, fn_abs, u, in_contact, dt):
        """The rolling torque R_eff n x f_r on the first body (its opposite on a pair's second)
        and the rolling history, for the relative spin ``w``: v_rl = R_eff w x n (LAMMPS's rolling
        velocity); shared by pairs and walls, as law.h's ``rolling_torque``."""
        f_r, u_new = self.rolling_force(c, reff * jnp.cross(w, n), fn_abs, u, in_contact, dt, n)
        return reff * jnp.cross(n, f_r), u_new

    def normal_force(self, c: Coeffs, overlap, dist, reach, v_n, epsilon, reff):
        """Signed normal force magnitude along n (positive = repulsive): the normal
        sub-model (Eq. 1: linear; hertz, lj, dmt; jaxgran.submodels.NORMAL) plus the damping
        sub-model (Eq. 2).  ``reach``: the contact distance; ``reff``: the effective radius."""
        pos = overlap > 0
        ov = jnp.where(pos, overlap, 0.0)
        with jax.named_scope(f"normal_{self.normal}"):
            f = NORMAL[self.normal].fn(c, ov, dist, reach, epsilon, reff)
        if self.damps:
            with jax.named_scope("damping"):
                f = DAMPING[self.damping].fn(c, f, v_n, ov)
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
                f_t, u_new = hist.fn(c, f_t, v_s, limit, u, in_contact, dt, u_reset, n, self.rubs)
            return jnp.where(in_contact[..., None], f_t, 0.0), u_new
        if self.rubs:
            fr = FRICTION[self.friction]
            with jax.named_scope(fr.effect):
                f_t = fr.fn(c, v_s, limit)
        u_new = None
        if self.history != "none":
            with jax.named_scope("history"):
                f_t, u_new = HISTORY[self.history].fn(c, f_t, v_s, limit, u, in_contact, dt, u_reset, n,
                                                      self.rubs)
        f_t = jnp.where(in_contact[..., None], f_t, 0.0)
        return f_t, u_new

    def without_tangential(self) -> "ContactLaw":
        """The law of a smooth contact: normal force and damping only (no friction, spring or rolling)."""
        return ContactLaw(self.normal, self.damping)

    def without_history(self) -> "ContactLaw":
        """The law of a contact that carries no history (the wall's fixed spheres)."""
        return dataclasses.replace(self, history="none", rolling="none")


def law_for(scene) -> ContactLaw:
    """The contact law of a scene (or model): its ContactModel's sub-models, by their names."""
    return ContactLaw.of(scene.contact)


def gather_coeffs(params, code_a, code_b) -> Coeffs:
    """Coefficients for contacts between species ``code_a`` and ``code_b``."""
    return Coeffs(**{k: getattr(params, k)[code_a, code_b] for k in COEFFS})   # by name: no order to get wrong


def gather_wall_coeffs(params, code) -> Coeffs:
    """Coefficients for contacts of particles of species ``code`` with a wall
    (the ``wall_*`` tables of :class:`~jaxgran.scene.Params`)."""
    return Coeffs(**{k: params.wall_table(k)[code] for k in COEFFS})
