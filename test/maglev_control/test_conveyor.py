"""Conveyor core (request / update / cancel / progress) and the four-controller table."""

import numpy as np
import pytest

from maglev_control.conveyor import (
    Conveyor,
    ConveyorConfig,
    MoveState,
    compare_controllers,
    oscillation_decay_rate,
    residual_swing,
)
from maglev_control.servo import axis_matrices
from maglev_model.linear import discretize_matrices
from maglev_model.params import default_params
from maglev_model.validation import ParameterError

DT = 1e-3


@pytest.fixture(scope="module")
def params():
    return default_params()


class LinearRig:
    """Both horizontal axes of the linear model, exact ZOH, one-sample delay."""

    def __init__(self, params, pos=(0.0, 0.0)):
        self.axes = []
        for axis in ("y", "z"):
            A, B, _ = axis_matrices(params, axis)
            A4 = np.zeros((4, 4))
            A4[:3, :3] = A
            A4[3, 2] = 1.0
            B4 = np.zeros((4, 2))
            B4[:3, 0] = B[:, 0]
            B4[1, 1] = 1.0 / params.plant.m
            self.axes.append(discretize_matrices(A4, B4, DT))
        self.x = [np.array([0.0, 0.0, 0.0, pos[0]]), np.array([0.0, 0.0, 0.0, pos[1]])]
        self.applied = np.zeros(2)
        self.force = np.zeros(2)
        self.t = 0.0

    def state9(self):
        s = np.zeros(9)
        s[[2, 3, 7]] = self.x[0][:3]
        s[[4, 5, 8]] = self.x[1][:3]
        return s

    def position(self):
        return np.array([self.x[0][3], self.x[1][3]])

    def step(self, command):
        for i, (Ad, Bd) in enumerate(self.axes):
            self.x[i] = Ad @ self.x[i] + Bd @ np.array([self.applied[i], self.force[i]])
        self.applied = np.asarray(command, dtype=float)
        self.t += DT


def run_move(conv, rig, max_steps=20000, on_step=None):
    log = []
    for k in range(max_steps):
        if on_step:
            on_step(k, conv, rig)
        u = conv.update(DT, rig.state9(), rig.position())
        log.append((rig.t, rig.state9().copy(), rig.position().copy()))
        if u is None:
            return k, log
        rig.step(u)
    raise AssertionError("move did not finish")


def test_config_defaults_and_validation():
    cfg = ConveyorConfig()
    assert cfg.settle_time == 2.5 and cfg.swing_window_end == 2.5
    assert ConveyorConfig.from_dict(cfg.as_dict()) == cfg
    assert ConveyorConfig.from_dict({"servo_q": [1, 2, 3]}).servo_q == (1.0, 2.0, 3.0)
    for bad, word in (({"speed_limit": 0}, "conveyor.speed_limit"),
                      ({"travel_y_min": 0.5}, "travel_y_max"),
                      ({"swing_window_end": 3.0}, "conveyor.swing_window_end"),
                      ({"servo_mode": "pid"}, "conveyor.servo_mode"),
                      ({"speed": 1}, "conveyor.speed"),
                      ({"servo_q": [1, 2]}, "conveyor.servo_q"),
                      ({"abort_swing": float("nan")}, "conveyor.abort_swing")):
        with pytest.raises(ParameterError, match=word):
            ConveyorConfig.from_dict(bad)


def test_request_validation(params):
    conv = Conveyor(params, None, DT)
    cases = [
        ((float("nan"), 0.0, 0.2, 0.0, [0, 0]), "distance_y = nan"),
        ((0.1, float("inf"), 0.2, 0.0, [0, 0]), "distance_z = inf"),
        ((0.0, 0.0, 0.2, 0.0, [0, 0]), "non-zero move"),
        ((0.1, 0.0, 0.0, 0.0, [0, 0]), "max_speed = 0.0"),
        ((0.1, 0.0, -0.2, 0.0, [0, 0]), "max_speed = -0.2"),
        ((0.1, 0.0, 0.7, 0.0, [0, 0]), "slider speed limit"),
        ((0.1, 0.0, 0.2, 0.01, [0, 0]), "period = 0.01"),
        ((0.1, 0.0, 0.2, 7.0, [0, 0]), "period = 7.0"),
        ((0.1, 0.0, 0.2, -1.0, [0, 0]), "period = -1.0"),
        ((0.25, 0.0, 0.2, 0.0, [0.1, 0]), "travel"),
        ((0.0, -0.2, 0.2, 0.0, [0, -0.15]), "distance_z = -0.2"),
        ((0.1, 0.0, 0.2, 0.0, [0, float("nan")]), "slider_position"),
    ]
    for args, word in cases:
        res = conv.request(*args)
        assert not res.accepted
        assert word in res.reason, res.reason
    assert not conv.active
    ok = conv.request(0.25, 0.0, 0.225, 0.0, [0.0, 0.0])
    assert ok.accepted and ok.move_id == 1 and ok.reason == ""
    assert ok.accel_time == pytest.approx(2 * params.plant.natural_period)
    busy = conv.request(0.01, 0.0, 0.1, 0.0, [0.0, 0.0])
    assert not busy.accepted and "no queueing" in busy.reason


def test_nominal_move_through_the_api(params):
    conv = Conveyor(params, None, DT)
    rig = LinearRig(params)
    res = conv.request(0.25, 0.0, 0.225, 0.4, rig.position())
    assert res.accepted
    assert res.max_speed == 0.225 and res.duration == pytest.approx(1.6 + 0.25 / 0.225 - 0.8)
    seen = {}

    def watch(k, c, r):
        p = c.progress
        seen.setdefault(p.phase, k)
        assert p.state == MoveState.RUNNING or k > 0

    k, log = run_move(conv, rig, on_step=watch)
    assert k * DT == pytest.approx(res.duration + 2.5, abs=2 * DT)
    assert conv.update(DT, rig.state9(), rig.position()) is None
    p = conv.progress
    assert p.state == MoveState.DONE and not p.active and p.fraction == 1.0
    assert 0.0 < p.residual_swing[0] <= 1e-4 and p.residual_swing[1] == 0.0
    assert abs(p.position_error[0]) <= 1e-4
    assert abs(0.25 - rig.position()[0]) <= 1e-4 and abs(rig.position()[1]) < 1e-12
    assert {"moving", "settling"} <= set(seen)
    # the residual swing of the progress is the window value of the log
    t = np.array([e[0] for e in log])
    y = np.array([e[1][2] for e in log])
    assert p.residual_swing[0] == pytest.approx(residual_swing(t, y, res.duration), rel=1e-9)
    # a new move is accepted afterwards
    assert conv.request(-0.1, 0.0, 0.2, 0.0, rig.position()).move_id == 2


def test_planar_move_finishes_together(params):
    conv = Conveyor(params, None, DT)
    rig = LinearRig(params, pos=(0.05, -0.05))
    res = conv.request(0.12, -0.16, 0.2, 0.0, rig.position())
    assert res.accepted
    run_move(conv, rig)
    assert np.allclose(rig.position(), [0.17, -0.21], atol=1e-4)
    assert max(conv.progress.residual_swing) <= 1e-4


def test_cancel_is_smooth(params):
    conv = Conveyor(params, None, DT)
    rig = LinearRig(params)
    assert not conv.cancel().success
    res = conv.request(0.25, 0.0, 0.225, 0.4, rig.position())
    cancel_step = 1000
    out = {}

    def cancel_at(k, c, r):
        if k == cancel_step:
            out["res"] = c.cancel()
            out["end"] = c.plan.end_time

    k, log = run_move(conv, rig, on_step=cancel_at)
    assert out["res"].success and "natural-period stop" in out["res"].message
    assert out["end"] == pytest.approx(cancel_step * DT + 0.8)
    p = conv.progress
    assert p.state == MoveState.CANCELLED and not p.active
    assert k * DT == pytest.approx(out["end"] + 2.5, abs=2 * DT)
    stop = conv.plan.path.end_position
    assert 0.0 < stop < 0.25
    assert abs(rig.position()[0] - stop) < 1e-4
    assert p.residual_swing[0] < 2e-4
    v = np.array([e[1][7] for e in log])
    assert np.all(v > -1e-3)  # no reversal
    assert res.move_id == p.move_id


def test_cancel_while_settling_and_abort(params):
    conv = Conveyor(params, None, DT)
    rig = LinearRig(params)
    conv.request(0.01, 0.0, 0.1, 0.4, rig.position())
    steps = 0
    while conv.progress.phase != "settling":
        rig.step(conv.update(DT, rig.state9(), rig.position()))
        steps += 1
    assert conv.cancel().success
    assert conv.update(DT, rig.state9(), rig.position()) is None
    assert conv.progress.state == MoveState.CANCELLED
    conv.request(0.01, 0.0, 0.1, 0.4, rig.position())
    conv.update(DT, rig.state9(), rig.position())
    conv.abort("levitation ended")
    assert conv.progress.state == MoveState.ABORTED and "levitation" in conv.progress.message
    assert conv.update(DT, rig.state9(), rig.position()) is None
    # automatic abort on a non-finite estimate and on a large swing
    conv.request(0.01, 0.0, 0.1, 0.4, rig.position())
    bad = rig.state9()
    bad[2] = np.nan
    assert conv.update(DT, bad, rig.position()) is None
    assert conv.progress.state == MoveState.ABORTED
    conv.request(0.01, 0.0, 0.1, 0.4, rig.position())
    bad = rig.state9()
    bad[4] = 0.02
    assert conv.update(DT, bad, rig.position()) is None
    assert "abort_swing" in conv.progress.message
    conv.request(0.01, 0.0, 0.1, 0.4, rig.position())
    with pytest.raises(ParameterError, match="dt"):
        conv.update(2 * DT, rig.state9(), rig.position())


def test_disturbance_two_dof_stops_optimal_creeps(params):
    """0.05 N on the ball from 2.5 s, conveyance from 1.5 s (Figs 5.17, 5.18)."""
    rows = {r["controller"]: r for r in compare_controllers(params, DT, period=0.4)}
    two, opt, integ, none = rows["2dof"], rows["optimal"], rows["integral"], rows["none"]
    # 2-DOF: velocity error -> 0; optimal servo: steady creep
    assert abs(two["creep_speed"]) < 1e-4
    assert opt["creep_speed"] > 5e-3
    # oscillation about the deflected position decays no slower than with the optimal servo
    assert two["decay_rate"] >= 0.8 * opt["decay_rate"]
    assert two["decay_rate"] > 10 * none["decay_rate"]
    # the conventional integral servo loses vibration suppression
    assert integ["decay_rate"] < two["decay_rate"]
    assert integ["residual_swing"] > two["residual_swing"]
    # no vibration control rings
    assert none["residual_swing"] > 10 * two["residual_swing"]
    # the 2-DOF servo's finite position error (issue: ~7 mm for 0.05 N)
    assert 3e-3 < abs(two["final_position_error"]) < 12e-3


def test_disturbance_feedforward_remedy(params):
    rows = {r["controller"]: r for r in
            compare_controllers(params, DT, period=0.4, ff_time_constant=0.1,
                                modes=("optimal", "2dof"))}
    base = {r["controller"]: r for r in
            compare_controllers(params, DT, period=0.4, modes=("optimal", "2dof"))}
    two = rows["2dof"]
    assert abs(two["final_position_error"]) < 0.05 * abs(base["2dof"]["final_position_error"])
    assert abs(two["creep_speed"]) < 1e-4
    assert two["decay_rate"] >= 0.8 * base["optimal"]["decay_rate"]
    # and it keeps the nominal identity: no force -> same as without it
    nominal_ff = compare_controllers(params, DT, period=0.4, force=0.0, ff_time_constant=0.1,
                                     modes=("2dof",))[0]
    nominal = compare_controllers(params, DT, period=0.4, force=0.0, modes=("2dof",))[0]
    for key in ("residual_swing", "final_position_error"):
        assert nominal_ff[key] == pytest.approx(nominal[key], rel=1e-6, abs=1e-12)


def test_decay_rate_helper():
    t = np.arange(0, 2.0, DT)
    y = 3e-3 + 1e-4 * np.exp(-2.0 * t) * np.sin(15 * t) + 1e-4 * np.exp(-2.5 * t)
    assert oscillation_decay_rate(t, y, 0.4) == pytest.approx(2.0, rel=0.1)
    with pytest.raises(ParameterError):
        oscillation_decay_rate(t[:100], y[:100], 0.4)


def test_running_swing_equals_the_largest_deviation_from_the_mean():
    from maglev_control.conveyor import _Spread

    v = np.random.default_rng(3).normal(1e-4, 3e-5, 2500)
    s = _Spread()
    assert s.about_mean() == 0.0
    for x in v:
        s.add(float(x))
    assert s.about_mean() == pytest.approx(np.max(np.abs(v - v.mean())), rel=1e-12)
