"""Calibration by gradient (jaxgran.calibration, `jaxgran calibrate`).

The fast tests replace the drum by an analytic response with seed noise (common to the members
of a seed, as common random numbers are, plus a decorrelated part), so that the fitting loop,
its stated uncertainty and its refusals are checked in seconds: the recovered coefficients
must lie within their error bars as often as the bars say.  The slow test calibrates the small
drum of experiments/calibration_drum.toml against targets made by jaxgran at hidden values."""
import json
import math

import numpy as np
import pytest

from jaxgran import calibration as K, config as C
from jaxgran.errors import ConfigError

KEYS = ["params.mu.bb", "params.gamma_s.bb"]
HIDDEN = {"params.mu.bb": 0.5, "params.gamma_s.bb": 10.0}


def response(mu, g):
    """A smooth, non-linear, well-conditioned stand-in for (repose, speed) of a drum."""
    return np.array([22.0 + 20.0 * mu - 8.0 * mu ** 2 + 0.15 * g, 0.4 + 0.6 * mu + 0.06 * g - 0.0008 * g ** 2])


NOISE = np.array([0.5, 0.03])


def fake_simulate(cfg, points, names, seeds, window, seed0, log=print, progress=False, parts=None):
    out = {n: np.zeros((len(points), seeds)) for n in names}
    for s in range(seeds):
        common = np.random.default_rng(seed0 + s).normal(size=2)           # the seed's own noise
        for i, p in enumerate(points):
            key = hash((seed0 + s, round(p[KEYS[0]], 12), round(p[KEYS[1]], 12))) % 2 ** 32
            own = np.random.default_rng(key).normal(size=2)                # decorrelated part
            y = response(p[KEYS[0]], p[KEYS[1]]) + NOISE * (0.6 * common + 0.8 * own)
            for j, n in enumerate(names):
                out[n][i, s] = y[j]
    return out, len(points) * seeds * 1000, 0.01


@pytest.fixture()
def fake(monkeypatch):
    monkeypatch.setattr(K, "simulate_means", fake_simulate)
    return C.load(None, ["scene.D=12.0", "scene.L=7.0", "scene.ends='periodic'", "scene.omega=0.5"])


NAMES = ["repose_deg", "surface_speed"]


def degenerate(mu, g, omega):
    """A drum whose repose and speed depend on one combination mu + c(omega) g only: one speed
    cannot tell the two coefficients apart, two speeds can (c changes with the shear rate)."""
    x = mu + 0.02 * (0.5 / omega) ** 2 * g
    return np.array([22.0 + 18.0 * x - 6.0 * x ** 2, 0.4 + 0.9 * x])


def _speed_dependent(monkeypatch, law):
    """The stand-in drum answers with ``law(mu, g, omega)``, omega read from each drum's config."""
    monkeypatch.setattr(__import__(__name__), "response", None)

    def sim(cfg, points, names, seeds, window, seed0, log=print, progress=False, parts=None):
        om = cfg["scene"]["omega"]
        globals()["response"] = lambda mu, g: law(mu, g, om)
        return fake_simulate(cfg, points, names, seeds, window, seed0)
    monkeypatch.setattr(K, "simulate_means", sim)


def test_one_drum_speed_fixes_one_combination_two_speeds_fix_both(fake, monkeypatch):
    _speed_dependent(monkeypatch, degenerate)
    one = K.measure_targets(fake, HIDDEN, NAMES, seeds=8)
    res1 = K.calibrate(fake, one, KEYS, start={KEYS[0]: 0.3, KEYS[1]: 4.0}, seeds=6, steps=6, log=lambda s: None)
    assert abs(res1["correlation"][0][1]) > 0.95 or not all(res1["determined"].values())
    labels = NAMES + [K.label("scene.omega=0.25", n) for n in NAMES]
    two = K.measure_targets(fake, HIDDEN, labels, seeds=8)
    assert set(two) == {"repose_deg", "surface_speed", "scene.omega=0.25:repose_deg", "scene.omega=0.25:surface_speed"}
    res2 = K.calibrate(fake, two, KEYS, start={KEYS[0]: 0.3, KEYS[1]: 4.0}, seeds=6, steps=10, log=lambda s: None)
    assert res2["converged"] and abs(res2["correlation"][0][1]) < 0.95
    for k in KEYS:
        assert abs(res2["theta"][k] - HIDDEN[k]) < 2 * res2["stderr"][k], res2["theta"]
    assert res2["stderr"][KEYS[1]] < res1["stderr"][KEYS[1]]   # the weak direction is mostly gamma_s
    # the command-line form of the same targets
    parsed = K.parse_targets(["repose=31+-0.2,speed=1.3", "scene.omega=0.25: repose=29+-0.2"])
    assert parsed == {"repose_deg": (31.0, 0.2), "surface_speed": (1.3, None), "scene.omega=0.25:repose_deg": (29.0, 0.2)}
    with pytest.raises(ConfigError, match="Froude"):
        K.calibrate(fake, {"scene.omega=1.0:repose_deg": (30.0, 0.3)}, KEYS, seeds=4)


def test_an_undetermined_direction_is_re_evaluated_with_more_seeds_up_to_max_seeds(fake, monkeypatch):
    """gamma_s barely moves the two measures: with 4 seeds per difference the loop converges but
    its weak direction is noise (t < 3), so the run is not converged; with max_seeds it goes on
    from there with the seeds that t asks for, and ends determined, the hidden values inside
    its error bars, the cost of both parts counted."""
    def weak(mu, g, om):
        return np.array([22.0 + 20.0 * mu - 8.0 * mu ** 2 + 0.01 * g * (0.5 / om),
                         0.4 + 0.6 * mu + 0.004 * g * (0.5 / om) ** 0.5])
    _speed_dependent(monkeypatch, weak)
    labels = NAMES + [K.label("scene.omega=0.25", n) for n in NAMES]
    tg = K.measure_targets(fake, HIDDEN, labels, seeds=400, seed0=10_100)
    args = dict(start={KEYS[0]: 0.3, KEYS[1]: 4.0}, seeds=4, steps=8, seed0=100, h={KEYS[1]: "50%"})
    lines = []
    alone = K.calibrate(fake, tg, KEYS, log=lambda s: None, **args)
    assert not alone["converged"] and not alone["identifiability"]["determined"] and "refined" not in alone
    res = K.calibrate(fake, tg, KEYS, log=lines.append, max_seeds=64, **args)
    assert "re-evaluating at the converged point with 15 seeds" in "\n".join(lines)
    assert res["refined"][0] == dict(from_seeds=4, t=alone["identifiability"]["t"], seeds=15)
    assert res["converged"] and all(res["determined"].values()) and res["seeds"] == 15
    for k in KEYS:
        assert abs(res["theta"][k] - HIDDEN[k]) < 2 * res["stderr"][k], (res["theta"], res["stderr"])
    assert [e["seeds"] for e in res["history"]][:len(alone["history"])] == [4] * len(alone["history"])
    assert [e["iteration"] for e in res["history"]] == list(range(len(res["history"])))
    assert res["particle_steps"] == sum(e["particle_steps"] for e in res["history"])
    with pytest.raises(ConfigError, match="--max-seeds 3: expected >= --seeds 4"):
        K.calibrate(fake, tg, KEYS, log=lambda s: None, max_seeds=3, **args)


def test_a_wrong_start_is_recovered_within_the_stated_error_as_often_as_it_says(fake):
    hits, sig = [], []
    for rep in range(12):
        tg = K.measure_targets(fake, HIDDEN, NAMES, seeds=8, seed0=10_000 + 100 * rep)
        res = K.calibrate(fake, tg, KEYS, start={KEYS[0]: 0.3, KEYS[1]: 4.0}, seeds=6, steps=10, seed0=100 * rep,
                          log=lambda s: None)
        assert res["converged"], res["history"][-1]
        z = [(res["theta"][k] - HIDDEN[k]) / res["stderr"][k] for k in KEYS]
        hits.append(all(abs(x) < 2 for x in z))
        sig.append(z)
        assert res["particle_steps"] == sum(h["particle_steps"] for h in res["history"])
    # 2-sigma boxes of two coefficients hold the truth ~91 % of the time for honest errors
    assert sum(hits) >= 9, sig
    # and the errors are not inflated to make that easy: the scatter of z is of order one
    assert 0.4 < np.std(np.array(sig)) < 1.6, sig


def test_each_iteration_reports_its_diagnostics_and_a_bad_step_is_undone(fake, monkeypatch):
    lines = []
    tg = {n: (float(v), 0.05 * abs(float(v))) for n, v in zip(NAMES, response(0.5, 10.0))}
    # a step that lands where the response jumps: the loss rises, the step is undone and damped
    real = response

    def jumpy(mu, g):
        y = real(mu, g)
        return y + (np.array([15.0, 0.0]) if mu > 0.42 and g < 7 else 0.0)
    monkeypatch.setattr(__import__(__name__), "response", jumpy)
    res = K.calibrate(fake, tg, KEYS, start={KEYS[0]: 0.3, KEYS[1]: 4.0}, seeds=4, steps=10, log=lines.append)
    h = res["history"]
    assert all(set(e) >= {"t_ratio", "loss", "loss_se", "accepted", "lambda", "theta", "J"} for e in h)
    assert all("|J|/se" in s and "loss" in s for s in lines) and len(lines) == len(h)
    if any(not e["accepted"] for e in h):
        k = next(i for i, e in enumerate(h) if not e["accepted"])
        assert h[k]["lambda"] > h[k - 1]["lambda"] and h[k]["trust"] < h[k - 1]["trust"] and "rejected" in lines[k]
        if k + 1 < len(h):   # the next point is another one, not the rejected point again
            assert h[k + 1]["theta"] != h[k]["theta"]
    assert all("gain" in e for e in h[1:])


@pytest.mark.parametrize("kw, words", [
    (dict(keys=["params.mu"]), "differs between pairs"),
    (dict(keys=["scene.omega"]), "only contact coefficients"),
    (dict(keys=["params.mu.bb", "params.mu.bb"]), "named twice"),
    (dict(seeds=1), "expected >= 2"),
    (dict(window=(3.0, 1.0)), "expected 0 <= start < end"),
    (dict(h={"params.mu.bb": 0.9}), "must stay >= 0"),
    (dict(start={"params.k_n": 3.0}), "not fitted"),
    (dict(h={"params.gamma_s.bb": "100%"}), "0% < h < 100%"),
    (dict(h={"params.gamma_s.bb": "-5%"}), "0% < h < 100%"),
])
def test_bad_requests_are_refused_before_any_work(fake, monkeypatch, kw, words):
    monkeypatch.setattr(K, "simulate_means", lambda *a, **k: pytest.fail("ran before refusing"))
    args = dict(keys=KEYS, seeds=4, window=(1.0, 4.0), h=None, start=None)
    args.update(kw)
    with pytest.raises(ConfigError, match=words):
        K.calibrate(fake, {"repose_deg": (30.0, 0.3)}, args.pop("keys"), **args)


def test_targets_and_assignments_parse_or_say_what_is_wrong():
    assert K.parse_targets("repose=31.2+-0.3, speed=1.25") == {"repose_deg": (31.2, 0.3), "surface_speed": (1.25, None)}
    assert K.parse_targets("S_r=0.05±0.01") == {"S_r": (0.05, 0.01)}
    for bad, words in [("angle=3", "not a measure"), ("repose=x", "not a number"), ("repose=3+-0", "error > 0"),
                       ("repose", "NAME=VALUE"), ("", "no targets"), ("repose=1,repose=2", "twice")]:
        with pytest.raises(ConfigError, match=words):
            K.parse_targets(bad)
    assert K.parse_assignments("params.mu.bb=0.3,params.gamma_s.bb=4", "--start") == {"params.mu.bb": 0.3,
                                                                                      "params.gamma_s.bb": 4.0}
    with pytest.raises(ConfigError, match="KEY=NUMBER"):
        K.parse_assignments("params.mu.bb", "--start")
    assert K.parse_assignments("params.mu.bb=0.1,params.gamma_s.bb=50%", "--h", percent=True) == {
        "params.mu.bb": 0.1, "params.gamma_s.bb": "50%"}
    for bad in ("params.gamma_s.bb=abc%", "params.gamma_s.bb=0%"):
        with pytest.raises(ConfigError, match="relative difference step"):
            K.parse_assignments(bad, "--h", percent=True)
    with pytest.raises(ConfigError, match="KEY=NUMBER"):   # a percentage only where a step is asked for
        K.parse_assignments("params.mu.bb=50%", "--start")


def test_a_relative_step_follows_the_coefficient_and_an_absolute_one_stays(fake):
    tg = K.measure_targets(fake, HIDDEN, NAMES, seeds=8)
    res = K.calibrate(fake, tg, KEYS, start={KEYS[0]: 0.3, KEYS[1]: 4.0}, seeds=6, steps=6, log=lambda s: None,
                      h={KEYS[0]: 0.05, KEYS[1]: "50%"})
    assert len(res["history"]) > 1
    for e in res["history"]:
        assert e["h"][KEYS[0]] == 0.05
        assert e["h"][KEYS[1]] == pytest.approx(0.5 * e["theta"][KEYS[1]])


def test_the_command_writes_its_result_and_reports_progress_on_stderr(fake, tmp_path, capsys):
    from jaxgran.cli import main
    cfg = tmp_path / "drum.toml"
    cfg.write_text('[scene]\nD = 12.0\nL = 7.0\nends = "periodic"\nomega = 0.5\n')
    argv = ["calibrate", str(cfg), "--synthetic", "params.mu.bb=0.5,params.gamma_s.bb=10", "--fit",
            ",".join(KEYS), "--start", "params.mu.bb=0.3,params.gamma_s.bb=4", "--seeds", "6", "--steps", "10",
            "--h", "params.gamma_s.bb=30%", "--out", str(tmp_path / "cal"), "--quiet"]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "iteration 0" in err and "params.mu.bb = " in out and "(hidden: 0.5)" in out
    res = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert res["hidden"] == HIDDEN and set(res["theta"]) == set(KEYS) and res["converged"], err
    assert res["h"][KEYS[1]] == pytest.approx(0.3 * res["theta_evaluated"][KEYS[1]])
    n = len(res["history"])
    assert main(argv) == 0                                  # the same command again: replayed from its file
    out2, err2 = capsys.readouterr()
    assert f"resuming, {n} evaluations on file" in err2 and out2 == out
    assert main(["calibrate", str(cfg), "--fit", ",".join(KEYS)]) == 2
    assert "--target is required" in capsys.readouterr().err


def _study():
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "calibration_study", Path(__file__).resolve().parent.parent / "experiments" / "calibration_study.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_the_small_drum_recovers_hidden_friction_within_its_error_bar():
    """The real thing (41 min on one core with one host device, see docs/sensitivity.md): targets from jaxgran at the hidden mu_bb,
    gamma_s^bb on the study's three drums, the calibration from its wrong start with its
    re-evaluation at more seeds (experiments/calibration_study.py, whose design step chose the
    drums: docs/sensitivity.md)."""
    st = _study()
    cfg = C.load("experiments/calibration_drum.toml")
    labels = [K.label(c, n) for c in st.CONDITIONS for n in st.NAMES]
    tg = K.measure_targets(cfg, st.HIDDEN, labels, seeds=st.TARGET_SEEDS, window=st.WINDOW)
    res = K.calibrate(cfg, tg, st.KEYS, start=st.START, seeds=st.CAL_SEEDS, window=st.WINDOW, h=st.CAL_H, steps=8,
                      max_seeds=st.CAL_MAX_SEEDS)
    assert res["converged"] and all(res["determined"].values()), res["identifiability"]
    for k in st.KEYS:
        assert abs(res["theta"][k] - st.HIDDEN[k]) < 2 * res["stderr"][k], (k, res["theta"], res["stderr"])
        # recovered, not just bounded: the value at least DETERMINED_T of its error bars from zero
        assert res["theta"][k] > K.DETERMINED_T * res["stderr"][k], (k, res["theta"], res["stderr"])


def test_any_optax_optimiser_can_take_the_plain_gradient(fake):
    """preconditioned=False: the optimiser gets the loss gradient itself (here Adam), and the
    loss falls from the wrong start."""
    import optax
    tg = K.measure_targets(fake, HIDDEN, NAMES, seeds=8)
    res = K.calibrate(fake, tg, KEYS, start={KEYS[0]: 0.3, KEYS[1]: 4.0}, seeds=6, steps=12, log=lambda s: None,
                      optimizer=optax.adam(0.5), preconditioned=False)
    losses = [e["loss"] for e in res["history"] if e["accepted"]]
    assert losses[-1] < 0.2 * losses[0]


def test_a_killed_or_extended_calibration_resumes_from_its_evaluations(fake, tmp_path, monkeypatch):
    """The evaluations are kept on file: the same calibration run again replays them (no new
    simulation) and goes on to the same result as one uninterrupted run; another calibration
    refuses the file instead of mixing its evaluations in."""
    tg = K.measure_targets(fake, HIDDEN, NAMES, seeds=8)
    args = dict(start={KEYS[0]: 0.3, KEYS[1]: 4.0}, seeds=6, log=lambda s: None, h={KEYS[1]: "40%"})
    whole = K.calibrate(fake, tg, KEYS, steps=6, **args)
    calls = []
    real = K.simulate_means
    monkeypatch.setattr(K, "simulate_means", lambda *a, **k: calls.append(1) or real(*a, **k))
    ck = tmp_path / "evaluations.json"
    part = K.calibrate(fake, tg, KEYS, steps=2, checkpoint=ck, **args)     # "killed" after two evaluations
    assert len(part["history"]) == 2 and len(calls) == 2
    calls.clear()
    again = K.calibrate(fake, tg, KEYS, steps=6, checkpoint=ck, **args)
    assert len(calls) == len(whole["history"]) - 2                          # the first two replayed
    assert again["theta"] == whole["theta"] and again["stderr"] == whole["stderr"]
    assert again["particle_steps"] == whole["particle_steps"]               # the cost of the whole calibration
    with pytest.raises(ConfigError, match="another calibration.*seeds"):
        K.calibrate(fake, tg, KEYS, steps=6, checkpoint=ck, **dict(args, seeds=5))


def test_the_calibration_page_is_what_its_committed_results_give(tmp_path):
    """docs/sensitivity.md's calibration tables (design, window gradient, calibration against the
    grid) are regenerated from docs/sensitivity/calibration.json by the study's report: no hand-edited
    number, no stale table."""
    import shutil
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent
    shutil.copy(root / "docs" / "sensitivity" / "calibration.json", tmp_path / "calibration.json")
    shutil.copy(root / "docs" / "sensitivity.md", tmp_path / "page.md")
    _study().main(["report", "--out", str(tmp_path / "calibration.json"), "--page", str(tmp_path / "page.md")])
    assert (tmp_path / "page.md").read_text() == (root / "docs" / "sensitivity.md").read_text()
    assert (tmp_path / "calibration.png").stat().st_size > 10_000
    text = (tmp_path / "page.md").read_text()
    for marker in ("calibration-design", "calibration-pathwise", "calibration-table"):
        body = text.split(f"<!-- {marker} -->")[1].split(f"<!-- /{marker} -->")[0]
        assert body.count("|") > 20, marker
