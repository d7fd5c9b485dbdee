"""Host-side driver: runs jitted chunks, grows capacities, catches NaNs.

Inside a chunk nothing returns to the host.  Between chunks the driver reads
three small scalars (error bits, the first bad step/particle/quantity) and

* on a capacity overflow (neighbour list, cell list or pair array) grows that
  capacity, rebuilds the pair array at the chunk's *start* state (history is
  carried by pair identity) and replays the chunk, so contacts are never lost;
* on a NaN/Inf or a particle leaving the domain raises :class:`SimulationError`
  naming the step, the particle and the quantity.  The state passed to the
  last callback (and so the last checkpoint) is the last good one.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, Optional

import numpy as np
import jax
import jax.numpy as jnp

from . import initial, native, scenes, submodels
from .integrate import Engine
from .neighbours import Capacity, PairList
from .scene import ConfigError, Params
from .state import (BAD_QUANTITIES, ERR_NAMES, ERR_PAIR_OVERFLOW, Pairs, Particles, State,
                    make_particles)  # noqa: F401 (re-exported: jaxgran.driver.make_particles)
from .precision import x64, x64_class


class SimulationError(RuntimeError):
    """A numerical failure, with the step, the particle and the quantity."""

    def __init__(self, msg, step=None, particle=None, quantity=None, member=None):
        super().__init__(msg)
        self.step, self.particle, self.quantity, self.member = step, particle, quantity, member


_NATIVE_CHECKED = []


def check_native():
    """Run the native kernels' self-test once per library (a marker file beside it,
    :func:`jaxgran.native.self_test_marker`): native against jnp forces on a small dense bed.
    A library that fails it is turned off (:func:`jaxgran.native.refuse`) and the jnp kernels
    run.  Called by every :class:`Simulation` that may use the native kernels; it lives here,
    above both the kernels and the engine, because the test needs the engine and a settled bed."""
    if _NATIVE_CHECKED or not native.available():
        return
    _NATIVE_CHECKED.append(True)
    marker = native.self_test_marker()
    if marker.exists():
        return
    try:
        # eager even when the first simulation is built inside someone's jit trace
        with jax.enable_x64(True), jax.ensure_compile_time_eval():
            why = native_self_test()
    except Exception as e:   # noqa: BLE001 - any failure of the test means: do not trust the library
        why = f"self-test could not run ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
    if why is None:
        marker.write_text("native == jnp on the self-test bed\n")
    else:
        native.refuse(why)


def native_self_test() -> str | None:
    """Native against jnp forces on a small dense drum bed, both dtypes' rounding in mind;
    None when they agree, else what differs."""
    sc = scenes.drum(D=6, L=6, dtype="float64", ends="caps")
    ini = initial.drum_initial(sc, 40, seed=1)
    sim = Simulation(sc, chunk=50, neighbours="sweep", kernel="jnp")
    st = sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    st = sim.run(st, 100)
    p = sc.params.astype(jnp.float64)
    want = Engine(sc, kernel="jnp").forces(p, st)
    got = Engine(sc, kernel="native").forces(p, st)
    for name, g, w in zip(("force", "torque"), got[:2], want[:2]):
        g, w = np.asarray(g), np.asarray(w)
        scale = float(np.max(np.abs(w))) or 1.0
        err = float(np.max(np.abs(g - w)))
        if not np.isfinite(err) or err > 1e-9 * scale:
            return f"self-test: native {name} differs from the jnp reference by {err:.3g} (scale {scale:.3g})"
    return None


@x64_class
class Simulation:
    """One scene, its engine, and the capacities it currently runs with."""

    def __init__(self, scene, chunk: int = 500, neighbours: str = "auto", kernel: str = "auto"):
        if int(chunk) < 1:
            raise ConfigError(f"chunk = {chunk!r}: expected an integer >= 1")
        self.scene = scene
        if kernel != "jnp" and native.supports(scene):
            check_native()
        self.engine = Engine(scene, neighbours, kernel)
        self.chunk = int(chunk)
        self.capacity: Optional[Capacity] = None
        self._lists = None
        self._fns = {}
        self.stats = dict(replays=0, compile_s=0.0)

    @property
    def lists(self) -> PairList:
        """The static pair-list structure the compiled steps close over (None before the
        first state): capacities and, for the jax-md builder, its template."""
        return self._lists

    # --------------------------------------------------------------- states
    def set_capacity(self, position, cap: Capacity):
        if cap != self.capacity or self._lists is None:
            self.capacity, self._lists = cap, self.engine.nb.lists(position, cap)
            self._fns = {}

    def init_state(self, position, velocity=None, particles: Particles = None, omega=None,
                   diameter=None, species=None, capacity: Capacity = None) -> State:
        """A state with pair array and histories as the scene's effects need."""
        sc = self.scene
        dt = sc.jdtype
        if particles is None:
            particles = make_particles(sc, diameter, species)
        pos = np.asarray(position, np.float64)
        N = particles.diameter.shape[0]
        if pos.shape != (N, 3):
            raise ConfigError(f"position has shape {pos.shape}: expected ({N}, 3)")
        if not np.all(np.isfinite(pos)):
            raise ConfigError("position contains non-finite values")
        if sc.cylinder is not None:
            cyl = sc.cylinder
            rho = np.hypot(pos[:, 0], pos[:, 1])
            out = rho > cyl.R
            if sc.caps:
                out |= (pos[:, 2] < 0) | (pos[:, 2] > cyl.L)
            if np.any(out):
                k = int(np.argmax(out))
                raise ConfigError(f"particle {k} at {np.round(pos[k], 4).tolist()} lies outside the drum "
                                  f"(radius {cyl.R}" + (f", 0 <= z <= {cyl.L}" if sc.caps else "") +
                                  f"); {int(out.sum())} particle(s) in all: the wall would throw them back at speed")
        vel = np.zeros_like(pos) if velocity is None else np.asarray(velocity, np.float64)
        if vel.shape != (N, 3):
            raise ConfigError(f"velocity has shape {vel.shape}: expected ({N}, 3)")
        om = None
        if sc.spin:
            om = jnp.asarray(np.zeros((N, 3)) if omega is None else np.asarray(omega, np.float64), dt)
        hist = sc.history != "none"
        H = submodels.HISTORY[sc.history].history       # floats of history per contact, from the registry
        wall_u = jnp.zeros((N, H), dt) if (hist and sc.cylinder is not None and sc.cylinder.rough) else None
        nr = len(sc.rough_planes)
        plane_u = jnp.zeros((nr, N, H), dt) if (hist and nr) else None
        posj = jnp.asarray(pos, dt)
        if capacity is None:
            capacity = self.engine.nb.allocate_capacity(posj, particles.diameter)
        P = capacity.pairs
        pairs = Pairs(jnp.full((P,), N, jnp.int32), jnp.full((P,), N, jnp.int32),
                      jnp.zeros((P, H), dt) if hist else None)
        st = State(position=posj, velocity=jnp.asarray(vel, dt), omega=om, particles=particles, pairs=pairs,
                   wall_u=wall_u, plane_u=plane_u, ref_position=posj, step=jnp.int32(0),
                   error=jnp.int32(0), bad=jnp.full((3,), -1, jnp.int32), n_rebuilds=jnp.int32(0))
        return self._rebuild_until_fits(st, batched=False, cap=capacity)

    def adopt(self, state: State):
        """Take capacities for a state made elsewhere (another Simulation, a checkpoint)."""
        pos = state.position[0] if state.position.ndim == 3 else state.position
        diam = state.particles.diameter[0] if state.position.ndim == 3 else state.particles.diameter
        cap = self.engine.nb.allocate_capacity(pos, diam)
        self.set_capacity(pos, dataclasses.replace(cap, pairs=state.pairs.i.shape[-1]))

    def stack(self, states):
        """Stack single states into a batch (same capacities required)."""
        P = max(s.pairs.i.shape[0] for s in states)
        states = [self.with_capacity(s, dataclasses.replace(self.capacity, pairs=P), False)
                  if s.pairs.i.shape[0] != P else s for s in states]
        return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *states)

    def with_capacity(self, state, cap: Capacity, batched: bool) -> State:
        pos0 = state.position[0] if batched else state.position
        self.set_capacity(pos0, cap)
        lists = self._lists

        def build(s):
            pairs, err = self.engine.nb.build(lists, s.position, s.particles.diameter, s.pairs)
            if s.pairs.u is None:
                pairs = pairs.replace(u=None)
            return s.replace(pairs=pairs, ref_position=s.position, error=err)

        # one compiled build per (capacity, batched), not one per call
        f = self.engine.nb.compiled(("with_capacity", cap, batched), jax.vmap(build) if batched else build)
        return f(state)

    def fit(self, state: State, margin: float = 1.1) -> State:
        """Resize the pair array to ``margin`` x the pairs the state needs now.

        Pair slots cost force-kernel time whether used or not; capacities grown
        while a loose lattice compacted (x1.5 per overflow) would otherwise stay
        for the whole run.  Called after settling; history is carried exactly."""
        if margin < 1.0:
            raise ConfigError(f"margin = {margin}: expected >= 1")
        batched = state.position.ndim == 3
        if self.capacity is None:
            self.adopt(state)
        nb, cap = self.engine.nb, self.capacity
        tmpl = self._lists.template

        def need(s):
            return nb.count(s.position, s.particles.diameter, cap, tmpl)

        n = int(jnp.max(nb.compiled(("fit", cap, batched), jax.vmap(need) if batched else need)(state)))
        target = int(math.ceil(n * margin)) + 16
        have = state.pairs.i.shape[-1]
        if n <= have <= 1.05 * target:
            return state
        return self._rebuild_until_fits(state, batched, dataclasses.replace(cap, pairs=target))

    def _rebuild_until_fits(self, state, batched, cap=None) -> State:
        cap = self.capacity if cap is None else cap
        for _ in range(30):
            s = self.with_capacity(state, cap, batched)
            err = int(jnp.max(s.error))
            if not err:
                return s
            cap = self.engine.nb.grown(cap, err)
        raise SimulationError("could not find capacities that fit the initial state")

    # ------------------------------------------------------------------ run
    def _chunk_fn(self, n, batched, params_batched):
        key = (n, batched, params_batched)
        if key not in self._fns:
            lists = self._lists
            eng = self.engine

            def f(params, state):
                s, _ = eng.rollout(lists, params, state, n, batched=batched, params_batched=params_batched)
                return s
            self._fns[key] = jax.jit(f)
        return self._fns[key]

    def run(self, state: State, n_steps: int, params: Params = None, callback: Callable = None,
            batched: bool = None, params_batched: bool = False, chunk: int = None) -> State:
        """Advance ``n_steps`` in chunks; ``callback(state)`` after each chunk.

        Batched (leading ensemble axis) states are detected from their shape."""
        sc = self.scene
        if params is None:
            params = sc.params
        elif "gravity" not in sc.effects:
            g = params.gravity
            if not isinstance(g, jax.core.Tracer) and np.any(np.asarray(g) != 0):
                raise ConfigError(f"params.gravity = {np.asarray(g).tolist()} but the scene was built without "
                                  f"gravity, so its compiled step has none: build the scene with this gravity")
        params = params.astype(sc.jdtype)
        if batched is None:
            batched = state.position.ndim == 3
        n_steps = int(n_steps)
        if n_steps < 0:
            raise ConfigError(f"n_steps = {n_steps}: expected >= 0")
        chunk = self.chunk if chunk is None else int(chunk)
        if self.capacity is None:
            self.adopt(state)
        if state.pairs.i.shape[-1] != self.capacity.pairs:
            state = self.with_capacity(state, dataclasses.replace(self.capacity, pairs=state.pairs.i.shape[-1]),
                                        batched)
        done = 0
        while done < n_steps:
            n = min(chunk, n_steps - done)
            new = self._chunk_fn(n, batched, params_batched)(params, state)
            err = int(jnp.max(new.error))
            if err:
                names = ", ".join(v for k, v in ERR_NAMES.items() if err & k)
                cap = self.engine.nb.grown(self.capacity, err)
                self.stats["replays"] += 1
                state = self._rebuild_until_fits(state.replace(error=jnp.zeros_like(state.error)), batched, cap)
                self.stats.setdefault("log", []).append(
                    f"step {int(jnp.max(state.step))}: {names} overflow, capacity -> {self.capacity}, chunk replayed")
                continue
            bad = np.asarray(new.bad).reshape(-1, 3)
            hit = np.nonzero(bad[:, 0] >= 0)[0]
            if hit.size:
                m = int(hit[np.argmin(bad[hit, 0])])
                stp, p, q = (int(x) for x in bad[m])
                what = BAD_QUANTITIES.get(q, "?")
                mem = f" in ensemble member {m}" if batched else ""
                raise SimulationError(
                    f"non-finite or escaped state at step {stp}{mem}: particle {p}, quantity '{what}'. "
                    f"The last good state is the one at step {int(np.max(np.asarray(state.step)))}; "
                    f"reduce dt (collision time / dt = {sc.collision_time() / sc.dt:.1f}) or the initial overlap.",
                    step=stp, particle=p, quantity=what, member=m if batched else None)
            state = new
            done += n
            if callback is not None:
                callback(state)
        return state


@x64
def simulate(scene, neighbours: str = "auto", kernel: str = "auto"):
    """The functional core, in the style of jax-md's ``simulate``::

        init_fn, step_fn, regrow = jaxgran.simulate(scene)
        pair_list, state = init_fn(position, velocity, diameter=d, species=sp)   # host side
        step = jax.jit(functools.partial(step_fn, pair_list))                   # step(params, state) -> state
        state, _ = jaxgran.rollout(lambda s: step(params, s), state, 1000)      # or any loop / scan
        if jaxgran.overflowed(state): pair_list, state = regrow(pair_list, state_before)

    ``pair_list`` is the static part of the neighbour structure (capacities, and the
    jax-md template for that builder): hashable, chosen on the host from the bed, closed
    over by the compiled step.  The dynamic pair array is ``state.pairs`` (a pytree of
    pair indices and tangential histories); a pair array that overflowed sets a sticky bit
    in ``state.error`` (:func:`overflowed`) and must be re-run from the state before, with
    the grown list ``regrow`` returns.  ``step_fn`` is pure: jit-, vmap- and grad-able;
    under ``jax.vmap(..., axis_name=jaxgran.BATCH_AXIS)`` the members rebuild together.
    :class:`Simulation` is the host loop around the same functions (chunks, capacity
    growth and replay, NaN reports)."""
    sim = Simulation(scene, chunk=1, neighbours=neighbours, kernel=kernel)
    eng = sim.engine

    def init_fn(position, velocity=None, particles=None, omega=None, diameter=None, species=None):
        st = sim.init_state(position, velocity, particles=particles, omega=omega, diameter=diameter,
                            species=species)
        return sim.lists, st

    def step_fn(pair_list, params, state):
        return eng.step(pair_list, params.astype(scene.jdtype), state)

    def regrow(pair_list, state):
        cap = eng.nb.grown(pair_list.cap, int(np.max(np.asarray(state.error))) or ERR_PAIR_OVERFLOW)
        st = sim._rebuild_until_fits(state.replace(error=jnp.zeros_like(state.error)),
                                     state.position.ndim == 3, cap)
        return sim.lists, st

    return init_fn, step_fn, regrow


def overflowed(state) -> bool:
    """Whether any capacity of the pair array was exceeded since the state was built."""
    return bool(np.any(np.asarray(state.error) != 0))


def chunk_length(chunk: int, left: int) -> int:
    """Steps of the next chunk: ``chunk``, except that a remainder of less than half a chunk
    joins the last one, so that a run does not end on a sliver (two samples a few steps
    apart, and a progress rate measured over a handful of steps)."""
    return left if left < chunk + chunk // 2 else chunk
