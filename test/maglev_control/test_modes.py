"""Mode machine and gap references (maglev_control.modes): pure, time as an argument."""

import pytest

from maglev_control.modes import Mode, ModeConfig, ModeMachine, minimum_jerk
from maglev_model.validation import ParameterError


def run_until(mm, t0, t1, dt=1e-3):
    t = t0
    refs = []
    while t <= t1 + 1e-12:
        refs.append((t, mm.reference(t), mm.mode))
        t += dt
    return refs


def test_minimum_jerk_endpoints():
    assert minimum_jerk(0.0) == (0.0, 0.0, 0.0)
    assert minimum_jerk(1.0) == (1.0, 0.0, 0.0)
    s, ds, dds = minimum_jerk(0.5)
    assert s == pytest.approx(0.5) and ds == pytest.approx(1.875) and dds == pytest.approx(0.0)


def test_liftoff_precharge_then_smooth_ramp_to_levitate():
    cfg = ModeConfig()
    mm = ModeMachine(cfg)
    assert mm.mode == Mode.IDLE and not mm.coil_on
    assert mm.request("levitate", 1.0) == (True, "")
    refs = run_until(mm, 1.0, 1.0 + cfg.liftoff_hold + cfg.liftoff_duration + 0.01)
    pre = [r for t, r, m in refs if t < 1.0 + cfg.liftoff_hold - 1e-9]
    assert all(r.precharge is not None and r.x == cfg.support_x for r in pre)
    assert pre[-1].precharge == pytest.approx(cfg.precharge_level)
    ramp = [r for t, r, m in refs if m == Mode.LIFTOFF and r.precharge is None]
    xs = [r.x for r in ramp]
    assert xs[0] == pytest.approx(cfg.support_x, abs=1e-9)
    assert all(b <= a + 1e-15 for a, b in zip(xs, xs[1:]))  # monotonic up, never past 0
    assert min(xs) >= 0.0
    assert refs[-1][2] == Mode.LEVITATE and refs[-1][1].x == 0.0


def test_landing_goes_to_idle_and_faults_land_in_fault():
    mm = ModeMachine()
    mm.request("levitate", 0.0)
    run_until(mm, 0.0, 1.4)
    assert mm.mode == Mode.LEVITATE
    assert mm.request("land", 2.0)[0]
    refs = run_until(mm, 2.0, 3.2)
    assert mm.mode == Mode.IDLE and not mm.coil_on
    assert max(r.x for _, r, _ in refs) == pytest.approx(mm.config.support_x + mm.config.landing_overtravel)
    # fault while levitating: controlled landing, then FAULT; reset needs the coil off for a while
    mm.request("levitate", 4.0)
    run_until(mm, 4.0, 5.4)
    assert mm.fault("estimator: h1 open", 5.5)
    assert mm.mode == Mode.LANDING
    run_until(mm, 5.5, 6.7)
    assert mm.mode == Mode.FAULT and "estimator: h1 open" in mm.faults
    ok, reason = mm.request("reset", 6.8)
    assert not ok and "coil off" in reason
    assert mm.request("reset", 7.5) == (True, "")
    assert mm.mode == Mode.IDLE and mm.faults == []


def test_refusals_say_why_and_estop_is_immediate():
    mm = ModeMachine()
    ok, reason = mm.request("land", 0.0)
    assert not ok and "nothing to land" in reason
    ok, reason = mm.request("reset", 0.0)
    assert not ok and "reset only leaves" in reason
    ok, reason = mm.request("fly", 0.0)
    assert not ok and "expected one of" in reason
    mm.request("levitate", 0.0)
    mm.reference(0.1)
    assert mm.request("estop", 0.2) == (True, "")
    assert mm.mode == Mode.ESTOP and not mm.coil_on
    ok, reason = mm.request("levitate", 0.3)
    assert not ok and "reset first" in reason


def test_config_rejects_bad_values():
    with pytest.raises(ParameterError, match="support_x"):
        ModeConfig(support_x=-1e-3)
    with pytest.raises(ParameterError, match="liftoff.duration"):
        ModeConfig(liftoff_duration=0.0)
    c = ModeConfig.from_mapping({"support_x": 1.0e-3, "liftoff.duration": 2.0, "other": 1})
    assert c.support_x == 1.0e-3 and c.liftoff_duration == 2.0
