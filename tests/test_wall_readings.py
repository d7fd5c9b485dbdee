"""The wall-reading study (experiments/wall_readings.py): its claim rules on synthetic series
with known answers, and the committed table, figure and default model it decides."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))
import wall_readings as W  # noqa: E402

from jaxgran import config as C  # noqa: E402
from jaxgran.scene import WALL_DEFAULT_TYPE  # noqa: E402


def _job(run, reading, seed, sa, sr, bands, pre=False, rev=60.0):
    t = np.linspace(0, rev, 601)
    f = lambda x: np.asarray(x(t) if callable(x) else np.full_like(t, x), float)   # noqa: E731
    series = dict(revolutions=t, S_a=f(sa), S_a_mixed=f(0.1), S_r=f(sr), S_r_mixed=f(lambda t: 0.002 * np.sin(t)),
                  bands=f(bands), repose_deg=f(25.0), surface_speed=f(0.6))
    cfg = dict(initial=dict(arrangement="presegregated" if pre else "mixed"))
    return dict(meta=dict(run=run, reading=reading, seed=seed, config=cfg), series=series,
                slip_revolutions=np.arange(0, rev + 1, 2.0), slip=np.full(int(rev / 2) + 1, 0.3))


def test_claim_rules_on_series_with_known_outcomes():
    transient = lambda t: 0.1 * np.exp(-t / 10) * (t > 1)          # noqa: E731  core forms, decays
    banding = lambda t: 0.1 + 0.4 * np.clip((t - 15) / 10, 0, 1)    # noqa: E731  excess > 0.1 from rev 17.5
    e = W.row(_job("E", "smooth", 0, banding, transient, lambda t: np.where(t > 15, 4, 0)))
    assert e["radial"] == "T" and e["onset"] == pytest.approx(17.5, abs=1.0) and e["claim"] is True
    e_none = W.row(_job("E", "spheres", 0, 0.1, 0.1, 0))
    assert e_none["radial"] == "P" and e_none["bands"] == "none" and e_none["claim"] is False
    m = W.row(_job("M", "smooth_ks500", 0, banding, -0.08, lambda t: np.where(t > 15, 3, 0)))
    assert m["radial"] == "I" and m["claim"] is True
    h = W.row(_job("H", "smooth", 0, 0.1, 0.2, 0))
    assert h["claim"] is True
    mixing = W.row(_job("U", "smooth", 0, lambda t: 0.9 - 0.004 * t, 0.0, 2, pre=True))
    kept = W.row(_job("U", "smooth", 1, 0.9, 0.0, 2, pre=True))
    assert mixing["claim"] is None and kept["claim"] is False          # undecided while mixing, not met when kept
    q = W.row(_job("Q", "smooth", 0, banding, 0.0, lambda t: np.where(t > 15, 5, 0)))
    assert q["radial"] == "none" and q["claim"] is True


def test_scores_credit_shared_runs_and_skip_undecided_jobs():
    rows = [dict(run="E", reading="smooth", seed=0, claim=True), dict(run="M", reading="smooth", seed=0, claim=False),
            dict(run="M", reading="smooth_ks500", seed=0, claim=True), dict(run="U", reading="smooth", seed=0, claim=None),
            dict(run="E", reading="spheres", seed=0, claim=False)]
    sc = W.scores(rows)
    assert sc["smooth"] == (1, 2) and sc["smooth_ks500"] == (2, 2) and sc["spheres"] == (0, 1)
    assert W.best(rows) == "smooth_ks500"


DATA = ROOT / "docs" / "wall_readings"


def test_the_committed_study_regenerates_the_page_and_decides_the_default():
    """docs/model.md's table and verdict are the study's, regenerated from docs/wall_readings/,
    and the code's default model is the reading the study chose."""
    rows = W.table(DATA)
    text = (ROOT / "docs" / "model.md").read_text()
    assert W.markdown(rows) in text and W.verdict(rows) in text
    assert len({(r["run"], r["reading"], r["seed"]) for r in rows}) == len(rows) >= 25
    for run in W.RUNS:
        for reading in W.READINGS:
            seeds = {r["seed"] for r in rows if r["run"] == run and r["reading"] == reading}
            assert W.reading_sets(reading, run) is None or len(seeds) >= 2, (run, reading)
    kind, spring, coeffs = W.READINGS[W.best(rows)]
    assert WALL_DEFAULT_TYPE == kind == C.DEFAULTS["wall"]["type"]
    assert C.DEFAULTS["wall"]["coefficients"] == coeffs
    m = C.load(ROOT / "experiments" / "M_small.toml")
    assert m["wall"]["spring"] == spring                   # the rows without the spring: the chosen wall spring
    assert json.loads((DATA / "table.json").read_text())["best"] == W.best(rows)
