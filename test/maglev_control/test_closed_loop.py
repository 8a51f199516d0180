"""Offline closed loop: simulated rig (non-linear) + Observer + the levitation controller.

Wired as the nodes are (maglev_bringup.offline: sample -> estimate -> command,
the rig latching each command for the next period). Thesis checks (SPEC
section 7, Figs 4.9, 4.10, 6.9, 6.10) and the lift-off / fault behaviour.
"""

import numpy as np
import pytest

from maglev_bringup import offline

pytestmark = pytest.mark.slow

POLE = -5.0e-3  # x of the pole face (gap 0)


def _run(name, **kw):
    res = offline.run(name, **kw)
    return res, res.metrics


def test_impulses_with_vibration_control():
    res, m = _run("impulse_vibration_control")
    print("with vibration control:", {k: m[k] for k in ("max_abs_x_m", "max_abs_y_m", "max_abs_z_m",
                                                           "ring_down_time_s")})
    # the LQG at 1 kHz with the delay: 0.551 mm predicted (the thesis' 10 kHz LQR: 0.23 mm)
    assert m["max_abs_x_m"] == pytest.approx(0.551e-3, rel=0.10)
    assert not m["touched_pole_face"] and res.truth[:, 0].min() > POLE + 1e-3
    assert set(res.mode.tolist()) == {2}  # levitating throughout (the impulses are no fault)
    for axis in ("y", "z"):
        # 0.969 s predicted by the linear loop (the thesis' LQR: about 0.9 s)
        rd = m["ring_down_time_s"][axis]
        assert rd == pytest.approx(0.969, rel=0.05), m["ring_down"]
    # the thesis' peaks (SPEC section 7: about 1.1 mm in y, 1.5 mm in z; 1.15 / 1.53 mm predicted
    # by the linear discrete LQG loop at 1 kHz)
    assert m["max_abs_y_m"] == pytest.approx(1.1e-3, rel=0.06) and m["max_abs_z_m"] == pytest.approx(
        1.5e-3, rel=0.05)


def test_impulses_without_vibration_control_keep_ringing():
    res, m = _run("impulse_no_vibration_control")
    assert m["max_abs_x_m"] <= 1.0e-3 and not m["touched_pole_face"]
    assert np.all(res.command[:, 1:] == 0.0)  # slider commands zero
    assert m["ring_down_time_s"]["y"] is None and m["ring_down_time_s"]["z"] is None
    # zeta = 0.004: 2 s after the second impulse the swing is still > 60 % of its peak
    t, y = res.t, res.truth[:, 2]
    peak = np.abs(y[(t > 4.5) & (t < 5.0)]).max()
    late = np.abs(y[(t > 6.5) & (t < 7.0)]).max()
    assert late > 0.6 * peak


def test_liftoff_and_landing_in_the_nonlinear_simulator():
    res, m = _run("liftoff_landing")
    x, t = res.truth[:, 0], res.t
    assert not m["touched_pole_face"]
    assert res.truth[:, 0].min() > POLE + 3e-3
    assert [r[2] for r in res.requests] == [True, True]
    assert 2 in res.mode and res.mode[-1] == 0  # levitated, landed, idle
    lev = res.mode == 2
    final = np.mean(x[lev][-500:])  # where it levitates (the estimator's offset included)
    overshoot = final - x[(t > 0.2) & (t < 4.0)].min()
    print(f"lift-off: final x {final * 1e3:.3f} mm, overshoot {overshoot * 1e3:.3f} mm")
    assert overshoot <= 0.5e-3
    assert abs(final) <= 1.0e-3
    # landed on the support, coil off
    assert x[-1] == pytest.approx(1.5e-3, abs=1e-5) and not res.enable[-1]


def test_sensor_fault_leads_to_a_controlled_landing():
    res, m = _run("sensor_fault_h1_open")
    t = res.t
    assert not m["touched_pole_face"]
    assert 3 in res.mode[t > 2.0]  # LANDING
    assert res.mode[-1] == 5  # FAULT after the landing, coil off
    assert not res.enable[-1]
    assert res.truth[-1, 0] == pytest.approx(1.5e-3, abs=1e-5)


DRIFT = {"thermal_drive": "power", "thermal_initial": 0.0,
         # the 900 s time constants compressed 30x: 120 s of sim stand for the source's 60 min
         "hall_drift_tau": 30.0, "resistance_drift_tau": 30.0,
         # 3x the configured drift (-4, -3, -5, -4 mV): enough to see LQG drift clearly
         "hall_drift": [-12.0e-3, -9.0e-3, -15.0e-3, -12.0e-3]}


def _moving_average_x(law):
    res = offline.run(f"drift_{law}_60min", duration=120.0, sim=DRIFT, record_every=10,
                      estimator={"hall_steady": "model"}, metrics=False)
    n = int(round(1.0 / res.dt))
    return np.convolve(res.truth[:, 0], np.ones(n) / n, mode="valid"), res


def test_lqi_holds_the_gap_under_hall_drift_while_lqg_drifts():
    ma_lqi, res_i = _moving_average_x("lqi")
    ma_lqg, res_g = _moving_average_x("lqg")
    print(f"drift: max |1 s mean x| LQI {np.abs(ma_lqi).max() * 1e6:.1f} um, "
          f"LQG {np.abs(ma_lqg).max() * 1e6:.1f} um")
    assert set(res_i.mode.tolist()) == {2} and set(res_g.mode.tolist()) == {2}
    assert np.abs(ma_lqi).max() <= 50e-6
    assert np.abs(ma_lqg).max() > 100e-6
