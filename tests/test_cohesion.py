"""The cohesive DMT normal law (LAMMPS GRANULAR's ``normal dmt``) against physics: the pull-off
force of two spheres is 4 pi w R_eff, a damped pair comes to rest at the overlap where the Hertz
force balances it, an undamped pair escapes exactly when its kinetic energy exceeds the work of
adhesion (3/5) F_po delta_0, and a drum's angle of repose rises with the surface energy."""
import numpy as np
import pytest
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import core, initial, scenes
from jaxgran.scene import ContactModel, D_SMALL

K_N, W = 1000.0, 0.3
D = D_SMALL
R_EFF = D / 4                                   # two equal spheres: r r / (r + r)
F_PO = 4 * np.pi * W * R_EFF                    # DMT pull-off force
DELTA0 = (F_PO / K_N) ** (2 / 3)                # where k_n delta^{3/2} balances it


def pair_scene(damping="none", w=W, dtype="float64"):
    cm = ContactModel(normal="dmt", damping=damping, friction="none", history="none")
    return scenes.box_scene(half=6.0, dtype=dtype, contact=cm, k_n=K_N, cohesion=w)


def pair(sc, overlap, v_apart, n_steps, kernel="auto"):
    """Two equal spheres along x at ``overlap``, moving apart at relative speed ``v_apart``;
    returns the centre distance every step."""
    r0 = D - overlap
    sim = jg.Simulation(sc, kernel=kernel)
    st = sim.init_state([[-r0 / 2, 0, 0], [r0 / 2, 0, 0]], [[-v_apart / 2, 0, 0], [v_apart / 2, 0, 0]],
                        diameter=[D, D], species=[0, 0])
    _, rec = sim.rollout(sc.params, st, n_steps, record=lambda s: s.position[1, 0] - s.position[0, 0])
    return np.asarray(rec), float(st.particles.mass[0])


@pytest.mark.parametrize("kernel", ["jnp", "native"])
def test_the_pull_off_force_of_two_spheres_is_4_pi_w_r_eff(kernel):
    sc = pair_scene()
    sim = jg.Simulation(sc, kernel=kernel)
    for ov, want in ((1e-9, -F_PO), (DELTA0, 0.0), (2 * DELTA0, K_N * (2 * DELTA0) ** 1.5 - F_PO)):
        r0 = D - ov
        st = sim.init_state([[-r0 / 2, 0, 0], [r0 / 2, 0, 0]], diameter=[D, D], species=[0, 0])
        F = np.asarray(core.forces(sc.model, sc.params, st, kernel=kernel)[0])
        # force on the right-hand sphere along +x: positive pushes it away
        assert F[1, 0] == pytest.approx(want, abs=1e-9 * F_PO + 1e-6 * abs(want)), (kernel, ov)
        np.testing.assert_allclose(F[0], -F[1], atol=1e-14)        # Newton's third law
    # outside contact nothing acts: DMT is not "beyond contact" (as LAMMPS's)
    st = sim.init_state([[-D / 2 - 1e-6, 0, 0], [D / 2 + 1e-6, 0, 0]], diameter=[D, D], species=[0, 0])
    assert not np.any(np.asarray(core.forces(sc.model, sc.params, st, kernel=kernel)[0]))


def test_a_damped_pair_comes_to_rest_at_the_dmt_overlap():
    sc = pair_scene(damping="viscous")
    r, _ = pair(sc, 1e-4, 0.0, 6000)
    overlap = D - r[-1]
    assert overlap == pytest.approx(DELTA0, rel=1e-4)
    assert np.ptp(r[-500:]) < 1e-6 * D


def test_an_undamped_pair_escapes_only_above_the_work_of_adhesion():
    """From delta_0 the pair must climb (3/5) F_po delta_0 = E(0) - E(delta_0), E = (2/5) k delta^{5/2}
    - F_po delta: with no damping it escapes iff m_eff v^2 / 2 exceeds it (leapfrog: within 5 %)."""
    sc = pair_scene()
    m = float(jg.make_particles(sc, np.array([D]), np.array([0])).mass[0])
    v_star = np.sqrt(2 * (0.6 * F_PO * DELTA0) / (m / 2))
    for f, escapes in ((0.95, False), (1.05, True)):
        r, _ = pair(sc, DELTA0, f * v_star, 4000)
        assert (r[-1] > D + 0.01) == escapes, (f, r[-1] - D)
        if not escapes:
            assert r.max() < D + 1e-9                      # never left the contact (no beyond-contact force)
    # without cohesion the slowest pair separates
    r, _ = pair(pair_scene(w=0.0), 1e-6, 0.05 * v_star, 4000)
    assert r[-1] > D + 0.01


def repose(w, revolutions=1.0, seed=3):
    """Dynamic angle of repose of a small periodic drum of small spheres after ``revolutions``."""
    cm = ContactModel(normal="dmt")
    sc = scenes.drum(D=10.0, L=7.0, ends="periodic", dtype="float32", omega=0.3, contact=cm, k_n=K_N,
                     cohesion=w)
    ini = initial.drum_initial(sc, 220, seed=seed, big_number_fraction=0.0)
    sim = jg.Simulation(sc, chunk=500)
    st = sim.fit(sim.init_state(ini.position, ini.velocity, diameter=ini.start_diameter, species=ini.species))
    st = sim.run(st, int(sc.steps_per_revolution() * 0.5), params=sc.params.replace(omega=jnp.asarray(0.0)))
    meas = jg.measures.make_measure(sc)
    st = sim.run(st, int(sc.steps_per_revolution() * revolutions) // 2)
    angles = []
    for _ in range(4):
        st = sim.run(st, int(sc.steps_per_revolution() * revolutions) // 8)
        angles.append(float(meas(st)["repose_deg"]))
    return float(np.mean(angles))


def test_a_cohesive_drum_stands_steeper():
    """Bond number F_po / (m g) of 0, 4 and 12: the bed's dynamic angle of repose rises with w
    (measured, seed 3: 16.6, 19.2 and 30.6 degrees)."""
    m = scenes.drum().density * np.pi * D ** 3 / 6
    bo = [0.0, 4.0, 12.0]
    angles = [repose(b * m * 5.0 / (np.pi * D)) for b in bo]
    assert angles[0] < angles[1] < angles[2], angles
    assert angles[2] - angles[0] > 8.0, angles
