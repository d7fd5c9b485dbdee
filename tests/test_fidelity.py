"""The physics the paper's claims need: particle-wall coefficients, the rough wall of
fixed spheres (a drum without the restoring spring must tumble), the presegregated
start, and ensembles that resolve their sub-models per member."""
import numpy as np
import pytest
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import config as C
from jaxgran import ensemble as E
from jaxgran import initial, scenes, walls
from jaxgran.scene import ConfigError


def test_wall_tables_follow_the_reading_and_overrides():
    own = C.scene_from(C.load(None, ["wall.coefficients='own'"])).params
    assert own.wall_mu is None                                       # read live from the pair table
    np.testing.assert_allclose(np.asarray(own.wall_table("mu")), [0.1, 0.5])
    p = own.replace(mu=np.array([[0.2, 0.1], [0.1, 0.7]]))
    np.testing.assert_allclose(np.asarray(p.wall_table("mu")), [0.2, 0.7])   # the walls follow the pairs
    big = C.scene_from(C.load(None, ["wall.coefficients='big'"])).params
    np.testing.assert_allclose(big.wall_mu, [0.5, 0.5])
    np.testing.assert_allclose(big.wall_gamma_s, [10.0, 10.0])
    one = C.scene_from(C.load(None, ["wall.mu.s=0.3", "wall.gamma_s=4"])).params
    np.testing.assert_allclose(one.wall_mu, [0.3, 0.5])
    np.testing.assert_allclose(one.wall_gamma_s, [4.0, 4.0])
    with pytest.raises(ConfigError, match="wall.coefficients"):
        C.load(None, ["wall.coefficients='glue'"])
    with pytest.raises(ConfigError, match="wall.mu.s"):
        C.load(None, ["wall.mu.s=-0.5"])
    with pytest.raises(ConfigError, match="wall_mu"):
        jg.default_params(2, wall_mu=[0.1, 0.2, 0.3])


def test_wall_force_uses_the_wall_table_not_the_pair_table():
    """A small sphere sliding on the rotating wall: its tangential force is capped by the
    wall's mu for its species, whatever the pair table says."""
    sc = scenes.drum(D=10.0, L=10.0, ends="periodic", dtype="float64", wall_type="smooth", contact=jg.ContactModel(history="none"))
    pos = np.array([[0.0, -5.0 + 0.45, 5.0]])      # overlap 0.05 with the wall (d = 1)
    parts = jg.driver.make_particles(sc, np.array([1.0]), np.array([0]))
    vel = jnp.zeros((1, 3))
    law = jg.contact.law_for(sc)
    for mu_w in (0.05, 0.3):
        p = sc.params.replace(omega=np.float64(5.0), wall_mu=np.array([mu_w, mu_w])).astype(jnp.float64)
        F, T, _ = walls.cylinder_forces(law, sc, p, jnp.asarray(pos), vel, jnp.zeros((1, 3)), parts, None, sc.dt)
        fn = abs(float(F[0, 1]))
        ft = abs(float(F[0, 0]))
        assert ft == pytest.approx(mu_w * fn, rel=1e-9)               # fast wall: Coulomb-capped


def _slab(ks, wall, spring="pairs", revolutions=4.0):
    own = spring == "own"
    sets = ["scene.D=15.0", "scene.L=10.0", "scene.ends='periodic'", f"params.k_s={ks}", f"wall.type='{wall}'",
            f"wall.spring='{spring}'", "scene.history=" + ("'none'" if ks == 0 and not own else "'spring'"),
            f"run.revolutions={revolutions}", "run.measure_every=0.25", "run.snapshot_every=10",
            "run.checkpoint_every=10", "initial.fill=0.3", "run.settle_stages=4"]
    return C.load(None, sets, small_default=False)


@pytest.mark.parametrize("wall,spring,tumbles", [("smooth", "pairs", False), ("spheres", "pairs", True),
                                                 ("smooth", "own", True)])
def test_drum_without_the_restoring_spring_tumbles_with_a_rough_wall_or_the_walls_spring(tmp_path, wall, spring,
                                                                                          tumbles):
    """k_s = 0 (runs M, N, O): on the smooth curved wall without a spring the bed slides and
    stops; lined with fixed spheres, or with the wall keeping its own restoring spring, it
    is lifted and flows (docs/model.md, 'Wall readings')."""
    run = jg.Run.create(_slab(0.0, wall, spring), tmp_path / "r", force=True, log=lambda *a: None)
    run.execute(progress=False)
    rev = np.asarray(run.series["revolutions"])
    late = rev >= 2.0
    speed = float(np.mean(np.asarray(run.series["surface_speed"])[late]))
    repose = float(np.mean(np.asarray(run.series["repose_deg"])[late]))
    if tumbles:
        assert speed > 0.3 and repose > 15.0
    else:
        assert speed < 0.1 and repose < 20.0


@pytest.mark.parametrize("wall,tol", [("smooth", 0.75), ("spheres", 0.5)])
def test_presegregated_start_is_split_at_half_the_solid_volume_and_settles_level_and_sharp(wall, tol):
    # measured (seed 3): 0.56 on the smooth wall (the default), under 0.5 on the sphere-lined one
    sc = scenes.drum(D=15.0, L=30.0, wall_type=wall)
    n = initial.n_from_fill(0.3, 15.0, 30.0)
    ini = initial.drum_initial(sc, n, seed=3, arrangement="presegregated")
    big = ini.species == 1
    z = ini.position[:, 2]
    assert np.all(z[big] > 15.0) and np.all(z[~big] < 15.0)
    vol = ini.diameter ** 3
    assert vol[big].sum() == pytest.approx(vol[~big].sum(), rel=0.05)      # equal solid volumes
    assert np.all(ini.start_diameter == ini.diameter)                      # each particle has a site of its size
    sim = jg.Simulation(sc)
    st = initial.settle(sim, ini, stages=2)
    x = np.asarray(st.position)
    z = x[:, 2]
    assert np.mean(z[big] < 14.0) < 0.02 and np.mean(z[~big] > 16.0) < 0.02   # sharp at L/2
    top = x[:, 1] + 0.5 * ini.diameter

    def level(sel):   # the free surface of one half (measures.column_heights), central columns
        h = np.asarray(jg.measures.column_heights(jnp.asarray(x[sel]), jnp.asarray(top[sel]), 7.5, L=30.0))
        return np.nanmean(h[4:11])
    # level to a quarter of a big diameter (the old start left the big half a heap ~D/3 high)
    assert abs(level(~big) - level(big)) < tol


def test_a_coefficient_at_zero_keeps_its_sub_model_and_named_choices_get_their_programs():
    """The sub-models are named, never inferred from a zero coefficient: a grid through
    k_s = 0 shares one program (the k_s = 0 member computes the spring with zero stiffness,
    the same forces as no spring), a grid over the named choice gets a program per choice."""
    cfg = C.load(None, ["scene.D=8.0", "scene.L=8.0", "initial.N=100", "scene.ends='periodic'"])
    same = E.groups(E.members(cfg, seeds=1, grid={"params.k_s": [0.0, 500.0]}))
    assert len(same) == 1 and "history" in C.scene_from(same[0][0][0]).effects
    named = E.groups(E.members(cfg, seeds=1, grid={"scene.history": ["spring", "none"]}))
    assert len(named) == 2
    assert sorted("history" in C.scene_from(g[0][0]).effects for g in named) == [False, True]
    # the k_s = 0 spring gives the same forces as no spring: the same 200 steps from one state
    out = {}
    for tang in ("spring", "none"):
        c = C.apply_sets(cfg, ["params.k_s=0.0", f"scene.history='{tang}'", "scene.dtype='float64'"])
        sc = C.scene_from(c)
        ini = initial.drum_initial(sc, 100, seed=4)
        sim = jg.Simulation(sc, chunk=100)
        st = sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species)
        out[tang] = np.asarray(sim.run(st, 200).position)
    np.testing.assert_allclose(out["spring"], out["none"], atol=1e-9)


def test_gradient_at_a_zero_coefficient_is_computed_not_compiled_away():
    from jaxgran import sensitivity as S
    sc = scenes.drum(D=8.0, L=8.0, ends="periodic", dtype="float64", k_s=0.0)
    assert sc.history == "spring"
    sim = jg.Simulation(sc, chunk=100)
    ini = initial.drum_initial(sc, 80, seed=2)
    st = initial.settle(sim, ini, stages=2, steps_per_stage=100, final_steps=200)
    _, g = S.pathwise(sim, st, lambda s: jnp.sum(s.position[:, 1]), 100, {"k_s": 0.0})
    assert g["k_s"] != 0.0 and np.isfinite(g["k_s"])
