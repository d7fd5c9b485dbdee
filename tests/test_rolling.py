"""Rolling resistance (LAMMPS GRANULAR's ``rolling sds``) against physics: a sphere rolling to
rest on a rough plane stops where the constant rolling torque mu_r |f_n| R says it must, the
distance scales as 1/mu_r, without the sub-model it does not stop, and between two spheres the
rolling torques are equal and opposite (angular momentum conserved)."""
import numpy as np
import pytest
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import scenes
from jaxgran.scene import ContactModel, D_SMALL

G, V0, K_N = 5.0, 1.0, 1000.0
# the floor's grip: rolling without slipping needs a friction mu_r m g R h/(I + m h^2) ~ mu_r m g/1.4,
# within LAMMPS's one cap mu m g for the mu_r below (with the paper's mu_ss = 0.1 it slides at mu_r = 0.2)
MU = 0.5


def roll(history="spring", rolling="sds", mu_r=0.1, k_r=2000.0, gamma_r=1.0, t_end=4.0, dt=0.005):
    """A small sphere launched rolling without slipping along +x on the floor y = 0."""
    d = D_SMALL
    sc = scenes.floor_scene(rough=True, dt=dt, dtype="float64", gravity=(0.0, -G, 0.0),
                            contact=ContactModel(history=history, rolling=rolling), k_n=K_N, mu=MU,
                            k_r=k_r, gamma_r=gamma_r, mu_r=mu_r)
    m = sc.density * np.pi * d ** 3 / 6
    h = 0.5 * d - m * G / K_N                                 # resting height: the spring's overlap
    sim = jg.Simulation(sc)
    st = sim.init_state([[-3.0, h, 0.0]], [[V0, 0.0, 0.0]], omega=[[0.0, 0.0, -V0 / h]], diameter=[d], species=[0])
    n = int(round(t_end / dt))
    _, rec = sim.rollout(sc.params, st, n, record=lambda s: (s.position, s.velocity, s.omega))
    x, v, w = (np.asarray(a)[:, 0] for a in rec)
    return dict(x=x[:, 0] + 3.0, v=v[:, 0], slip=v[:, 0] + w[:, 2] * h, m=m, r=0.5 * d, h=h, I=m * d ** 2 / 10)


def stopping_distance(r, mu_r):
    """v0^2 / (2a): a constant torque mu_r m g R on a sphere that rolls without slipping about an
    arm h (the wall law's contact point) has a = mu_r g R h m / (I + m h^2); 7 v0^2/(10 mu_r g) at h = R."""
    a = mu_r * G * r["r"] * r["h"] * r["m"] / (r["I"] + r["m"] * r["h"] ** 2)
    return V0 ** 2 / (2 * a)


@pytest.mark.parametrize("history", ["spring", "lammps"])
def test_a_sphere_rolls_to_rest_at_the_analytic_distance(history):
    for mu_r in (0.1, 0.2):
        r = roll(history, mu_r=mu_r)
        stop = int(np.argmax(r["v"] <= 0))
        assert stop > 0, "the sphere did not stop"
        s = stopping_distance(r, mu_r)
        assert abs(r["x"][stop] - s) < 0.01 * s, (mu_r, r["x"][stop], s)
        # it rolled (a slip of a few per cent while the friction takes up the torque, then none)
        # and stays put once stopped (the rolling spring holds it)
        slip = np.abs(r["slip"][:stop])
        assert slip.max() < 0.1 * V0 and slip.mean() < 0.01 * V0, (slip.max(), slip.mean())
        assert np.ptp(r["x"][stop:]) < 0.01 * s          # the springs unload: a recoil of ~F/k_s


def test_without_rolling_resistance_the_sphere_keeps_rolling():
    r = roll(rolling="none")
    assert r["v"][-1] > 0.99 * V0 and r["x"][-1] > 0.99 * V0 * 4.0


def test_pair_rolling_torques_are_equal_and_opposite():
    """Two spheres held pressed together between two smooth planes (normal forces through the
    centres, along the line of centres), spinning against each other like meshed gears (no
    slip at the contact): the rolling resistance brakes the relative spin, and the total angular
    momentum about the line's centre, orbital plus spin, is conserved."""
    d = D_SMALL
    walls = (jg.Plane((-0.98 * d, 0.0, 0.0), (1.0, 0.0, 0.0)), jg.Plane((0.98 * d, 0.0, 0.0), (-1.0, 0.0, 0.0)))
    pos = np.array([[-0.49 * d, 0.0, 0.0], [0.49 * d, 0.0, 0.0]])
    omega = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, -2.0]])

    def run(rolling):
        sc = scenes.box_scene(dtype="float64", planes=walls, contact=ContactModel(history="spring", rolling=rolling),
                              k_r=500.0, gamma_r=0.5, mu_r=0.2)
        sim = jg.Simulation(sc)
        st = sim.init_state(pos, np.zeros((2, 3)), omega=omega, diameter=[d, d], species=[0, 0])
        return st, sim.run(st, 200)

    def ang_mom(s):
        p = s.particles
        orb = jnp.sum(jnp.cross(s.position, p.mass[:, None] * s.velocity), 0)
        return np.asarray(orb + jnp.sum(p.inertia[:, None] * s.omega, 0))
    st, out = run("sds")
    w = np.asarray(out.omega)
    assert abs(w[0, 2] - w[1, 2]) < 0.25 * 4.0                # the relative spin was braked fourfold
    np.testing.assert_allclose(ang_mom(out), ang_mom(st), atol=1e-9)
    _, ref = run("none")
    assert abs(np.asarray(ref.omega)[0, 2] - np.asarray(ref.omega)[1, 2]) > 0.9 * 4.0   # and not without it
