"""The study script's bookkeeping (experiments/sensitivity_study.py): its estimates and error
bars from job records, checked on synthetic jobs whose answer is known."""
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("sensitivity_study", ROOT / "experiments" / "sensitivity_study.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def synthetic(rng, slope=-0.5, noise=0.02, theta=0.5, h=0.2, jobs=3):
    """CRN pairs and brute-force members of y = 1 + slope * theta + noise, in the study's
    job records (CRN pairs share nothing here: the estimator must still be right)."""
    data = {"jobs": {}}
    for r in range(jobs):
        lo = 1 + slope * (theta - h) + noise * rng.standard_normal(4)
        hi = 1 + slope * (theta + h) + noise * rng.standard_normal(4)
        data["jobs"][f"b40:crn:{r}"] = dict(h=h, seeds=list(range(4 * r, 4 * r + 4)), lo=lo.tolist(), hi=hi.tolist(),
                                            cpu_s=10.0, wall_s=10.0, members=8, revolutions=40.0)
        vals = [theta - h, theta, theta + h]
        y = [(1 + slope * v + noise * rng.standard_normal(2)).tolist() for v in vals]
        data["jobs"][f"b40:brute:{r}"] = dict(values=vals, seeds=2, y=y, cpu_s=6.0, wall_s=6.0, members=6,
                                              revolutions=40.0)
    return data


def test_estimates_and_error_bars_are_calibrated(study):
    """Over many synthetic studies the CRN and brute-force estimates are unbiased and their
    standard errors match the scatter of the estimates (a wrong error model fails this)."""
    rng = np.random.default_rng(7)
    crn, crn_se, bf, bf_se, bend, bend_se, comb, comb_se = [], [], [], [], [], [], [], []
    for _ in range(400):
        s = study.summarise(synthetic(rng))["b40"]
        crn.append(s["crn"]["derivative"]); crn_se.append(s["crn"]["stderr"])
        bf.append(s["brute"]["slope"]); bf_se.append(s["brute"]["stderr"])
        bend.append(s["brute"]["bend"]); bend_se.append(s["brute"]["bend_stderr"])
        comb.append(s["combined"]["derivative"]); comb_se.append(s["combined"]["stderr"])
    crn, bf = np.array(crn), np.array(bf)
    # exact: per-seed (hi - lo)/2h has sd noise*sqrt(2)/(2h); 12 seeds
    exact_crn = 0.02 * math.sqrt(2) / 0.4 / math.sqrt(12)
    # exact OLS: sigma / sqrt(sum (x - xbar)^2), 18 points at 0.3, 0.5, 0.7
    exact_bf = 0.02 / math.sqrt(12 * 0.2 ** 2)
    assert abs(crn.mean() + 0.5) < 4 * exact_crn / math.sqrt(400)
    assert abs(bf.mean() + 0.5) < 4 * exact_bf / math.sqrt(400)
    assert crn.std() == pytest.approx(exact_crn, rel=0.1)
    assert bf.std() == pytest.approx(exact_bf, rel=0.1)
    assert np.mean(crn_se) == pytest.approx(exact_crn, rel=0.1)
    assert np.mean(bf_se) == pytest.approx(exact_bf, rel=0.1)
    # the combined estimate of two independent ones: smaller error than either, still calibrated
    exact_comb = (exact_crn ** -2 + exact_bf ** -2) ** -0.5
    assert np.std(comb) == pytest.approx(exact_comb, rel=0.1)
    assert np.mean(comb_se) == pytest.approx(exact_comb, rel=0.1)
    assert abs(np.mean(comb) + 0.5) < 4 * exact_comb / math.sqrt(400)
    # a straight line has no bend; its error: the ends' mean and the middle, 6 members each
    exact_bend = 0.02 * math.sqrt(1 / 12 + 1 / 6)
    assert abs(np.mean(bend)) < 4 * exact_bend / math.sqrt(400)
    assert np.std(bend) == pytest.approx(exact_bend, rel=0.1)
    assert np.mean(bend_se) == pytest.approx(exact_bend, rel=0.15)


def test_curvature_is_seen(study):
    """A parabola bends the secant: the ends' mean sits above the middle by c h^2."""
    rng = np.random.default_rng(3)
    data = synthetic(rng, noise=0.002)
    for j in data["jobs"].values():
        if "values" in j:
            j["y"] = [[y + 2.0 * (v - 0.5) ** 2 for y in row] for v, row in zip(j["values"], j["y"])]
    b = study.summarise(data)["b40"]["brute"]
    assert b["bend"] == pytest.approx(2.0 * 0.2 ** 2, abs=4 * b["bend_stderr"])
    assert b["bend"] > 10 * b["bend_stderr"]


def test_report_rewrites_only_the_table(study, tmp_path):
    rng = np.random.default_rng(1)
    out = tmp_path / "study.json"
    study.save(out, synthetic(rng))
    page = tmp_path / "page.md"
    page.write_text("before\n<!-- sensitivity-table -->\nold table\n<!-- /sensitivity-table -->\nafter\n")
    assert study.main(["--out", str(out), "--report", str(page)]) == 0
    text = page.read_text()
    assert text.startswith("before\n") and text.endswith("after\n") and "old table" not in text
    assert "(b40) d S_a(rev 40)/d mu_bb" in text and "CRN − brute force" in text
    assert (tmp_path / "sensitivity_b40.png").stat().st_size > 0
    assert not (tmp_path / "sensitivity_a.png").exists()      # no (a) jobs, no (a) figure


def test_job_names_are_unique_and_known(study):
    names = study.job_list(6)
    assert len(names) == len(set(names))
    for n in names:
        st, kind, r = n.split(":")
        assert st in study.STUDIES and kind in ("crn", "crn_h2", "brute", "pathwise") and int(r) >= 0


def test_progress_log_every_five_revolutions(study):
    from types import SimpleNamespace
    lines = []
    cb = study.progress_log(lines.append, every=5.0)
    m = {"S_a": np.array([0.8, 0.6, 0.0]), "S_r": np.array([0.1, 0.1, 9.0])}    # third: padding
    for rev in np.arange(0.5, 12.01, 0.5):
        cb(SimpleNamespace(revolutions=float(rev), B=2), m)
    assert [ln.split(" (")[0].strip() for ln in lines] == ["rev 5.0", "rev 10.0"]
    assert "S_a 0.700 ± 0.100" in lines[0] and "S_r 0.100 ± 0.000" in lines[0]


def test_report_says_zero_instead_of_a_relative_error(study):
    """A derivative within two standard errors of zero gets no relative error and no cost
    extrapolation (it would be millions of CPU seconds of nothing), but a bound."""
    rng = np.random.default_rng(5)
    flat = study.markdown(study.summarise(synthetic(rng, slope=0.0)))
    steep = study.markdown(study.summarise(synthetic(rng, slope=-0.5)))
    assert "≈ 0" in flat and "|derivative| <" in flat
    assert "≈ 0" not in steep and "|derivative| <" not in steep


def _banded_series(onsets, T=40.0, every=0.1):
    """Synthetic ensemble series: member i's S_a jumps from its mixed level to +0.3 at onsets[i]
    (None: never), as Ensemble.series_arrays gives them."""
    rev = np.arange(0.0, T + 1e-9, every)
    sa = np.array([0.1 + (0.3 * (rev >= o) if o is not None else 0.0 * rev) for o in onsets])
    return dict(revolutions=rev, S_a=sa, S_a_mixed=np.full_like(sa, 0.1), bands=np.where(sa > 0.2, 3, 0))


def test_member_onsets_follow_the_outcome_rule(study):
    """The onset of a step in S_a is found where the smoothed excess crosses the threshold (the
    2-revolution running mean of a 0.3 step passes 0.1 a third of the window after the step),
    and a member that never bands has none."""
    on, sa = study.member_onsets(_banded_series([12.0, 25.0, None]))
    assert on[0] == pytest.approx(12.0 - 1.0 + 2.0 / 3, abs=0.15)
    assert on[1] - on[0] == pytest.approx(13.0, abs=0.11)
    assert on[2] is None
    assert len(sa[0]) == 81 and sa[0][0] == pytest.approx(0.1) and sa[0][-1] == pytest.approx(0.4)


def test_onset_derivative_crn_and_brute_force(study):
    """Onsets linear in theta with seed noise: both estimators find the slope within their error
    bars, and members without bands are counted, not used."""
    rng = np.random.default_rng(11)
    slope, theta, h = -30.0, 0.5, 0.2
    data = {"jobs": {}}
    for r in range(3):
        base = 20 + 3 * rng.standard_normal(4)
        lo = (base + slope * -h + rng.standard_normal(4)).tolist()
        hi = (base + slope * h + rng.standard_normal(4)).tolist()
        hi[0] = None if r == 0 else hi[0]
        data["jobs"][f"e_mu_bb:crn:{r}"] = dict(h=h, theta=theta, seeds=list(range(4)), lo=(0.3 + 0.01 * rng.standard_normal(4)).tolist(),
                                                hi=(0.3 + 0.01 * rng.standard_normal(4)).tolist(), onset_lo=lo, onset_hi=hi, cpu_s=10.0, wall_s=10.0, members=8,
                                                revolutions=40.0)
        vals = [theta - h, theta, theta + h]
        ons = [(20 + slope * (v - theta) + 3 * rng.standard_normal(4)).tolist() for v in vals]
        data["jobs"][f"e_mu_bb:brute:{r}"] = dict(values=vals, seeds=4, y=(0.3 + 0.01 * rng.standard_normal((3, 4))).tolist(), onset=ons, cpu_s=6.0,
                                                  wall_s=6.0, members=12, revolutions=40.0)
    on = study.summarise(data)["e_mu_bb"]["onset"]
    assert on["crn"]["censored"] == 1 and on["crn"]["seeds"] == 11 and on["crn"]["members"] == 24
    assert on["crn"]["derivative"] == pytest.approx(slope, abs=4 * on["crn"]["stderr"])
    assert on["brute"]["slope"] == pytest.approx(slope, abs=4 * on["brute"]["stderr"])
    assert on["crn"]["stderr"] < on["brute"]["stderr"]        # the seeds' common part cancels in CRN
    text = study.markdown(study.summarise(data))
    assert "d(band onset)/d mu_bb" in text and "1 members without bands" in text


def test_two_processes_share_one_results_file(study, tmp_path):
    """Jobs added by two writers (each re-reads the file under the lock) are all kept."""
    out = tmp_path / "study.json"
    study.save(out, {"jobs": {"a:crn:0": {"x": 1}}})
    study.add_job(out, "e_mu_bb:crn:0", {"x": 2}, "0")
    stale = {"jobs": {"a:crn:0": {"x": 1}}}         # what the second process read at its start
    stale = study.add_job(out, "e_k_s:crn:0", {"x": 3}, "0")
    assert set(stale["jobs"]) == {"a:crn:0", "e_mu_bb:crn:0", "e_k_s:crn:0"}


def test_band_figure_is_drawn(study, tmp_path):
    rng = np.random.default_rng(2)
    data = synthetic(rng)
    data["jobs"] = {k.replace("b40", "e_mu_bb"): v for k, v in data["jobs"].items()}
    for k, j in data["jobs"].items():
        if "lo" in j:
            j.update(theta=0.5, onset_lo=[20.0, 22.0, 18.0, None], onset_hi=[15.0, 19.0, 14.0, 16.0])
    study.plot_bands(study.summarise(data), tmp_path / "bands.png")
    assert (tmp_path / "bands.png").stat().st_size > 10_000
