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

from . import core
from .errors import SimulationError  # noqa: F401 (re-exported: jaxgran.SimulationError)
from .neighbours import Capacity, PairList
from .scene import ConfigError, Params
from .state import (BAD_QUANTITIES, ERR_NAMES, Particles, State,
                    make_particles)  # noqa: F401 (re-exported: jaxgran.driver.make_particles)
from .precision import x64, x64_class


@x64_class
class Simulation:
    """A host loop over :mod:`jaxgran.core` for one scene: the capacities it currently runs
    with, chunks, growth and replay on an overflow, NaN reports.  It only calls
    :mod:`jaxgran.core`: the engine and the compiled chunks are the core's, kept by
    ``scene.model``, so simulations of equal models (other coefficient values) share them."""

    def __init__(self, scene, chunk: int = 500, neighbours: str = "auto", kernel: str = "auto"):
        if int(chunk) < 1:
            raise ConfigError(f"chunk = {chunk!r}: expected an integer >= 1")
        self.scene = scene
        self.model = scene.model
        self.neighbours, self.kernel = core.resolve(self.model, neighbours, kernel)
        self.chunk = int(chunk)
        self.capacity: Optional[Capacity] = None
        self._lists = None
        self.stats = dict(replays=0, compile_s=0.0)

    def _core(self):
        return dict(neighbours=self.neighbours, kernel=self.kernel)

    def rollout(self, params, state: State, n_steps: int, lists: PairList = None, **kw):
        """:func:`jaxgran.core.rollout` of this simulation's model, builder and kernel over its
        current pair array (or ``lists``)."""
        return core.rollout(self.model, params, self.lists if lists is None else lists, state, n_steps,
                            **kw, **self._core())

    @property
    def lists(self) -> PairList:
        """The static pair-list structure the compiled steps close over (None before the
        first state): capacities and, for the jax-md builder, its template."""
        return self._lists

    # --------------------------------------------------------------- states
    def set_capacity(self, position, cap: Capacity):
        if cap != self.capacity or self._lists is None:
            self.capacity, self._lists = cap, core.pair_list(self.model, position, cap, **self._core())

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
        lists, st = core.init(self.model, pos, vel, particles=particles, omega=omega, capacity=capacity,
                              **self._core())
        self.set_capacity(pos, lists.cap)
        return st

    def adopt(self, state: State):
        """Take capacities for a state made elsewhere (another Simulation, a checkpoint)."""
        pos = state.position[0] if state.position.ndim == 3 else state.position
        diam = state.particles.diameter[0] if state.position.ndim == 3 else state.particles.diameter
        cap = core.capacity(self.model, pos, diam, **self._core())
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
        return core.build(self.model, self._lists, state, batched, **self._core())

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
        n = core.pairs_needed(self.model, self._lists, state, batched, **self._core())
        target = int(math.ceil(n * margin)) + 16
        have = state.pairs.i.shape[-1]
        if n <= have <= 1.05 * target:
            return state
        return self.refit(state, batched, dataclasses.replace(self.capacity, pairs=target))

    def refit(self, state, batched, cap=None) -> State:
        """The state's pair array rebuilt with capacities grown from ``cap`` until it fits."""
        pos0 = state.position[0] if batched else state.position
        lists, s = core.fit(self.model, state, self.capacity if cap is None else cap, batched, **self._core())
        self.set_capacity(pos0, lists.cap)
        return s

    # ------------------------------------------------------------------ run
    def _chunk_fn(self, n, batched, params_batched):
        return core.chunk(self.model, self._lists, n, batched, params_batched, **self._core())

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
                cap = core.grown(self.model, self.capacity, err, **self._core())
                self.stats["replays"] += 1
                state = self.refit(state.replace(error=jnp.zeros_like(state.error)), batched, cap)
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
    """The functional core bound to one scene's model, in the style of jax-md's ``simulate``::

        init_fn, step_fn, regrow = jaxgran.simulate(scene)
        pair_list, state = init_fn(position, velocity, diameter=d, species=sp)   # host side
        step = jax.jit(functools.partial(step_fn, pair_list))                   # step(params, state) -> state
        state, _ = jaxgran.rollout(lambda s: step(params, s), state, 1000)      # or any loop / scan
        if jaxgran.overflowed(state): pair_list, state = regrow(pair_list, state_before)

    ``step_fn(pair_list, params, state)`` is :func:`jaxgran.core.step` with the model bound:
    pure, jit-, vmap- and grad-able; under ``jax.vmap(..., axis_name=jaxgran.BATCH_AXIS)`` the
    batch takes one rebuild branch per step and each member keeps its rebuilt pairs only where its
    own criterion fired (every member is its solo run, bit for bit).  ``pair_list`` is the static part of the neighbour structure
    (capacities; the jax-md template for that builder), hashable, chosen on the host from the
    bed; the dynamic pair array is ``state.pairs``.  A pair array that overflowed sets a
    sticky bit in ``state.error`` (:func:`overflowed`) and must be re-run from the state
    before, with the grown list ``regrow`` returns.  :class:`Simulation` is the host loop
    around the same functions (chunks, capacity growth and replay, NaN reports)."""
    return core.functions(scene.model, neighbours, kernel)


overflowed = core.overflowed


def chunk_length(chunk: int, left: int) -> int:
    """Steps of the next chunk: ``chunk``, except that a remainder of less than half a chunk
    joins the last one, so that a run does not end on a sliver (two samples a few steps
    apart, and a progress rate measured over a handful of steps)."""
    return left if left < chunk + chunk // 2 else chunk
