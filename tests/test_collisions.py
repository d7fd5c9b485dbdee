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


# the measurement (trajectory -> e, t_c) is shared with `jaxgran accuracy`; the reference above is not
from jaxgran.harness.accuracy import collide_pair, collide_wall  # noqa: E402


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
    """The paper's time step resolves a nominal small-small contact in ~14 steps, measured."""
    e, tc, m_eff = collide_pair(2 ** (1 / 6), 2 ** (1 / 6), 0.005)
    assert m_eff == pytest.approx(0.5, rel=1e-9)   # two nominal small particles have unit mass
    assert 13 < tc / 0.005 < 15


def test_the_time_step_guard_covers_overdamped_pairs():
    """An overdamped normal contact has no collision time but a fast relaxation rate; the guard
    used to skip such pairs (gamma_n = 40, dt = 0.016 was accepted and the drum's kinetic energy
    came out 4x the converged one).  Now it is refused, and at the largest dt it accepts, a head-on
    overdamped collision ends as the converged one does (dt / 16), while the old dt does not."""
    from jaxgran.errors import ConfigError
    from jaxgran.scene import MIN_STEPS_PER_CONTACT, _collision_time
    with pytest.raises(ConfigError, match="overdamped"):
        scenes.box_scene(half=8.0, dt=0.016, gamma_n=40.0)
    sc = scenes.box_scene(half=8.0, dt=0.001, gamma_n=40.0)
    dt_max = _collision_time(sc.species, sc.params, sc.density, "linear") / MIN_STEPS_PER_CONTACT
    assert 0.002 < dt_max < 0.005

    def end_velocity(dt, check=True):
        import jaxgran.scene as S
        guard = S.MIN_STEPS_PER_CONTACT
        if not check:
            S.MIN_STEPS_PER_CONTACT = 0.1
        try:
            box = scenes.box_scene(half=8.0, dt=dt, dtype="float64", gamma_n=40.0)
        finally:
            S.MIN_STEPS_PER_CONTACT = guard
        sim = jg.Simulation(box)
        d = DS - 0.2                     # the lightest small particle, the one the guard checks
        st = sim.init_state([[-0.5 * d - 0.05, 0, 0], [0.5 * d + 0.05, 0, 0]], [[0.5, 0, 0], [-0.5, 0, 0]],
                            diameter=[d, d], species=[0, 0])
        n = int(round(0.5 / dt))
        s, rec = sim.rollout(box.params, st, n, record=lambda s: s.velocity)
        v = np.asarray(rec, np.float64)
        return v[-1, 1, 0] - v[-1, 0, 0], float(np.max(np.abs(v)))

    ref, _ = end_velocity(dt_max / 16)
    ok, _ = end_velocity(dt_max * 0.999)
    assert abs(ok - ref) < 0.05
    bad, vmax = end_velocity(0.016, check=False)
    assert not np.isfinite(bad) or abs(bad - ref) > 0.2 or vmax > 1.0
