"""The Model is the one static input of the compiled core: equal models share one engine and
one compiled program, whatever their coefficients, and the shared program computes each
coefficient set exactly as a program of its own would."""
import numpy as np
import jax
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import core, initial, scenes


def _bed(**kw):
    sc = scenes.drum(D=8.0, L=8.0, ends="periodic", dtype="float64", **kw)
    return sc, initial.drum_initial(sc, 80, seed=3)


def _run(sc, ini, n=200):
    sim = jg.Simulation(sc, chunk=100)
    st = sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    return sim, sim.run(st, n)


def test_equal_models_share_one_engine_and_one_compiled_chunk():
    a, ini = _bed()
    b, _ = _bed(mu=0.3, gamma_s=3.0, k_s=200.0)           # other coefficients, the same program
    assert a.model == b.model
    sa, ra = _run(a, ini)
    before = core.cache_info()
    sb, rb = _run(b, ini)
    assert sa.lists == sb.lists
    assert core.chunk(a.model, sa.lists, 100) is core.chunk(b.model, sb.lists, 100)
    assert core.cache_info() == before                    # b compiled nothing of its own
    # the coefficients are an argument of the shared program, not constants baked into it
    assert not np.array_equal(np.asarray(ra.position), np.asarray(rb.position))
    core.clear_cache()
    _, fresh = _run(b, ini)
    np.testing.assert_array_equal(np.asarray(rb.position), np.asarray(fresh.position))
    np.testing.assert_array_equal(np.asarray(rb.omega), np.asarray(fresh.omega))


def test_another_model_gets_another_program():
    a, ini = _bed()
    c, _ = _bed(contact=jg.ContactModel(history="none"))
    core.clear_cache()
    sa, _ = _run(a, ini, 100)
    one = core.cache_info()["engines"]
    sc_, rc = _run(c, ini, 100)
    assert core.cache_info()["engines"] == one + 1 and rc.pairs.u is None


def test_the_pure_step_is_jit_vmap_and_grad_able_on_a_model():
    sc, ini = _bed()
    m = sc.model
    pl, st = core.init(m, ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
    p = sc.params.astype(jnp.float64)
    ref = jg.Simulation(sc, chunk=30).run(st, 30)

    def roll(params, s):
        return jg.rollout(lambda x: core.step(m, params, pl, x), s, 30)[0]
    with jax.enable_x64(True):
        out = jax.jit(roll)(p, st)
        np.testing.assert_array_equal(np.asarray(out.position), np.asarray(ref.position))

        def kinetic(mu):
            s = roll(p.set_pair("mu", 1, 1, mu), st)
            return jnp.sum(s.particles.mass[:, None] * s.velocity ** 2)
        g = jax.grad(kinetic)(jnp.float64(0.5))
        assert np.isfinite(float(g))
        two = jax.vmap(roll, in_axes=(None, 0))(p, jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), st))
        np.testing.assert_array_equal(np.asarray(two.position[1]), np.asarray(out.position))
