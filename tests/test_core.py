"""The functional core: init_fn / step_fn / rollout, the public pair list, and the batch-wide
rebuild decision taken from the vmap axis itself."""
from functools import partial

import numpy as np
import jax
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import initial, scenes
from jaxgran.state import ERR_PAIR_OVERFLOW


def _bed(seed=1, n=90):
    sc = scenes.drum(D=8.0, L=8.0, ends="periodic", dtype="float64")
    ini = initial.drum_initial(sc, n, seed=seed)
    return sc, ini


def test_functional_core_reproduces_the_host_loop_bit_for_bit():
    sc, ini = _bed()
    init_fn, step_fn, _ = jg.simulate(sc)
    pl, st = init_fn(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    assert isinstance(pl, jg.PairList) and hash(pl) is not None and not jg.overflowed(st)
    # three compiled chunks of 100 steps, as the host loop runs them
    chunk = jax.jit(lambda p, x: jg.rollout(partial(step_fn, pl, p), x, 100)[0])
    s = st
    for _ in range(3):
        s = chunk(sc.params, s)
    sim = jg.Simulation(sc, chunk=100)
    ref = sim.run(sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species), 300)
    assert int(s.n_rebuilds) > 2
    np.testing.assert_array_equal(np.asarray(s.position), np.asarray(ref.position))
    np.testing.assert_array_equal(np.asarray(s.velocity), np.asarray(ref.velocity))


def test_members_rebuild_on_their_own_criterion_and_the_named_axis_keeps_one_branch():
    """Under vmap every member rebuilds when its own criterion fires, with or without the named
    axis (the same rebuild counts and the same bits); only the named axis keeps the rebuild a branch
    taken when some member needs it (plain vmap turns the cond into a select, building every step)."""
    sc, ini_a = _bed(seed=1)
    _, ini_b = _bed(seed=7)
    init_fn, step_fn, _ = jg.simulate(sc)
    pl, a = init_fn(ini_a.position, ini_a.velocity, diameter=ini_a.start_diameter, species=ini_a.species)
    _, b = init_fn(ini_b.position, ini_b.velocity, diameter=ini_b.start_diameter, species=ini_b.species)
    P = max(a.pairs.i.shape[0], b.pairs.i.shape[0])
    sim = jg.Simulation(sc)
    sim.adopt(a)
    batch = sim.stack([a, b])
    pl = sim.lists
    assert pl.cap.pairs == P
    named = jax.vmap(partial(step_fn, pl), in_axes=(None, 0), axis_name=jg.BATCH_AXIS)
    plain = jax.vmap(partial(step_fn, pl), in_axes=(None, 0))

    def run(step, x):
        f = jax.jit(lambda x: jg.rollout(lambda y: step(sc.params, y), x, 200)[0])
        return f(f(x))
    sn, sp = run(named, batch), run(plain, batch)
    rn, rp = np.asarray(sn.n_rebuilds), np.asarray(sp.n_rebuilds)
    assert rp[0] != rp[1]
    np.testing.assert_array_equal(rn, rp)
    np.testing.assert_array_equal(np.asarray(sn.position), np.asarray(sp.position))
    texts = [jax.jit(lambda x, f=f: f(sc.params, x)).lower(batch).as_text() for f in (named, plain)]
    branches = [t.count("stablehlo.case") + t.count("stablehlo.if") for t in texts]
    assert branches[0] > branches[1]
    # the host loop's batched run is the named-axis program
    ref = sim.run(batch, 400, chunk=200)
    np.testing.assert_array_equal(np.asarray(ref.position), np.asarray(sn.position))


def test_overflow_flag_and_regrow():
    sc, ini = _bed()
    init_fn, step_fn, regrow = jg.simulate(sc)
    pl, st = init_fn(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    bad = st.replace(error=jnp.int32(ERR_PAIR_OVERFLOW))
    assert jg.overflowed(bad)
    pl2, st2 = regrow(pl, bad)
    assert pl2.cap.pairs > pl.cap.pairs and not jg.overflowed(st2)
    assert st2.pairs.i.shape[0] == pl2.cap.pairs


def test_the_static_model_is_hashable_and_apart_from_the_coefficients():
    a = scenes.drum(D=8.0, L=8.0)
    b = scenes.drum(D=8.0, L=8.0, k_s=0.0, mu=0.3, gamma_n=1.0)            # other coefficients, same program
    assert a.model == b.model and hash(a.model) == hash(b.model)
    assert {a.model: 1}[b.model] == 1
    for other in (scenes.drum(D=8.0, L=8.0, contact=jg.ContactModel(history="none")),
                  scenes.drum(D=8.0, L=8.0, wall_type="spheres"), scenes.drum(D=8.0, L=8.0, dtype="float64"),
                  scenes.drum(D=8.0, L=8.0, wall="big")):
        assert other.model != a.model
