"""Head-on collisions against the analytic linear spring-dashpot solution."""
import math

import numpy as np
import pytest
import jax.numpy as jnp

import jaxgran as jg
from jaxgran import scenes


def analytic(m_eff, k_n=1000.0, gamma_n=5.0):
    w0sq = k_n / m_eff
    beta = gamma_n / (2 * m_eff)
    w = math.sqrt(w0sq - beta ** 2)
    return math.exp(-math.pi * beta / w), math.pi / w


def crossing_times(t, gap):
    """Times where gap changes sign, linearly interpolated between steps."""
    s = np.sign(gap)
    k = np.nonzero(s[:-1] != s[1:])[0]
    return t[k] + (t[k + 1] - t[k]) * gap[k] / (gap[k] - gap[k + 1])


def collide_pair(d1, d2, dt, v0=1.0):
    sc = scenes.box_scene(half=8.0, dt=dt, dtype="float64")
    sim = jg.Simulation(sc)
    gap0 = 0.3
    x = 0.5 * (0.5 * (d1 + d2) + gap0)
    st = sim.init_state([[-x, 0, 0], [x, 0, 0]], [[v0 / 2, 0, 0], [-v0 / 2, 0, 0]],
                        diameter=[d1, d2], species=[0 if d1 < 1.5 else 1, 0 if d2 < 1.5 else 1])
    n = int(round((gap0 / v0 + 3 * 0.2) / dt))
    s, rec = sim.engine.rollout(sim._lists, sc.params, st, n, record=lambda s: (s.position, s.velocity))
    pos, vel = (np.asarray(a) for a in rec)
    t = dt * np.arange(1, n + 1)
    gap = (pos[:, 1, 0] - pos[:, 0, 0]) - 0.5 * (d1 + d2)
    tc_ = crossing_times(t, gap)
    assert len(tc_) == 2, "expected exactly one contact"
    vrel = vel[-1, 1, 0] - vel[-1, 0, 0]
    m = sc.density * math.pi * np.array([d1, d2]) ** 3 / 6
    return vrel / v0, tc_[1] - tc_[0], m[0] * m[1] / (m[0] + m[1])


def collide_wall(d, dt, v0=1.0):
    sc = scenes.floor_scene(rough=False, dt=dt, dtype="float64")
    sim = jg.Simulation(sc)
    st = sim.init_state([[0, 0.5 * d + 0.3, 0]], [[0, -v0, 0]], diameter=[d], species=[0])
    n = int(round((0.3 / v0 + 0.6) / dt))
    s, rec = sim.engine.rollout(sim._lists, sc.params, st, n, record=lambda s: (s.position, s.velocity))
    pos, vel = (np.asarray(a) for a in rec)
    t = dt * np.arange(1, n + 1)
    tcs = crossing_times(t, pos[:, 0, 1] - 0.5 * d)
    assert len(tcs) == 2
    m = sc.density * math.pi * d ** 3 / 6
    return vel[-1, 0, 1] / v0, tcs[1] - tcs[0], m


DS, DB = jg.D_SMALL, 1.8 * jg.D_SMALL
CASES = {"small-small": (DS, DS), "small-big": (DS, DB), "big-big": (DB, DB)}


@pytest.mark.parametrize("dt,tol", [(0.0005, 0.005), (0.005, 0.05)])
@pytest.mark.parametrize("case", list(CASES) + ["particle-wall"])
def test_restitution_and_contact_time(case, dt, tol):
    if case == "particle-wall":
        e, tc, m_eff = collide_wall(DS, dt)
    else:
        e, tc, m_eff = collide_pair(*CASES[case], dt)
    e_th, tc_th = analytic(m_eff)
    assert abs(e / e_th - 1) < tol, (e, e_th)
    assert abs(tc / tc_th - 1) < tol, (tc, tc_th)


def test_contact_time_of_small_pairs_is_about_14_steps():
    e_th, tc_th = analytic(0.5)  # two nominal small particles have unit mass
    assert 13 < tc_th / 0.005 < 15
