"""steady_estimation_error_m (maglev_analysis.metrics) and the Hall-drift scenarios."""

import numpy as np
import pytest

from maglev_analysis import metrics as M
from maglev_bringup import offline


def _record(T=180.0, dt=0.1):
    t = np.round(np.arange(0.0, T + 1e-9, dt), 6)
    state = np.zeros((t.size, 11))
    est = np.zeros((t.size, 9))
    return t, state, est


def test_mean_error_of_the_last_minute_of_levitation():
    t, state, est = _record()
    # x: 3 um biased in the last minute before the landing request (110 .. 170 s), 50 um before;
    # y: a ramp, whose mean over 110 .. 170 s is its value at 140 s; z: no estimate there
    est[:, 0] = np.where(t >= 110.0, 3e-6, 50e-6)
    est[:, 2] = 1e-7 * t
    state[:, 2] = 0.5e-3
    est[t >= 100.0, 4] = np.nan
    mode = np.full(t.size, 2)
    out = M.run_summary(t, state, est, mode, None, [], [], [(170.0, "land", True, "")])
    s = out["steady_estimation_error_m"]
    assert s["x"] == pytest.approx(3e-6, rel=1e-12)
    assert s["y"] == pytest.approx(1e-7 * 140.0 - 0.5e-3, rel=1e-9)
    assert s["z"] is None
    # a shorter window: the option
    out = M.run_summary(t, state, est, mode, None, [], [], [(170.0, "land", True, "")], steady_window=30.0)
    assert out["steady_estimation_error_m"]["y"] == pytest.approx(1e-7 * 155.0 - 0.5e-3, rel=1e-9)
    # nothing levitating, or no estimate: None per axis
    assert M.run_summary(t, state, est, np.zeros(t.size), None, [], [], [])["steady_estimation_error_m"] == \
        {"x": None, "y": None, "z": None}
    assert M.run_summary(t, state, None, mode, None, [], [], [])["steady_estimation_error_m"] == \
        {"x": None, "y": None, "z": None}


@pytest.mark.parametrize("variant, augmented", [("plain", False), ("augmented", True)])
def test_drift_scenarios_differ_only_in_the_observer(variant, augmented):
    sc = offline.load_scenario(f"drift_hall_20mv_10min_{variant}")
    assert sc.duration == 600.0 and sc.estimator == {"augmented.enabled": augmented}
    assert sc.sim["hall_drift"] == [20e-3, -20e-3, 20e-3, -20e-3]  # mixed sign, 20 mV


@pytest.mark.timeout(600)
def test_drift_run_reports_the_last_minutes_mean_error():
    pytest.importorskip("maglev_control.levitation")
    res = offline.run("drift_hall_20mv_10min_plain", duration=75.0, record_every=10)
    s = res.metrics["steady_estimation_error_m"]
    sel = res.t >= res.t[-1] - 60.0 - 1e-9
    err = res.estimate[sel][:, [0, 2, 4]] - res.truth[sel][:, [0, 2, 4]]
    assert [s["x"], s["y"], s["z"]] == pytest.approx(err.mean(axis=0).tolist(), rel=1e-9, abs=1e-15)
