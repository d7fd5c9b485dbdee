"""Gradients a user can trust: pathwise vs finite differences, the chaos diagnostic, and
the long-horizon CRN estimator against a brute-force sweep."""
import math

import numpy as np
import jax.numpy as jnp
import pytest

import jaxgran as jg
from jaxgran import config as C
from jaxgran import initial, measures, scenes, sensitivity as S


@pytest.fixture(scope="module")
def small_drum():
    # the sphere-lined wall lifts this tiny bed into a dense flow within 400 steps (on the smooth
    # wall it still slips then), which the chaos diagnostic below needs
    sc = scenes.drum(D=8.0, L=8.0, ends="periodic", omega=0.2, dtype="float64", wall_type="spheres")
    sim = jg.Simulation(sc, chunk=200)
    init = initial.drum_initial(sc, 80, seed=2)
    st = initial.settle(sim, init, stages=1, steps_per_stage=200, final_steps=200)
    st = sim.run(st, 400)       # the bed starts to turn
    return sc, sim, st


def ke(s):
    return measures.kinetic_energy(s)[0]


def test_pathwise_gradient_matches_central_differences(small_drum):
    sc, sim, st = small_drum
    theta = {"mu": 0.1, "gamma_s.bb": 10.0, "k_s": 500.0, "gamma_n": 5.0}
    n = 60
    val, g = S.pathwise(sim, st, ke, n, theta)
    value = S.pathwise_value(sim, st, ke, n)          # one program for the 8 evaluations
    assert value(theta) == pytest.approx(val, rel=1e-12)
    for k, v in theta.items():
        h = 1e-4 * v
        up = value({**theta, k: v + h})
        dn = value({**theta, k: v - h})
        fd = (up - dn) / (2 * h)
        # a few %: the Coulomb caps and resets make the loss piecewise smooth, and FD steps may cross a switch
        assert g[k] == pytest.approx(fd, rel=0.05, abs=1e-6 * abs(val) / v), k


@pytest.mark.slow
def test_window_pathwise_is_the_mean_of_each_windows_pathwise_gradient(small_drum):
    """One compiled program for all windows gives each window's own pathwise gradient."""
    sc, sim, st = small_drum
    later = sim.run(st, 30)
    theta = {"mu": 0.1, "gamma_s.bb": 10.0}
    mean, err = S.window_pathwise(sim, [st, later], ke, 20, theta)
    each = [S.pathwise(sim, s, ke, 20, theta)[1] for s in (st, later)]
    for k in theta:
        assert mean[k] == pytest.approx(0.5 * (each[0][k] + each[1][k]), rel=1e-9, abs=1e-12)
        assert err[k] == pytest.approx(abs(each[0][k] - each[1][k]) / 2, rel=1e-6, abs=1e-12)


def test_tangent_growth_sees_chaos_in_the_flow_and_none_in_free_flight(small_drum):
    sc, sim, st = small_drum
    flow = S.tangent_growth(sim, st, 400, window=50)
    assert flow["lambda_per_step"] > 0.005          # a perturbation grows in the dense flow
    assert 20 < flow["reliable_steps"] < 2000
    box = scenes.box_scene(half=20.0, dtype="float64")
    bsim = jg.Simulation(box)
    bst = bsim.init_state([[-5.0, 0, 0], [5.0, 0, 0]], [[0, 0.1, 0], [0, -0.1, 0]], diameter=[1.0, 1.0],
                          species=[0, 0])
    free = S.tangent_growth(bsim, bst, 400, window=50)
    assert flow["lambda_stderr"] < 0.5 * flow["lambda_per_step"]   # a block error bar, and a resolved exponent
    assert abs(free["lambda_per_step"]) < 1e-3      # free flight: at most linear growth


@pytest.mark.slow   # about 4 minutes on 2 cores (56 members x 0.8 revolutions); run with -m slow
def test_crn_estimator_agrees_with_brute_force_sweep():
    """d(mean dynamic angle of repose)/d(mu), all pairs, on a tiny periodic drum."""
    cfg = C.load(None, ["scene.D=8.0", "scene.L=8.0", "scene.ends='periodic'", "initial.N=100",
                        "scene.omega=0.5", "run.measure_every=0.02", "run.settle_stages=1", "params.mu=0.3",
                        "params.gamma_s=10.0"])
    quiet = lambda *a: None
    win = (0.3, 0.8)
    crn = S.crn_derivative(cfg, "params.mu", h=0.15, seeds=8, measure="repose_deg", window=win, log=quiet)
    brute = S.brute_force_slope(cfg, "params.mu", [0.1, 0.3, 0.5], seeds=8, measure="repose_deg",
                                window=win, log=quiet)
    print(crn["derivative"], crn["stderr"], brute["slope"], brute["stderr"])
    assert brute["slope"] > 3 * brute["stderr"]          # the effect is real ...
    err = math.hypot(crn["stderr"], brute["stderr"])
    assert abs(crn["derivative"] - brute["slope"]) < 3 * err   # ... and both estimators agree


def test_block_stderr_on_a_process_with_known_autocorrelation():
    """AR(1) with phi = 0.9: Var(mean) = sigma_x^2 (1 + phi)/(1 - phi) / n for large n, 19x the naive
    value; blocks of 200 (>> the correlation time 1/(1 - phi) = 10) recover it, the naive error does not."""
    rng = np.random.default_rng(7)
    phi, n, reps = 0.9, 20000, 40
    errs, means = [], []
    for _ in range(reps):
        e = rng.normal(size=n)
        x = np.empty(n)
        x[0] = e[0] / math.sqrt(1 - phi ** 2)
        for k in range(1, n):
            x[k] = phi * x[k - 1] + e[k]
        m, se, nb = S.block_stderr(x, 200)
        errs.append(se)
        means.append(m)
    true = math.sqrt((1 / (1 - phi ** 2)) * (1 + phi) / (1 - phi) / n)
    assert np.mean(errs) == pytest.approx(true, rel=0.15)
    assert np.std(means) == pytest.approx(true, rel=0.3)          # the error bar means what it says
    naive = math.sqrt(1 / (1 - phi ** 2) / n)
    assert naive < 0.3 * true
    with pytest.raises(jg.ConfigError, match="block"):
        S.block_stderr(np.arange(10.0), 6)


def test_tangent_growth_refuses_float32():
    sc = scenes.drum(D=8.0, L=8.0, ends="periodic", dtype="float32")
    sim = jg.Simulation(sc)
    init = initial.drum_initial(sc, 40, seed=0)
    st = sim.init_state(init.position, init.velocity, diameter=init.start_diameter, species=init.species)
    with pytest.raises(jg.ConfigError, match="float64"):
        S.tangent_growth(sim, st, 400)


def test_brute_force_slope_uses_independent_seeds_at_every_value():
    from jaxgran import ensemble as E
    cfg = C.load(None, ["scene.D=8.0", "scene.L=8.0", "scene.ends='periodic'", "initial.N=60",
                        "run.measure_every=0.02", "run.settle_stages=1"])
    seen = []
    real = E.Ensemble

    class Spy(real):
        def __init__(self, cfg, mem, **kw):
            seen.extend(mem)
            raise RuntimeError("stop")

    E.Ensemble = Spy
    try:
        with pytest.raises(RuntimeError):
            S.brute_force_slope(cfg, "params.mu", [0.1, 0.3], seeds=3)
    finally:
        E.Ensemble = real
    seeds = [lab["initial.seed"] for _, lab in seen]
    assert len(seeds) == 6 and len(set(seeds)) == 6


@pytest.mark.parametrize("fn", ["crn", "brute"])
def test_estimators_hand_the_callback_to_the_ensemble(fn, monkeypatch):
    from jaxgran import ensemble as E
    cfg = C.load(None, ["scene.D=8.0", "scene.L=8.0", "scene.ends='periodic'", "initial.N=60"])
    got = {}

    class Fake:
        def __init__(self, cfg, mem, **kw):
            pass

        def run(self, revolutions=None, progress=True, callback=None):
            got.update(progress=progress, callback=callback)
            raise RuntimeError("stop")

    monkeypatch.setattr(E, "Ensemble", Fake)
    cb = lambda ens, m: None    # noqa: E731
    with pytest.raises(RuntimeError):
        if fn == "crn":
            S.crn_derivative(cfg, "params.mu.bb", h=0.1, seeds=2, callback=cb)
        else:
            S.brute_force_slope(cfg, "params.mu.bb", [0.4, 0.6], seeds=2, callback=cb)
    assert got == dict(progress=False, callback=cb)
