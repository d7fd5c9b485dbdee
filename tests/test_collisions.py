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
