"""The optax calibration example converges to the analytic answer."""
import importlib.util
from pathlib import Path

import pytest


def test_restitution_calibration_converges(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "calibrate", Path(__file__).resolve().parent.parent / "experiments" / "calibrate.py")
    cal = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cal)
    res = cal.fit_restitution(target=0.5, out=tmp_path, steps=60)
    assert res["final_e"] == pytest.approx(0.5, abs=0.01)
    assert res["loss"][-1] < 1e-3 * res["loss"][0]
    # the fitted gamma_n differs from the analytic inverse only by the dt = 0.0005 bias (< 1 %)
    assert res["fitted_gamma_n"] == pytest.approx(res["analytic_gamma_n"], rel=0.02)
    assert (tmp_path / "calibrate_restitution.png").stat().st_size > 5000
