"""Forces and the leapfrog step, composed at trace time from the scene's effects.

Integrator (Rapaport's leapfrog, for translation and rotation)::

    F(t)      = F(r(t), v(t - dt/2), omega(t - dt/2))
    v(t+dt/2) = v(t-dt/2) + dt F(t)/m,    omega likewise with T/I
    r(t+dt)   = r(t) + dt v(t+dt/2)

Velocity-dependent forces (normal damping, viscous friction, the increment of
the restoring-spring displacement) therefore see the half-step velocity
v(t - dt/2), as in LAMMPS' velocity-Verlet.  The lag is O(dt); its effect on
restitution is measured in tests/test_collisions.py and docs/accuracy.md.
"""
from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from .contact import law_for, gather_coeffs, safe_norm
from .neighbours import NeighbourBuilder, needs_rebuild
from .state import State
from . import native, walls
from .precision import x64_class

KERNELS = ("auto", "native", "jnp")


class _PairView:
    """The fields of a State that the pair kernel reads."""

    def __init__(self, position, velocity, omega, particles, pairs):
        self.position, self.velocity, self.omega = position, velocity, omega
        self.particles, self.pairs = particles, pairs


@x64_class
class Engine:
    """The compiled physics of one scene: ``forces``, ``step``, ``rollout``.

    All methods are pure functions of (state, params) and may be jitted,
    vmapped and differentiated.  Only Python-level choices made from the
    (static) scene decide which code is traced."""

    def __init__(self, scene, neighbours: str = "auto", kernel: str = "auto"):
        if kernel not in KERNELS:
            raise ValueError(f"kernel = {kernel!r}: expected one of {KERNELS}")
        self.scene = scene
        self._law = law_for(scene)
        self.nb = NeighbourBuilder(scene, neighbours)
        self.disp = self.nb.disp
        self._native = self.native_walls = self.native_leapfrog = None
        if kernel != "jnp" and native.supports(scene) and native.available():
            spin = scene.spin

            def packed(ref):     # the jnp law in the native kernels' output layout
                def f(*args):
                    F, T, u = ref(*args)
                    return native.packed(F, T, spin), u
                return f

            self._native = with_reference_jvp(native.pair_kernel(scene), packed(self.pair_accumulate_ref), spin,
                                              native.pair_scopes(scene), "pairs")
            if scene.cylinder is not None:
                self.native_walls = with_reference_jvp(
                    native.wall_kernel(scene), packed(self.cylinder_accumulate_ref), spin, native.wall_scopes(scene),
                    "wall_u",
                    extra=lambda state: (state.step * jnp.asarray(scene.dt, state.position.dtype),))
            # the update and the rebuild trigger natively too, where every force of the scene is native
            # (no planes): one loop whose bits do not depend on XLA's thread count (integrate.cc)
            if not scene.planes and (scene.cylinder is None or self.native_walls is not None):
                self.native_leapfrog = _with_jvp(native.leapfrog_kernel(scene, scene.cylinder is not None),
                                                 self.leapfrog_ref)
        elif kernel == "native":
            if not native.supports(scene):
                raise RuntimeError(f"native pair kernel requested, but it does not implement this scene's sub-models "
                                   f"(normal={scene.normal}, damping={scene.contact.damping}, history={scene.history}): "
                                   f"use kernel='jnp' or 'auto'")
            raise RuntimeError(f"native pair kernel requested but unavailable: {native.reason()}")
        self.kernel = "native" if self._native is not None else "jnp"

    @property
    def law(self):
        """The contact law, fixed by the scene: the jnp and native kernels read the same
        sub-model choice, so it cannot be swapped on a built engine (build an engine on a
        scene with another ``ContactModel`` instead)."""
        return self._law

    # ------------------------------------------------------------------ forces
    def pair_forces(self, params, state: State):
        """Pair forces (Eqs. 1-5) on the padded pair array; returns per-pair data.

        Returns dict with f (P,3) force on i, t_i, t_j (P,3) torques or None,
        u (P,3) or None, fn (P,), contact (P,)."""
        scene, law = self.scene, self.law
        pos, vel, om = state.position, state.velocity, state.omega
        parts, pr = state.particles, state.pairs
        N = pos.shape[0]
        valid = pr.i < N
        i = jnp.minimum(pr.i, N - 1)
        j = jnp.minimum(pr.j, N - 1)
        with jax.named_scope("pairs"):
            # one packed gather per side instead of one per quantity (the kernel is memory bound)
            cols = [pos, vel] + ([om] if om is not None else []) + [parts.diameter[:, None]]
            packed = jnp.concatenate(cols, 1)
            gi, gj = packed[i], packed[j]
            rij = self.disp(gi[:, 0:3], gj[:, 0:3])
            di, dj = gi[:, -1], gj[:, -1]
            dij = 0.5 * (di + dj)
            r = safe_norm(rij)
            ex = jnp.array([1.0, 0.0, 0.0], pos.dtype)
            # coincident centres: push along x rather than not at all
            n = jnp.where((r > 0)[:, None], rij / jnp.where(r > 0, r, 1.0)[:, None], ex)
            overlap = jnp.where(valid, dij - r, -1.0)
            contact = overlap > 0
            vij = gi[:, 3:6] - gj[:, 3:6]
            v_n = jnp.sum(vij * n, -1)
            c = gather_coeffs(params, parts.species[i], parts.species[j])
            reff = 0.5 * di * dj / (di + dj)         # r_i r_j / (r_i + r_j)
            fn = law.normal_force(c, overlap, r, dij, v_n, params.epsilon, reff)
            f = fn[:, None] * n
            out = dict(fn=fn, contact=contact, t_i=None, t_j=None, u=None, f_t=None)
            hist = law.split_history(pr.u)
            if law.tangential:
                v_s = vij - v_n[:, None] * n
                wi = (di / (di + dj))[:, None]
                wj = 1.0 - wi
                if om is not None:
                    # Eq. 4: the contact point divides r_ij in the ratio d_i : d_j
                    v_s = v_s - jnp.cross(wi * gi[:, 6:9] + wj * gj[:, 6:9], rij)
                f_t, hist["history"] = law.tangential_force(c, v_s, jnp.abs(fn), hist.get("history"), contact,
                                                            scene.dt, params.u_reset, n)
                f = f + f_t
                arm = jnp.cross(rij, f_t)
                out.update(t_i=-wi * arm, t_j=-wj * arm, f_t=f_t)
            if law.rolls:
                # LAMMPS's rolling velocity R_eff (omega_i - omega_j) x n, R_eff = r_i r_j / (r_i + r_j)
                t_r, hist["rolling"] = law.rolling_torque(c, gi[:, 6:9] - gj[:, 6:9], n, reff[:, None], jnp.abs(fn),
                                                          hist.get("rolling"), contact, scene.dt)
                zero = jnp.zeros_like(t_r)
                out.update(t_i=(zero if out["t_i"] is None else out["t_i"]) + t_r,
                           t_j=(zero if out["t_j"] is None else out["t_j"]) - t_r)
            out["u"] = law.join_history(hist)
            out["f"] = f
        return out

    def pair_accumulate_ref(self, params, pos, vel, om, parts, pairs):
        """Pair forces summed onto particles with the jnp kernel: (F, T or None, u_new or None)."""
        state = _PairView(pos, vel, om, parts, pairs)
        N = pos.shape[0]
        pf = self.pair_forces(params, state)
        idx = jnp.concatenate([pairs.i, pairs.j])
        with jax.named_scope("scatter"):
            if pf["t_i"] is not None and om is not None:
                vals = jnp.concatenate([jnp.concatenate([pf["f"], pf["t_i"]], 1),
                                        jnp.concatenate([-pf["f"], pf["t_j"]], 1)])
                acc = jnp.zeros((N, 6), pos.dtype).at[idx].add(vals, mode="drop")
                return acc[:, :3], acc[:, 3:], pf["u"]
            F = jnp.zeros((N, 3), pos.dtype).at[idx].add(
                jnp.concatenate([pf["f"], -pf["f"]]), mode="drop")
            return F, None, pf["u"]

    def cylinder_accumulate_ref(self, params, pos, vel, om, parts, wall_u, t=None):
        """Cylinder, its bumps and caps with the jnp walls: (F, T or None, wall_u or None).
        ``t``: time (the angle of the bump lattice; only with a sphere-lined wall)."""
        scene = self.scene
        F, T, u = walls.cylinder_forces(self.law, scene, params, pos, vel, om, parts, wall_u, scene.dt)
        if scene.cylinder.lined:
            fb, tb = walls.bump_forces(self.law, scene, params, pos, vel, om, parts, t)
            F = F + fb
            if T is not None and tb is not None:
                T = T + tb
        if scene.caps:
            F = F + walls.cap_forces(self.law, scene, params, pos, vel, parts, scene.dt)
        return F, T, u

    def pair_accumulate(self, params, state: State):
        """Pair forces summed onto particles, by the engine's kernel (native or jnp)."""
        if self._native is not None:
            return self._native(params, state)
        return self.pair_accumulate_ref(params, state.position, state.velocity, state.omega,
                                        state.particles, state.pairs)

    def forces(self, params, state: State):
        """Total force, torque (or None) and new histories."""
        scene, law = self.scene, self.law
        pos, vel, om, parts = state.position, state.velocity, state.omega, state.particles
        F, T, pair_u = self.pair_accumulate(params, state)
        wall_u = plane_u = None
        if scene.cylinder is not None:
            if self.native_walls is not None:
                fw, tw, wall_u = self.native_walls(params, state)
            else:
                fw, tw, wall_u = self.cylinder_accumulate_ref(params, pos, vel, om, parts, state.wall_u,
                                                              t=state.step * jnp.asarray(scene.dt, pos.dtype))
            F = F + fw
            if tw is not None and T is not None:
                T = T + tw
        if scene.planes:
            fp, tp, plane_u = walls.plane_forces(law, scene, params, pos, vel, om, parts,
                                                 state.plane_u, scene.dt)
            F = F + fp
            if tp is not None and T is not None:
                T = T + tp
        if "gravity" in scene.effects:
            with jax.named_scope("gravity"):
                F = F + parts.mass[:, None] * params.gravity.astype(pos.dtype)
        return F, T, pair_u, wall_u, plane_u

    # -------------------------------------------------------------- integrate
    def leapfrog_ref(self, params, pos, vel, om, parts, ref, accp, accw):
        """The native leapfrog kernel's contract in jnp (its derivatives): the update of
        :meth:`integrate` from the packed accumulators, the rebuild trigger at the new positions and
        the new state's :meth:`bad_code`."""
        scene = self.scene
        dt = scene.dt
        F = accp[:, :3]
        if accw is not None:
            F = F + accw[:, :3]
        if "gravity" in scene.effects:
            F = F + parts.mass[:, None] * params.gravity.astype(pos.dtype)
        v = vel + F * (dt / parts.mass)[:, None]        # as integrate.cc: one division per particle
        x = pos + dt * v
        if scene.periodic_z:
            x = x.at[:, 2].set(jnp.mod(x[:, 2], scene.cylinder.L))
        if om is not None:
            T = accp[:, 3:] if accw is None else accp[:, 3:] + accw[:, 3:]
            om_new = om + T * (dt / parts.inertia)[:, None]
            om = om_new if parts.spin_free is None else jnp.where(parts.spin_free[:, None], om_new, om)
        return x, v, om, needs_rebuild(self.disp, x, ref, scene.skin), self.bad_code(x, v, om)

    def integrate_and_trigger(self, params, state: State):
        """One leapfrog step with the current pair array and whether the pairs must be rebuilt
        after it: (state, need)."""
        if self.native_leapfrog is None:
            s = self.integrate(params, state)
            return s, self.needs_rebuild(s)
        accp, pair_u = self._native.packed(params, state)
        accw = wall_u = None
        if self.native_walls is not None:
            accw, wall_u = self.native_walls.packed(params, state)
        with jax.named_scope("native_leapfrog"):
            x, v, om, need, bad = self.native_leapfrog(params, state.position, state.velocity, state.omega,
                                                       state.particles, state.ref_position, accp, accw)
        new = state.replace(position=x, velocity=v, omega=om,
                            pairs=state.pairs.replace(u=pair_u) if pair_u is not None else state.pairs,
                            wall_u=wall_u if wall_u is not None else state.wall_u, step=state.step + 1)
        return self._mark_bad(new, bad), need

    def integrate(self, params, state: State) -> State:
        """One leapfrog step with the current pair array (no rebuild)."""
        if self.native_leapfrog is not None:
            return self.integrate_and_trigger(params, state)[0]
        scene = self.scene
        dt = scene.dt
        F, T, pair_u, wall_u, plane_u = self.forces(params, state)
        parts = state.particles
        with jax.named_scope("leapfrog"):
            v = state.velocity + dt * F / parts.mass[:, None]
            x = state.position + dt * v
            if scene.periodic_z:
                L = scene.cylinder.L
                x = x.at[:, 2].set(jnp.mod(x[:, 2], L))
            om = state.omega
            if om is not None:
                om_new = om + dt * T / parts.inertia[:, None]
                om = om_new if parts.spin_free is None else jnp.where(parts.spin_free[:, None], om_new, om)
        new = state.replace(position=x, velocity=v, omega=om,
                            pairs=state.pairs.replace(u=pair_u) if pair_u is not None else state.pairs,
                            wall_u=wall_u if wall_u is not None else state.wall_u,
                            plane_u=plane_u if plane_u is not None else state.plane_u,
                            step=state.step + 1)
        return self._check(new)

    def _check(self, s: State) -> State:
        """Record the first step, particle and quantity that went bad (no host sync)."""
        return self._mark_bad(s, self.bad_code(s.position, s.velocity, s.omega))

    def bad_code(self, x, v, om):
        """``[p, q]`` (int32): the first particle ``p`` whose velocity, spin or position is not finite
        or whose position is outside the domain (by more than d_max), and which quantity ``q``
        (``BAD_QUANTITIES``), or ``[-1, -1]``.  The native leapfrog computes the same in its loop."""
        lo = jnp.asarray(self.scene.domain_lo, x.dtype)
        hi = jnp.asarray(self.scene.domain_hi, x.dtype)
        tests = [~jnp.all(jnp.isfinite(x), -1), ~jnp.all(jnp.isfinite(v), -1)]
        tests.append(jnp.zeros_like(tests[0]) if om is None else ~jnp.all(jnp.isfinite(om), -1))
        margin = self.scene.d_max
        if self.scene.cylinder is not None:
            rho = jnp.sqrt(x[:, 0] ** 2 + x[:, 1] ** 2)
            out = rho > self.scene.cylinder.R + margin
            if self.scene.caps:
                out = out | (x[:, 2] < -margin) | (x[:, 2] > self.scene.cylinder.L + margin)
        else:
            out = jnp.any((x < lo - margin) | (x > hi + margin), -1)
        tests.append(out)
        m = jnp.stack(tests)                       # (4, N): position, velocity, omega, outside
        per_particle = jnp.any(m, 0)
        p = jnp.argmax(per_particle).astype(jnp.int32)
        # name the cause, not the consequence: a NaN force spoils the velocity, which spoils the
        # position in the same step, so velocity and spin are tested before position
        order = jnp.array([1, 2, 0, 3])
        q = order[jnp.argmax(m[order, p])].astype(jnp.int32)
        anybad = per_particle[p]
        return jnp.where(anybad, jnp.stack([p, q]), jnp.int32(-1))

    @staticmethod
    def _mark_bad(s: State, code) -> State:
        """``s`` with ``code`` (:meth:`bad_code`) recorded at its step, unless an earlier one is."""
        fresh = (s.bad[0] < 0) & (code[0] >= 0)
        return s.replace(bad=jnp.where(fresh, jnp.stack([s.step, code[0], code[1]]), s.bad))

    # ---------------------------------------------------------------- rebuild
    def rebuild(self, lists, state: State, active=None) -> State:
        pairs, err = self.nb.build(lists, state.position, state.particles.diameter, state.pairs, active)
        return state.replace(pairs=pairs, ref_position=state.position,
                             error=state.error | err, n_rebuilds=state.n_rebuilds + 1)

    def needs_rebuild(self, state: State):
        return needs_rebuild(self.disp, state.position, state.ref_position, self.scene.skin)

    def step(self, lists, params, state: State) -> State:
        """One leapfrog step and the rebuild decision: a pure function of one member's state.

        Under ``jax.vmap(..., axis_name=BATCH_AXIS)`` the decision is taken batch-wide by a
        collective over that axis (one rebuild call for the batch, a real ``cond``, not a select
        that would rebuild every step), and each member keeps the rebuilt pairs only where its own
        criterion fired; the step is not told that it is batched."""
        s, own = self.integrate_and_trigger(params, state)
        need = batch_any(own)
        if need is own:                     # a single member
            return lax.cond(need, partial(self.rebuild, lists), lambda x: x, s)

        def rebuild(x):
            # the batch rebuilds together, but a member whose own criterion did not fire keeps its
            # pairs: it rebuilds exactly when its solo run does, so it is its solo run bit for bit
            new = self.rebuild(lists, x, active=own)     # the native builder skips the others' work
            # only what the rebuild changes is selected: a select over the positions would let XLA
            # fuse the step's arithmetic into it differently and change the rounding
            keep = lambda a, b: jnp.where(own, a, b)          # noqa: E731
            return new.replace(pairs=jax.tree.map(keep, new.pairs, x.pairs),
                               ref_position=keep(new.ref_position, x.ref_position),
                               error=keep(new.error, x.error), n_rebuilds=keep(new.n_rebuilds, x.n_rebuilds))
        return lax.cond(need, rebuild, lambda x: x, s)

    def advance(self, lists, params, state: State, batched=False, params_batched=False) -> State:
        """:meth:`step`, vmapped over the leading member axis when ``batched``."""
        if not batched:
            return self.step(lists, params, state)
        return jax.vmap(partial(self.step, lists), in_axes=(0 if params_batched else None, 0),
                        axis_name=BATCH_AXIS)(params, state)

    def rollout(self, lists, params, state: State, n_steps: int, checkpoint: bool = False,
                batched=False, params_batched=False, block: int = 0, record=None):
        """``n_steps`` steps in a ``lax.scan`` (pure; jit/vmap/grad-able); see :func:`rollout`."""
        params = params.astype(self.scene.jdtype) if hasattr(params, "astype") else params
        return rollout(lambda s: self.advance(lists, params, s, batched, params_batched), state, n_steps,
                       checkpoint=checkpoint, block=block, record=record)


def with_reference_jvp(kernel, ref, spin, scopes, field, extra=lambda state: ()):
    """``kernel`` (a native kernel) as the primal, ``ref`` (the jnp law, same outputs) for every
    derivative: gradients are those of the reference law.

    Recomputing the reference primal inside the rule keeps it self-consistent for
    jvp-of-jvp.  Returns fn(params, state) -> (F, T or None, new history or None)."""
    f = _with_jvp(kernel, ref)

    def packed(params, state):
        with native.scopes(scopes):
            return f(params, state.position, state.velocity, state.omega, state.particles, getattr(state, field),
                     *extra(state))

    def accumulate(params, state):
        acc, u = packed(params, state)
        if spin:
            return acc[:, :3], acc[:, 3:], u
        return acc, None, u

    accumulate.packed = packed      # (acc, u) as the kernel lays it out: the native leapfrog's input
    return accumulate


def _with_jvp(kernel, ref):
    """``kernel`` as the primal, ``ref`` (the same contract in jnp) for every derivative; recomputing
    the reference primal inside the rule keeps it self-consistent for jvp-of-jvp."""
    f = jax.custom_jvp(kernel)

    @f.defjvp
    def _jvp(primals, tangents):
        return jax.jvp(ref, primals, tangents)

    return f


BATCH_AXIS = "members"


def batch_any(flag):
    """``flag`` or-ed over the members when traced under ``vmap(axis_name=BATCH_AXIS)``
    (or a ``pmap``/``shard_map`` axis of that name); ``flag`` itself otherwise."""
    try:
        return lax.psum(flag.astype(jnp.int32), BATCH_AXIS) > 0
    except NameError:      # no such axis bound: a single member
        return flag


def rollout(step, state, n_steps: int, checkpoint: bool = False, block: int = 0, record=None):
    """``n_steps`` applications of ``step(state) -> state`` in a ``lax.scan``.

    checkpoint: wrap each step in ``jax.checkpoint`` (memory O(n_steps * state)
    for reverse mode instead of O(n_steps * all intermediates)); ``block > 0``
    adds a second level (scan of checkpointed blocks of ``block`` steps, then the
    remainder).  record: optional fn(state) -> pytree stacked every step.
    Returns (final state, records or None)."""
    def one(s, _):
        s = step(s)
        return s, (None if record is None else record(s))

    body = jax.checkpoint(one) if checkpoint else one
    if block and n_steps > block:
        def blk(s, _):
            return lax.scan(body, s, None, length=block)
        blk = jax.checkpoint(blk)
        s, ys = lax.scan(blk, state, None, length=n_steps // block)
        if ys is not None:
            ys = jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:]), ys)
        rest = n_steps % block
        if rest:
            s, yr = lax.scan(body, s, None, length=rest)
            if ys is not None:
                ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), ys, yr)
        return s, ys
    return lax.scan(body, state, None, length=n_steps)
