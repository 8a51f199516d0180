"""Levitation controller core (maglev_control.levitation / lqi): gains, limits, modes, safety."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from maglev_control.design import design_discrete_lqr, load_controller_weights
from maglev_control.levitation import (LevitationConfig, LevitationController, design_gains,
                                       equilibrium_feedforward)
from maglev_control.lqi import design_discrete_lqi
from maglev_control.modes import Mode, Reference
from maglev_model.params import load_params, load_ros_parameters
from maglev_model.validation import ParameterError

REPO = Path(__file__).resolve().parents[2]
DT = 1e-3


@pytest.fixture(scope="module")
def params():
    return load_params(REPO / "config" / "plant.yaml")


@pytest.fixture(scope="module")
def flat():
    return load_ros_parameters(REPO / "config" / "controller.yaml", "controller_file")


def est(k, state=None, valid=True, fault=0, detail=""):
    return SimpleNamespace(seq=k, t=k * DT, state=np.zeros(9) if state is None else np.asarray(state, float),
                           valid=valid, fault=fault, fault_detail=detail, slider_position=np.zeros(2))


def levitating(params, **over):
    flat = {**over}
    ctl = LevitationController(params, LevitationConfig.from_mapping(flat), DT)
    ctl.start_levitating()
    return ctl


def test_gains_come_from_the_design_modules(params, flat):
    cfg = LevitationConfig.from_mapping(flat)
    g = design_gains(params, cfg, DT)
    d = design_discrete_lqr(params, load_controller_weights(REPO / "config" / "controller.yaml"), DT)
    np.testing.assert_allclose(g.lqg_Kx, d.Kx)
    np.testing.assert_allclose(g.lqg_Ku, d.Ku)
    q = design_discrete_lqi(params, cfg.weights, 50.0, DT)
    np.testing.assert_allclose(g.lqi_Kw, q.Kw)
    # LQI: the LQR poles plus a slow integral pole (keep the integral weight low)
    assert -1.5 < q.integral_pole.real < -0.3
    assert np.all(np.abs(q.poles) < 1)


def test_equilibrium_at_nominal_and_feedforward(params):
    ctl = levitating(params)
    cmd = ctl.update(DT, est(0), params.plant.I_eq)
    assert cmd.enable and cmd.coil_voltage == pytest.approx(params.plant.E1, rel=1e-9)
    assert cmd.slider_velocity == (0.0, 0.0)
    i_r, e_r = equilibrium_feedforward(params, Reference(1.5e-3))
    p = params.plant
    assert p.k * (i_r / (p.X + 1.5e-3)) ** 2 == pytest.approx(p.m * p.g, rel=1e-12)
    assert e_r == pytest.approx(p.R * i_r)


def test_horizontal_rows_drive_the_slider_only_with_vibration_control(params):
    x = np.zeros(9)
    x[2] = 1e-3  # y displaced
    on = levitating(params).update(DT, est(0, x), params.plant.I_eq)
    off = levitating(params, vibration_control=False).update(DT, est(0, x), params.plant.I_eq)
    assert abs(on.slider_velocity[0]) > 1e-3 and on.slider_velocity[1] == pytest.approx(0.0, abs=1e-12)
    assert off.slider_velocity == (0.0, 0.0)


def test_voltage_clamp_and_lqi_anti_windup(params):
    ctl = levitating(params, levitation_law="lqi")
    x = np.zeros(9)
    x[0] = 5e-3  # far below: full voltage
    for k in range(50):
        cmd = ctl.update(DT, est(k, x), params.plant.I_eq + 0.2)
    assert cmd.coil_voltage == pytest.approx(15.0)
    st = ctl.status()
    assert st.voltage_saturated
    # the integral would push the voltage further up (-Kw w grows with a current excess,
    # Kw > 0: in closed loop more voltage lifts the ball and *lowers* the current): held
    assert ctl.w == pytest.approx(0.0, abs=1e-12)
    # unsaturated with a current error: integrates, and is clamped at the limit
    for k in range(50, 3000):
        ctl.update(DT, est(k), params.plant.I_eq - 1.0)
    assert ctl.w == pytest.approx(ctl.config.integral_limit)
    assert ctl.status().integrator_clamped


def test_current_limit(params):
    ctl = levitating(params)
    x = np.zeros(9)
    x[0] = 3e-3
    cmd = ctl.update(DT, est(0, x), 2.5)
    assert ctl.status().current_limited
    assert cmd.coil_voltage <= params.plant.R * 2.0 + 1e-9


def test_bumpless_switch_to_lqi(params):
    ctl = levitating(params)
    x = np.zeros(9)
    x[0], x[6] = 0.2e-3, 0.01
    for k in range(20):
        c0 = ctl.update(DT, est(k, x), params.plant.I_eq + 0.01)
    assert ctl.request("levitate", "lqi")[0]
    c1 = ctl.update(DT, est(20, x), params.plant.I_eq + 0.01)
    assert ctl.law == "lqi"
    assert c1.coil_voltage == pytest.approx(c0.coil_voltage, abs=0.05)
    ok, reason = ctl.request("levitate", "pid")
    assert not ok and "levitation_law" in reason


def test_invalid_estimates_and_non_finite_ones(params):
    ctl = levitating(params)
    for k in range(4):
        ctl.update(DT, est(k, valid=False, fault=4, detail="h1 open"), params.plant.I_eq)
    assert ctl.mode == Mode.LEVITATE
    ctl.update(DT, est(4, valid=False, fault=4, detail="h1 open"), params.plant.I_eq)
    assert ctl.mode == Mode.LANDING and any("h1 open" in f for f in ctl.status().faults)
    # an innovation-only fault (hard disturbance) is tolerated for innovation_time
    ctl = levitating(params)
    for k in range(500):
        ctl.update(DT, est(k, valid=False, fault=1), params.plant.I_eq)
    assert ctl.mode == Mode.LEVITATE
    for k in range(500, 1001):
        ctl.update(DT, est(k, valid=False, fault=1), params.plant.I_eq)
    assert ctl.mode == Mode.LANDING
    ctl = levitating(params)
    cmd = ctl.update(DT, est(0, [np.nan] * 9), params.plant.I_eq)
    assert ctl.mode == Mode.FAULT and not cmd.enable and cmd.coil_voltage == 0.0


def test_watchdog_lands_then_cuts(params):
    ctl = levitating(params)
    ctl.update(DT, est(0), params.plant.I_eq)
    assert ctl.watchdog(0.010) is None and ctl.mode == Mode.LEVITATE
    assert ctl.watchdog(0.025) is None and ctl.mode == Mode.LANDING
    cmd = ctl.watchdog(0.25)
    assert cmd is not None and not cmd.enable and ctl.mode == Mode.FAULT


def test_move_refused_unless_levitating(params):
    ctl = LevitationController(params, None, DT)
    r = ctl.move(0.1, 0.0, 0.2, 0.0, [0.0, 0.0])
    assert not r.accepted and "levitate" in r.reason
    ctl.start_levitating()
    ctl.update(DT, est(0), params.plant.I_eq)
    r = ctl.move(float("nan"), 0.0, 0.2, 0.0, [0.0, 0.0])
    assert not r.accepted and r.reason
    r = ctl.move(0.1, 0.0, 0.2, 0.0, [0.0, 0.0])
    assert r.accepted and r.move_id == 1
    r2 = ctl.move(0.1, 0.0, 0.2, 0.0, [0.0, 0.0])
    assert not r2.accepted and "no queueing" in r2.reason
    assert ctl.cancel_move().success


def test_status_reports_the_move_reference_and_the_error_from_it(params):
    """controller_status: slider_reference is where the slider should be (start plus the
    plan's travel), tracking_error that reference minus the slider (msg definition)."""
    ctl = levitating(params)
    start = np.array([0.02, -0.01])

    def at(k, pos):
        e = est(k)
        e.slider_position = np.asarray(pos, float)
        return e

    ctl.update(DT, at(0, start), params.plant.I_eq)
    st = ctl.status()
    assert st.slider_reference == pytest.approx(tuple(start)) and st.tracking_error == (0.0, 0.0)
    assert ctl.move(0.1, 0.0, 0.2, 0.0, start).accepted
    plan = ctl.conveyor.plan
    pos = start.copy()
    for k in range(1, 400):
        ctl.update(DT, at(k, pos), params.plant.I_eq)
        # a slider that follows its reference 10 % short (the error is not zero)
        pos = start + 0.9 * plan.position((k - 1) * DT)
    st = ctl.status()
    t = 398 * DT       # the conveyor's clock at its last update (its first was at sample 1)
    ref = start + plan.position(t)
    assert st.slider_reference == pytest.approx(tuple(ref), abs=1e-12)
    last = ctl.last_slider_position
    assert st.tracking_error == pytest.approx(tuple(ref - last), abs=1e-12)
    assert 0.0 < ref[0] - start[0] < 0.1 and abs(st.tracking_error[0]) > 0.0


def test_config_from_mapping_rejects_bad_values(params, flat):
    cfg = LevitationConfig.from_mapping({**flat, "servo_law": "optimal", "unknown.key": 3})
    assert cfg.conveyor.servo_mode == "optimal"
    for key, value, match in (("levitation_law", "pid", "levitation_law"),
                              ("limits.coil_voltage", [1.0, 15.0], "limits.coil_voltage"),
                              ("lqi.integral_limit", 0.0, "lqi.integral_limit"),
                              ("support_x", -1.0, "support_x"),
                              ("servo_law", "fast", "servo_law")):
        with pytest.raises(ParameterError, match=match):
            LevitationConfig.from_mapping({**flat, key: value})


def test_safe_output_estimate_cuts_the_coil_and_says_why(params):
    # the rig's command watchdog tripped (FLAG_LINK_LOSS -> the estimator's FAULT_SAFE_OUTPUT):
    # the coil is not driven, the ball lies on the support: FAULT at once, moves refused
    ctl = levitating(params)
    ctl.update(DT, est(0), params.plant.I_eq)
    detail = "rig at its safe output from seq 1 (FLAG_LINK_LOSS: its command watchdog tripped)"
    cmd = ctl.update(DT, est(1, valid=False, fault=6, detail=detail), 0.0)
    assert ctl.mode == Mode.FAULT and not cmd.enable and cmd.coil_voltage == 0.0
    st = ctl.status()
    assert st.mode == Mode.FAULT and any("safe output" in f and "support" in f for f in st.faults)
    level, message, values = ctl.diagnostics()
    assert level == "error" and "safe output" in message and values["mode"] == "fault"
    r = ctl.move(0.1, 0.0, 0.2, 0.0, [0.0, 0.0])
    assert not r.accepted and "fault" in r.reason
    # cut before by the watchdog (a host that stalled): the safe output is still reported, once
    ctl = levitating(params)
    ctl.update(DT, est(0), params.plant.I_eq)
    assert ctl.watchdog(0.5) is not None and ctl.mode == Mode.FAULT
    for k in (500, 501):
        ctl.update(DT, est(k, valid=False, fault=6, detail=detail), 0.0)
    faults = ctl.status().faults
    assert len(faults) == 2 and faults[0].startswith("no state_estimate") and "safe output" in faults[1]


def test_isolated_misses_are_held_persistent_ones_land(params):
    # one period in three without an estimate is held; every other one (50 % of the window) lands
    ctl = levitating(params)
    for k in range(600):
        if k % 3 != 2:
            ctl.update(DT, est(k), params.plant.I_eq)
    assert ctl.mode == Mode.LEVITATE and ctl.status().late_estimates == 199
    ctl = levitating(params)
    k = 0
    while ctl.mode == Mode.LEVITATE and k < 1000:
        ctl.update(DT, est(k), params.plant.I_eq)
        k += 2
    # the window (100 periods) holds 50 missed ones after the 51st estimate
    assert ctl.mode == Mode.LANDING and k == 2 * 51
    (reason,) = ctl.status().faults
    assert reason.startswith("persistent misses: 50 of the last 100 periods")
    for j in range(k, k + 200, 2):   # still missing while it lands: no more reasons
        ctl.update(DT, est(j), params.plant.I_eq)
    assert len(ctl.status().faults) == 1


def test_a_gap_longer_than_the_watchdog_lands_a_much_longer_one_cuts(params):
    ctl = levitating(params)
    ctl.update(DT, est(0), params.plant.I_eq)
    ctl.update(DT, est(21), params.plant.I_eq)       # 20 periods missed: held
    assert ctl.mode == Mode.LEVITATE
    ctl.update(DT, est(43), params.plant.I_eq)       # 21 missed
    assert ctl.mode == Mode.LANDING and "no state_estimate for 21 periods (seq 22..42" in ctl.status().faults[0]
    cmd = ctl.update(DT, est(43 + 202), params.plant.I_eq)
    assert ctl.mode == Mode.FAULT and not cmd.enable


def _closed_loop(params, answered, observer_sees_all, steps):
    """The levitated rig, the observer and the controller (offline's wiring, the rig's
    one-sample latch); ``answered(seq)``: the controller gets that sample's estimate (else
    nothing answers it: the rig holds the last command). Rows [t, x, mode, applied e, held]."""
    from maglev_bringup import offline
    from maglev_control.levitation import Command
    from maglev_sim.rig import Rig

    rig = Rig(params, offline.sim_options({}), 0)
    rig.reset(state=offline.equilibrium_state(params), command=Command(params.plant.E1, (0.0, 0.0), True))
    obs = offline.make_observer(params, DT)
    obs.reset()
    ctl = offline.make_controller(params, DT)
    ctl.start_levitating()
    rows, last = [], None
    for _ in range(steps):
        s = rig.sample()
        cmd = None
        if answered(s.seq) or observer_sees_all:
            e = obs.update(DT, s)
            if answered(s.seq):
                cmd = ctl.update(DT, e, e.current)
        rows.append((s.t, rig.state[0], ctl.mode, s.coil_voltage,
                     float("nan") if last is None else last.coil_voltage))
        last = cmd if cmd is not None else last
        rig.step(cmd, DT)
    return np.array(rows), rig


@pytest.mark.parametrize("observer_sees_all", [True, False], ids=["estimates_lost", "samples_lost"])
@pytest.mark.parametrize("pattern", ["gap", "persistent"])
def test_missed_estimates_hold_then_land_on_the_support_never_the_pole_face(params, pattern,
                                                                             observer_sees_all):
    support, gap0 = 1.5e-3, params.plant.X1
    start = 500                                   # 0.5 s levitating first
    if pattern == "gap":                          # 25 periods without an estimate, then all again
        answered = lambda seq: not start <= seq < start + 25   # noqa: E731
    else:                                         # from then on 2 of 3 periods missed
        answered = lambda seq: seq < start or seq % 3 == 0     # noqa: E731
    rows, rig = _closed_loop(params, answered, observer_sees_all, 3000)
    t, x, mode, applied, held = rows.T
    seq = np.arange(len(t))
    # hold: a missed period runs with the last command sent (the rig's latch), and the mode is
    # still LEVITATE while the misses are not yet persistent
    miss = np.array([not answered(k) for k in seq])
    after_miss = np.flatnonzero(miss[:-1])[: 20] + 1
    assert np.allclose(applied[after_miss], held[after_miss], atol=0.0)
    first_landing = int(np.argmax(mode == Mode.LANDING))
    assert mode[first_landing] == Mode.LANDING and np.all(mode[:first_landing] == Mode.LEVITATE)
    assert np.abs(x[:first_landing]).max() < 0.2e-3          # held near the nominal gap
    # then the controlled landing, FAULT at its end, the ball on the support, coil off
    assert mode[-1] == Mode.FAULT and x[-1] == pytest.approx(support, abs=1e-5)
    assert applied[-1] == 0.0
    # never the pole face
    assert rig.events().pole_contacts == 0 and (gap0 + x).min() > gap0 - 1.0e-3
