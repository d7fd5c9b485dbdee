"""The compiled core: pure functions of a static :class:`~jaxgran.scene.Model`, its
:class:`~jaxgran.scene.Params` and the dynamic :class:`~jaxgran.state.State`, in the style
of jax-md's ``(init_fn, apply_fn)`` and MJX's ``step(m, d)``::

    model = scene.model                                   # hashable: geometry, sub-models, dt, dtype
    pair_list, state = core.init(model, position, velocity, diameter=d, species=sp)   # host side
    state = core.step(model, params, pair_list, state)    # pure: jit-, vmap- and grad-able
    state = core.rebuild(model, pair_list, state)         # pure: the pair array at state.position
    state = core.chunk(model, pair_list, n)(params, state)   # n steps in one lax.scan, compiled once
    if core.overflowed(state):                            # host side: grow and replay
        pair_list, state = core.regrow(model, pair_list, state_before)

The model is the one static input: everything compiled is kept by it, so two scenes that
differ only in coefficient values (a sweep, an ensemble, a calibration) share one
:class:`~jaxgran.integrate.Engine` and one compiled program per chunk length (the
coefficients are an argument of the program, never a constant in it).

``pair_list`` is the static part of the neighbour structure (capacities; the jax-md
template for that builder), chosen on the host from the bed.  The dynamic pair array, the
pair indices and their contact histories, is ``state.pairs``: it is carried through the
scan with the positions it belongs to, so ``step`` returns one state rather than a
``(pairs, state)`` couple that would have to be kept in step by every caller.

:class:`~jaxgran.driver.Simulation`, :class:`~jaxgran.runner.Run` and
:class:`~jaxgran.ensemble.Ensemble` are host loops over these functions (chunks, capacity
growth and replay, NaN reports, files).
"""
from __future__ import annotations

import collections
import os
from functools import partial

import numpy as np
import jax
import jax.numpy as jnp

from . import initial, native, scenes, submodels
from .errors import ConfigError, SimulationError
from .integrate import KERNELS, Engine
from .neighbours import METHODS, Capacity, PairList
from .state import ERR_PAIR_OVERFLOW, Pairs, Particles, State, make_particles
from .precision import x64

ENGINE_CACHE = 16      # engines kept (each holds its native kernels and compiled builders)
CHUNK_CACHE = 64       # compiled chunks kept, least recently used dropped first
_ENGINES: "collections.OrderedDict" = collections.OrderedDict()
_CHUNKS: "collections.OrderedDict" = collections.OrderedDict()
_NATIVE_CHECKED = []


def _lru(cache, key, make, size):
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = cache[key] = make()
    while len(cache) > size:
        cache.popitem(last=False)
    return value


def as_model(model_or_scene):
    """The :class:`~jaxgran.scene.Model` of a scene (a model is its own)."""
    return model_or_scene.model


def resolve(model, neighbours: str = "auto", kernel: str = "auto"):
    """The kernel and neighbour builder that ``auto`` stands for on this machine: part of the
    engine's cache key, so that a library turned off after its self-test is not reused."""
    if kernel not in KERNELS:
        raise ValueError(f"kernel = {kernel!r}: expected one of {KERNELS}")
    if neighbours not in METHODS:
        raise ValueError(f"neighbour method = {neighbours!r}: expected one of {METHODS}")
    if kernel != "jnp" and native.supports(model):
        check_native()
    if kernel == "auto":
        kernel = "native" if native.supports(model) and native.available() else "jnp"
    if neighbours == "auto":
        neighbours = "native" if native.available() else "sweep"
    return neighbours, kernel


@x64
def _engine(model, neighbours: str = "auto", kernel: str = "auto") -> Engine:
    """The :class:`~jaxgran.integrate.Engine` of ``model`` (a Model or a Scene), one per equal
    model, builder and kernel."""
    model = as_model(model)
    nb, k = resolve(model, neighbours, kernel)
    return _lru(_ENGINES, (model, nb, k, _threads()), lambda: Engine(model, nb, k), ENGINE_CACHE)


def _threads():
    # the native kernels read their thread count when built: a later setting is another engine
    raw = os.environ.get("JAXGRAN_NATIVE_THREADS", "0")
    if raw.strip() and not raw.strip().isdigit():
        raise ConfigError(f"JAXGRAN_NATIVE_THREADS = {raw!r} is not allowed: expected an integer >= 0 (0: every core)")
    return raw


def cache_info() -> dict:
    """How many engines and compiled chunks are kept (for tests and the curious)."""
    return dict(engines=len(_ENGINES), chunks=len(_CHUNKS))


def clear_cache():
    """Forget every kept engine and compiled chunk (they are rebuilt on next use)."""
    _ENGINES.clear()
    _CHUNKS.clear()


# ------------------------------------------------------------------ pure functions
def step(model, params, pair_list: PairList, state: State, neighbours="auto", kernel="auto") -> State:
    """One leapfrog step and, where a particle moved past half the skin, the rebuild of the
    pair array (batch-wide under ``vmap(axis_name=BATCH_AXIS)``).  Pure."""
    eng = _engine(model, neighbours, kernel)
    return eng.step(pair_list, params.astype(eng.scene.jdtype), state)


def rebuild(model, pair_list: PairList, state: State, neighbours="auto", kernel="auto") -> State:
    """The pair array rebuilt at ``state.position``, histories carried by pair identity.  Pure."""
    return _engine(model, neighbours, kernel).rebuild(pair_list, state)


def rollout(model, params, pair_list: PairList, state: State, n_steps: int, checkpoint: bool = False,
            batched: bool = False, params_batched: bool = False, block: int = 0, record=None,
            neighbours="auto", kernel="auto"):
    """``n_steps`` leapfrog steps of ``model`` in one ``lax.scan`` over a fixed pair array: pure
    (jit, vmap and grad through it; ``checkpoint``/``block``: rematerialised scans for reverse
    mode; ``record(state)``: a pytree stacked every step).  Returns (final state, records or None).
    Unlike :func:`chunk` it neither rebuilds nor checks capacities: the pair array must hold the
    contacts of the whole window (the sensitivities' and the accuracy harness's short windows)."""
    return _engine(model, neighbours, kernel).rollout(pair_list, params, state, n_steps, checkpoint=checkpoint,
                                                     batched=batched, params_batched=params_batched, block=block,
                                                     record=record)


def forces(model, params, state: State, neighbours="auto", kernel="auto"):
    """``(F, T or None, new histories)`` of ``state``: pairs, walls and gravity by the kernel the
    model resolves to (``kernel="jnp"``: the reference law).  Pure."""
    eng = _engine(model, neighbours, kernel)
    return eng.forces(params.astype(eng.scene.jdtype), state)


def kernel_of(model, neighbours="auto", kernel="auto") -> dict:
    """``{"kernel": ..., "neighbours": ...}``: what the model's steps actually run on (host)."""
    eng = _engine(model, neighbours, kernel)
    return dict(kernel=eng.kernel, neighbours=eng.nb.method)


def parts(model, params, pair_list: PairList = None, neighbours="auto", kernel="auto") -> dict:
    """The step's parts as named pure functions of a state, for profiles, benchmarks and the
    kernels' cross-checks: ``pairs`` (pair forces summed, by the model's kernel), ``pairs_ref``
    (the jnp law), ``pair_forces`` (the jnp law per pair: f, fn, contact, torques, u), ``forces``,
    ``integrate`` (forces + leapfrog + NaN check), ``trigger`` (the rebuild test), ``rebuild`` and ``advance`` (one whole step; both need ``pair_list``),
    ``walls`` and ``walls_ref`` (a drum: cylinder, bumps and caps, by the kernel and by jnp),
    ``leapfrog`` and ``leapfrog_ref`` (``(state, ref_position, acc_pairs, acc_walls) -> (position,
    velocity, omega, need)``: the update from packed accumulators and the rebuild trigger, natively where
    the engine's step does it so, and in jnp),
    and for the jnp column sweep ``windows``, ``count`` and ``sweep`` (its stages).  Each
    returns arrays (jit them); none is a different physics from :func:`step`'s."""
    eng = _engine(model, neighbours, kernel)
    sc = eng.scene
    p = params.astype(sc.jdtype)

    def t(s):
        return s.step * jnp.asarray(sc.dt, s.position.dtype)

    out = {
        "pairs": lambda s: eng.pair_accumulate(p, s),
        "pairs_ref": lambda s: eng.pair_accumulate_ref(p, s.position, s.velocity, s.omega, s.particles, s.pairs),
        "pair_forces": lambda s: eng.pair_forces(p, s),
        "forces": lambda s: eng.forces(p, s),
        "integrate": lambda s: eng.integrate(p, s),
        "trigger": lambda s: eng.needs_rebuild(s),
    }
    def lf(f):
        return lambda s, ref, accp, accw: f(p, s.position, s.velocity, s.omega, s.particles, ref, accp, accw)
    out["leapfrog_ref"] = lf(eng.leapfrog_ref)
    out["leapfrog"] = lf(eng.native_leapfrog) if eng.native_leapfrog is not None else out["leapfrog_ref"]
    if pair_list is not None:
        out["rebuild"] = lambda s: eng.rebuild(pair_list, s)
        out["advance"] = lambda s: eng.advance(pair_list, p, s)
    if sc.cylinder is not None:
        def ref(s):
            return eng.cylinder_accumulate_ref(p, s.position, s.velocity, s.omega, s.particles, s.wall_u, t=t(s))
        out["walls_ref"] = ref
        out["walls"] = (lambda s: eng.native_walls(p, s)) if eng.native_walls is not None else ref
    if pair_list is not None and eng.nb.method == "sweep":
        nb, cap = eng.nb, pair_list.cap
        out["windows"] = lambda s: nb.sweep_windows(s.position, cap)[2]
        out["count"] = lambda s: nb.count(s.position, s.particles.diameter, cap)
        out["sweep"] = lambda s: nb.sweep_pairs(s.position, s.particles.diameter, cap)
    return out


def capacity(model, position, diameter, grow: float = None, neighbours="auto", kernel="auto") -> Capacity:
    """Capacities measured from a bed (host): the pair array with the builder's margin
    (``grow``: another margin)."""
    return _capacity(model, position, diameter, grow, neighbours, kernel)


def _capacity(model, position, diameter, grow, neighbours, kernel) -> Capacity:
    # a name of its own: init's argument ``capacity`` shadows the public function there
    nb = _engine(model, neighbours, kernel).nb
    kw = {} if grow is None else dict(grow=grow)
    return nb.allocate_capacity(jnp.asarray(position), jnp.asarray(diameter), **kw)


def grown(model, cap: Capacity, error: int, neighbours="auto", kernel="auto") -> Capacity:
    """The capacities after an overflow with error bits ``error`` (the overflowing ones grown)."""
    return _engine(model, neighbours, kernel).nb.grown(cap, int(error))


@x64
def pairs_needed(model, pair_list: PairList, state: State, batched: bool = False, neighbours="auto",
                 kernel="auto") -> int:
    """The most pair slots any member of ``state`` needs now (compiled once per capacity)."""
    nb = _engine(model, neighbours, kernel).nb
    cap, tmpl = pair_list.cap, pair_list.template

    def need(s):
        return nb.count(s.position, s.particles.diameter, cap, tmpl)
    return int(jnp.max(nb.compiled(("fit",) + _lists_key(pair_list) + (batched,),
                                   jax.vmap(need) if batched else need)(state)))


def overflowed(state) -> bool:
    """Whether any capacity of the pair array was exceeded since the state was built (host)."""
    return bool(np.any(np.asarray(state.error) != 0))


# ------------------------------------------------------------------ compiled, cached
def _lists_key(pair_list: PairList):
    """A value key of the static pair structure: its capacities and, for the jax-md builder, its
    template's static capacities and (small, constant) arrays; two equal templates share one
    program (the one compiled with the first closes over values equal to the second's)."""
    t = pair_list.template
    if t is None:
        return (pair_list.cap, None)
    leaves = jax.tree_util.tree_leaves(t)
    return (pair_list.cap, getattr(t, "max_occupancy", None), getattr(t, "cell_list_capacity", None),
            str(getattr(t, "format", None)),
            tuple((tuple(np.shape(x)), str(np.asarray(x).dtype), np.asarray(x).tobytes()) for x in leaves))


@x64
def chunk(model, pair_list: PairList, n: int, batched: bool = False, params_batched: bool = False,
          neighbours="auto", kernel="auto"):
    """``fn(params, state) -> state``: ``n`` steps in one ``lax.scan``, jitted, kept by
    (model, pair list, n, batching): equal models share it."""
    model = as_model(model)
    nb, k = resolve(model, neighbours, kernel)
    eng = _engine(model, nb, k)
    key = (model, nb, k, _threads(), _lists_key(pair_list), int(n), bool(batched), bool(params_batched))

    def make():
        def f(params, state):
            s, _ = eng.rollout(pair_list, params, state, int(n), batched=batched, params_batched=params_batched)
            return s
        return jax.jit(f)
    return _lru(_CHUNKS, key, make, CHUNK_CACHE)


@x64
def pair_list(model, position, cap: Capacity, neighbours="auto", kernel="auto") -> PairList:
    """The static pair-list structure for capacities ``cap`` around ``position`` (host)."""
    return _engine(model, neighbours, kernel).nb.lists(position, cap)


@x64
def build(model, lists: PairList, state: State, batched: bool = False, neighbours="auto",
          kernel="auto", active=None) -> State:
    """The pair array of ``state`` rebuilt for ``lists`` (new capacities), histories carried;
    compiled once per (builder, capacity, batching).  Sets ``state.error`` on an overflow.
    ``active`` (bool, one per member when batched): where False the native builder skips the
    work and returns an empty pair array, as a batch member that keeps its pairs gets inside the step."""
    nbr = _engine(model, neighbours, kernel).nb

    def one(s, a=None):
        pairs, err = nbr.build(lists, s.position, s.particles.diameter, s.pairs, a)
        if s.pairs.u is None:
            pairs = pairs.replace(u=None)
        return s.replace(pairs=pairs, ref_position=s.position, error=err)

    key = ("with_capacity",) + _lists_key(lists) + (batched, active is not None)
    f = nbr.compiled(key, jax.vmap(one) if batched else one)
    return f(state) if active is None else f(state, jnp.asarray(active))


@x64
def fit(model, state: State, cap: Capacity, batched: bool = False, neighbours="auto", kernel="auto"):
    """``(pair_list, state)`` with capacities grown from ``cap`` until the state's pair array
    fits (host loop; at most 30 growths)."""
    nbr = _engine(model, neighbours, kernel).nb
    for _ in range(30):
        pos0 = state.position[0] if batched else state.position
        lists = nbr.lists(pos0, cap)
        s = build(model, lists, state, batched, neighbours, kernel)
        err = int(jnp.max(s.error))
        if not err:
            return lists, s
        cap = nbr.grown(cap, err)
    raise SimulationError("could not find capacities that fit the initial state")


def regrow(model, pair_list: PairList, state: State, neighbours="auto", kernel="auto"):
    """After an overflow: ``(grown pair_list, state)`` rebuilt from ``state`` (the state
    before the chunk that overflowed), its error bits cleared."""
    cap = grown(model, pair_list.cap, int(np.max(np.asarray(state.error))) or ERR_PAIR_OVERFLOW, neighbours, kernel)
    return fit(model, state.replace(error=jnp.zeros_like(state.error)), cap, state.position.ndim == 3,
               neighbours, kernel)


@x64
def init(model, position, velocity=None, particles: Particles = None, omega=None, diameter=None,
         species=None, capacity: Capacity = None, neighbours="auto", kernel="auto"):
    """``(pair_list, state)``: a state at ``position`` with the pair array and the histories
    the model's effects need (host side: the capacities are measured from the bed).  No
    coefficient enters a state, so none is asked for."""
    model = as_model(model)
    dt = model.jdtype
    if particles is None:
        particles = make_particles(model, diameter, species)
    pos = np.asarray(position, np.float64)
    N = particles.diameter.shape[0]
    vel = np.zeros_like(pos) if velocity is None else np.asarray(velocity, np.float64)
    om = None
    if model.spin:
        om = jnp.asarray(np.zeros((N, 3)) if omega is None else np.asarray(omega, np.float64), dt)
    H = model.history_width          # floats of history per contact, from the registry's entries
    hist = H > 0
    wall_u = jnp.zeros((N, H), dt) if (hist and model.cylinder is not None and model.cylinder.rough) else None
    nr = len(model.rough_planes)
    plane_u = jnp.zeros((nr, N, H), dt) if (hist and nr) else None
    posj = jnp.asarray(pos, dt)
    if capacity is None:
        capacity = _capacity(model, posj, particles.diameter, None, neighbours, kernel)
    P = capacity.pairs
    pairs = Pairs(jnp.full((P,), N, jnp.int32), jnp.full((P,), N, jnp.int32),
                  jnp.zeros((P, H), dt) if hist else None)
    st = State(position=posj, velocity=jnp.asarray(vel, dt), omega=om, particles=particles, pairs=pairs,
               wall_u=wall_u, plane_u=plane_u, ref_position=posj, step=jnp.int32(0),
               error=jnp.int32(0), bad=jnp.full((3,), -1, jnp.int32), n_rebuilds=jnp.int32(0))
    return fit(model, st, capacity, False, neighbours, kernel)


# ------------------------------------------------------------------ the native self-test
def check_native():
    """Run the native kernels' self-test once per library (a marker file beside it,
    :func:`jaxgran.native.self_test_marker`): native against jnp forces on a small dense bed.
    A library that fails it is turned off (:func:`jaxgran.native.refuse`) and the jnp kernels
    run.  Called before any engine that may use the native kernels is built."""
    if _NATIVE_CHECKED or not native.available():
        return
    _NATIVE_CHECKED.append(True)
    marker = native.self_test_marker()
    if marker.exists():
        return
    try:
        # eager even when the first engine is built inside someone's jit trace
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
    m = sc.model
    ini = initial.drum_initial(sc, 40, seed=1)
    pl, st = init(m, ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species,
                  neighbours="sweep", kernel="jnp")
    p = sc.params.astype(jnp.float64)
    for _ in range(2):
        st = chunk(m, pl, 50, neighbours="sweep", kernel="jnp")(p, st)
    want = Engine(m, kernel="jnp").forces(p, st)      # fresh engines: the cached ones wait on this test
    got = Engine(m, kernel="native").forces(p, st)
    for name, g, w in zip(("force", "torque"), got[:2], want[:2]):
        g, w = np.asarray(g), np.asarray(w)
        scale = float(np.max(np.abs(w))) or 1.0
        err = float(np.max(np.abs(g - w)))
        if not np.isfinite(err) or err > 1e-9 * scale:
            return f"self-test: native {name} differs from the jnp reference by {err:.3g} (scale {scale:.3g})"
    return None


def functions(model, neighbours: str = "auto", kernel: str = "auto"):
    """``(init_fn, step_fn, regrow)`` bound to one model (see :func:`jaxgran.driver.simulate`);
    ``step_fn(pair_list, params, state)`` keeps the order that ``simulate`` has always had, so
    that ``partial(step_fn, pair_list)`` is the vmappable ``(params, state)`` function."""
    model = as_model(model)

    def step_fn(pair_list, params, state):
        return step(model, params, pair_list, state, neighbours, kernel)
    return (partial(init, model, neighbours=neighbours, kernel=kernel), step_fn,
            partial(regrow, model, neighbours=neighbours, kernel=kernel))
