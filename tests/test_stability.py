"""Hard cases stay numerically stable (issue: stability suite).

Each case asserts no NaN/Inf, bounded energy and no particle leaving the domain, in
value and (where defined) in gradient; failures must be reported with step, particle
and quantity."""
import math

import numpy as np
import jax
import jax.numpy as jnp
import pytest

import jaxgran as jg
from jaxgran import measures, scenes
from jaxgran.neighbours import Capacity

DS, DB = jg.D_SMALL, 1.8 * jg.D_SMALL


def energy(st):
    kt, kr = measures.kinetic_energy(st)
    return float(kt + kr)


def finite_state(st):
    for leaf in jax.tree_util.tree_leaves(st):
        a = np.asarray(leaf)
        if a.dtype.kind == "f":
            assert np.all(np.isfinite(a))


def pair_sim(pos, vel, diam, dtype="float64", half=8.0, **kw):
    sc = scenes.box_scene(half=half, dtype=dtype, **kw)
    sim = jg.Simulation(sc, chunk=50)
    st = sim.init_state(np.asarray(pos, float), np.asarray(vel, float), diameter=diam,
                        species=[0 if d < 1.5 else 1 for d in diam])
    return sc, sim, st


def test_coincident_centres_give_finite_forces_and_gradients():
    # full overlap stores 0.5 k_n d^2 = 630: the pair flies apart at ~25, so give it room
    sc, sim, st = pair_sim([[0.3, 0.1, 0.2], [0.3, 0.1, 0.2]], [[0.1, 0, 0], [0, 0.2, 0]], [DS, DS], half=40.0)
    out = sim.run(st, 200)
    finite_state(out)
    assert energy(out) < 0.5 * 1000.0 * DS ** 2 + energy(st)

    def loss(mu):
        p = sc.params.astype(jnp.float64).replace(mu=jnp.full((2, 2), mu))
        s, _ = sim.rollout(p, st, 50, checkpoint=True)
        return jnp.sum(s.position ** 2) + jnp.sum(s.omega ** 2)
    g = jax.grad(loss)(0.2)
    assert np.isfinite(float(g))


def test_particle_exactly_on_the_drum_axis():
    sc = scenes.drum(D=8.0, L=8.0, omega=0.2, dtype="float64", gravity=(0.0, -5.0, 0.0))
    sim = jg.Simulation(sc, chunk=100)
    st = sim.init_state([[0.0, 0.0, 4.0], [0.0, -2.0, 4.0]], [[0, 0, 0], [0, 0, 0]], diameter=[DS, 1.8 * DS - 0.1],
                        species=[0, 1])     # both species: S_r is defined (one species: NaN by design)
    m = measures.make_measure(sc)(st)       # S_r about an axis through a particle: finite
    assert np.isfinite(float(m["S_r"]))
    out = sim.run(st, 400)
    finite_state(out)
    assert float(jnp.max(jnp.hypot(out.position[:, 0], out.position[:, 1]))) < 4.0

    def loss(om):
        p = sc.params.astype(jnp.float64).replace(omega=om)
        s, _ = sim.rollout(p, st, 30, checkpoint=True)
        return jnp.sum(s.velocity ** 2) + measures.radial_segregation(s.position, s.particles.species)
    assert np.isfinite(float(jax.grad(loss)(0.2)))


def test_touching_contact_with_zero_sliding_velocity():
    # exactly touching, identical velocities: |v_s| = 0 in Eq. 3 and zero overlap
    x = 0.5 * DS
    sc, sim, st = pair_sim([[-x, 0, 0], [x, 0, 0]], [[0.1, 0.2, 0], [0.1, 0.2, 0]], [DS, DS])

    def loss(gs, mu, ks):
        p = sc.params.astype(jnp.float64).replace(gamma_s=jnp.full((2, 2), gs), mu=jnp.full((2, 2), mu),
                                                  k_s=jnp.full((2, 2), ks))
        s, _ = sim.rollout(p, st, 20, checkpoint=True)
        return jnp.sum(s.velocity ** 2) + jnp.sum(s.omega ** 2)
    val, g = jax.value_and_grad(loss, argnums=(0, 1, 2))(2.0, 0.1, 500.0)
    assert np.isfinite(float(val)) and all(np.isfinite(float(x)) for x in g)
    out = sim.run(st, 20)
    np.testing.assert_allclose(np.asarray(out.velocity), np.asarray(st.velocity), atol=1e-12)


def test_high_speed_impact_is_stable_and_dissipative():
    v = 30.0          # ten times the largest speeds seen in the drum (about Omega D/2 = 3)
    sc, sim, st = pair_sim([[-1.5, 0, 0], [1.5, 0, 0]], [[v / 2, 0, 0], [-v / 2, 0, 0]], [DS, DB], half=30.0)
    e0 = energy(st)
    out = sim.run(st, 150)
    finite_state(out)
    assert energy(out) < e0                     # the collision dissipates
    assert float(out.position[1, 0] - out.position[0, 0]) > 0   # no tunnelling through each other


def test_deep_initial_overlap_pushes_apart_with_bounded_energy():
    d = DS
    sc, sim, st = pair_sim([[-0.25 * d, 0, 0], [0.25 * d, 0, 0]], [[0, 0, 0], [0, 0, 0]], [d, d], half=30.0)
    pe0 = 0.5 * 1000.0 * (0.5 * d) ** 2
    out = sim.run(st, 150)
    finite_state(out)
    assert 0 < energy(out) < pe0
    assert float(out.position[1, 0] - out.position[0, 0]) > d


def test_column_static_load_gives_the_papers_base_overlap():
    n = 10
    sc = scenes.floor_scene(rough=True, dtype="float64", gravity=(0.0, -5.0, 0.0), half=12.0)
    sim = jg.Simulation(sc, chunk=10000)
    y = 0.5 * DS + np.arange(n) * DS * 0.999
    st = sim.init_state(np.c_[np.zeros(n), y, np.zeros(n)], diameter=np.full(n, DS), species=np.zeros(n, int))
    # the column's slowest mode is damped at only ~0.06 per time unit (gamma_n omega^2 / 2 k_n)
    st = sim.run(st, 40000)
    finite_state(st)
    base = 0.5 * DS - float(st.position[0, 1])
    m = float(st.particles.mass[0])
    expect = n * m * 5.0 / 1000.0          # the whole column's weight on the floor spring
    assert base == pytest.approx(expect, rel=0.03)
    assert base / DS == pytest.approx(0.05, abs=0.01)     # the paper's "about 5 %"
    assert energy(st) < 1e-6


def test_reset_and_coulomb_cap_switching_every_step():
    """A sphere on a rough plane driven by a tangential pull that flips every step between
    far above and below the friction limit: it slides, the Coulomb caps switch, |u|
    resets repeatedly, and the tangential force never exceeds the caps."""
    sc = scenes.floor_scene(rough=True, dtype="float64", gravity=(0.0, -5.0, 0.0))
    sim = jg.Simulation(sc, chunk=1)
    st = sim.init_state([[0, 0.5 * DS - 0.005, 0]], [[0.0, 0, 0]], diameter=[DS], species=[0])
    st = sim.run(st, 400)                    # come to rest on the plane
    mu = float(np.asarray(sc.params.mu)[0, 0])
    m = float(st.particles.mass[0])
    ur = float(np.asarray(sc.params.u_reset))
    us, ft = [], []
    for k in range(400):
        gx = 5.0 * (10 * mu if k % 2 else 0.2 * mu)
        p = sc.params.replace(gravity=np.array([gx, -5.0, 0.0]))
        v0 = float(st.velocity[0, 0])
        st = sim.run(st, 1, params=p)
        ft.append(m * (float(st.velocity[0, 0]) - v0) / sc.dt - m * gx)
        us.append(np.linalg.norm(np.asarray(st.plane_u)[0, 0]))
    finite_state(st)
    us, ft = np.asarray(us), np.abs(np.asarray(ft))
    assert np.all(us <= ur + 1e-9)
    assert np.sum(np.diff(us) < -0.5 * ur) >= 2          # reset several times
    fn = m * 5.0
    assert np.all(ft <= 2 * mu * fn * 1.05)              # viscous + spring, each capped at mu |f_n|
    assert ft.max() > 1.5 * mu * fn                      # ... and the caps were reached
    assert abs(float(st.position[0, 1]) - 0.5 * DS) < 0.05   # still on the plane


def test_compaction_overflows_capacities_and_replays_to_the_ample_result():
    """A loose lattice collapses into a dense pile at the bottom of a drum at rest: the
    pair array sized for the loose state overflows; the driver grows and replays."""
    sc = scenes.drum(D=12.0, L=8.0, omega=0.0, dtype="float64")
    g = np.arange(-4.2, 4.3, 1.4)
    X, Y, Z = np.meshgrid(g, g, np.arange(1.0, 7.5, 1.4), indexing="ij")
    pos = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    pos = pos[np.hypot(pos[:, 0], pos[:, 1]) < 4.6]
    pos += np.random.default_rng(0).uniform(-0.12, 0.12, pos.shape)   # so the lattice collapses into a pile
    n = len(pos)
    d = np.full(n, DS)
    sp = np.zeros(n, int)
    tight = jg.Simulation(sc, chunk=200)
    snug = jg.core.capacity(sc.model, pos, d, grow=1.0)
    need = int(np.sum(np.asarray(jg.Simulation(sc).init_state(pos, diameter=d, species=sp).pairs.i) < n))
    st = tight.init_state(pos, diameter=d, species=sp, capacity=Capacity(pairs=need, window=snug.window))
    st = tight.run(st, 1200)
    assert tight.stats["replays"] >= 1, tight.capacity
    assert tight.capacity.pairs > need
    ample = jg.Simulation(sc, chunk=200)
    st2 = ample.init_state(pos, diameter=d, species=sp, capacity=Capacity(pairs=20 * n, window=64))
    st2 = ample.run(st2, 1200)
    finite_state(st)
    np.testing.assert_allclose(np.asarray(st.position), np.asarray(st2.position), rtol=0, atol=1e-9)


def test_largest_dt_criterion():
    tc = scenes.drum().collision_time()
    with pytest.raises(jg.ConfigError, match="collision time"):
        scenes.drum(dt=tc / 5.5)
    # just inside the limit a loaded column (two contacts per particle) stays stable
    sc = scenes.floor_scene(rough=True, dtype="float64", gravity=(0.0, -5.0, 0.0), dt=tc / 6.05, half=12.0)
    sim = jg.Simulation(sc, chunk=100)
    n = 10
    y = 0.5 * DS + np.arange(n) * DS * 1.01
    st = sim.init_state(np.c_[np.zeros(n), y, np.zeros(n)], diameter=np.full(n, DS), species=np.zeros(n, int))
    e = []
    for _ in range(60):
        st = sim.run(st, 100)
        e.append(energy(st))
    finite_state(st)
    assert max(e[-10:]) < 0.1 * max(e[:10])      # oscillations decay: no growing mode
    assert 0.5 * DS - float(st.position[0, 1]) == pytest.approx(n * 5.0 / 1000.0, rel=0.3)


def test_nan_is_reported_with_step_particle_and_quantity():
    sc, sim, st = pair_sim([[-1.0, 0, 0], [1.0, 0, 0]], [[0, 0, 0], [0, 0, 0]], [DS, DS])
    st = sim.run(st, 50)
    bad = st.replace(velocity=st.velocity.at[1, 2].set(jnp.nan))
    with pytest.raises(jg.SimulationError) as e:
        sim.run(bad, 100)
    assert e.value.particle == 1 and e.value.step == 51
    assert e.value.quantity == "velocity"          # the cause, not the position it spoils next
    assert "step 51" in str(e.value) and "particle 1" in str(e.value)


def test_failed_run_keeps_the_last_good_checkpoint(tmp_path):
    from jaxgran import config as C, io
    from jaxgran.runner import Run
    cfg = C.load(None, ["scene.D=8.0", "scene.L=8.0", "initial.N=80", "run.revolutions=0.1",
                        "run.measure_every=0.02", "run.settle_stages=1"])
    run = Run.create(cfg, tmp_path / "r", log=lambda *a: None)
    run.execute(progress=False, max_chunks=1)
    run.save()
    good = io.read_run(tmp_path / "r")["checkpoint_attrs"]["step"]
    run.state = run.state.replace(position=run.state.position.at[5, 0].set(jnp.inf))
    with pytest.raises(jg.SimulationError):
        run.execute(progress=False)
    assert io.read_run(tmp_path / "r")["checkpoint_attrs"]["step"] == good


def test_two_level_checkpointing_with_a_remainder_equals_the_plain_scan():
    """rollout(block=...) when block does not divide n_steps: same trajectory, same record length."""
    sc, sim, st = pair_sim([[-0.6, 0, 0], [0.6, 0, 0]], [[0.3, 0, 0], [-0.3, 0, 0]], [DS, DS])
    if sim.lists is None:
        sim.adopt(st)
    rec = lambda s: s.position[0, 0]   # noqa: E731
    a, ya = sim.rollout(sc.params, st, 47, checkpoint=True, block=10, record=rec)
    b, yb = sim.rollout(sc.params, st, 47, record=rec)
    assert ya.shape == yb.shape == (47,)
    np.testing.assert_array_equal(np.asarray(a.position), np.asarray(b.position))
    np.testing.assert_array_equal(np.asarray(ya), np.asarray(yb))


@pytest.mark.parametrize("normal", ["hertz", "lj"])
def test_dt_is_checked_for_every_normal_law(normal):
    cm = jg.ContactModel(normal=normal)
    ok = scenes.drum(contact=cm, dt=0.005)                 # the paper's step is fine for both laws
    tc = ok.collision_time()
    assert 6 * 0.005 < tc < 1.0
    with pytest.raises(jg.ConfigError, match=f"the {normal} law linearised"):
        scenes.drum(contact=cm, dt=tc / 4)


def test_turning_drum_without_gravity_is_refused_in_words():
    with pytest.raises(jg.ConfigError, match="without gravity") as e:
        scenes.drum(gravity=(0.0, 0.0, 0.0), omega=0.2)
    assert "e+" not in str(e.value)          # no Froude number of 3e299


def test_the_accuracy_report_of_one_part_alone(tmp_path):
    """`jaxgran accuracy --parts collisions --out NEW` ended in a KeyError: the report read every part."""
    from jaxgran.harness import accuracy as A
    A.write_report({"device": "cpu", "jax": "x", "collisions": [
        dict(k_n=1000.0, dt=0.05, dtype="float64", case="small-small", error="too coarse")]}, tmp_path)
    text = (tmp_path / "accuracy_tables.md").read_text()
    assert "refused: too coarse" in text and (tmp_path / "accuracy.png").exists()
