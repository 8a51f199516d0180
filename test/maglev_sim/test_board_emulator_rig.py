"""Board emulator backed by the simulator (maglev_sim.rig.Rig), offline and deterministic.

The board's time-out scenario of issue #7: a levitating ball, 100 ms of link
loss -> the board lands the ball and the driver reports it; levitation resumes
only after an explicit re-enable.  The controller here is a test-only
full-state (truth) discrete LQR with the one-sample delay; it exercises the
driver/board path, not the project's controller.
"""
from dataclasses import replace

import numpy as np
import pytest

from maglev_driver import conversions as cv
from maglev_driver.config import build_config
from maglev_driver.core import ERROR, FLAG_LATE_COMMAND, FLAG_LINK_LOSS, FLAG_ON_SUPPORT, DriverCore
from maglev_sim.board_emulator import RUN, TRIPPED, BoardConfig, BoardCore, make_rig

pytest.importorskip("control")

DT = 1e-3
DRIVER = ("127.0.0.1", 47001)
BOARD = ("127.0.0.1", 47002)


class Harness:
    """DriverCore <-> BoardCore(Rig) in memory, with a truth-state LQR."""

    def __init__(self, **board):
        from maglev_model.dynamics import to_linear_state
        from maglev_model.linear import augment_input_delay, discretize_matrices, input_matrix, state_matrix
        from maglev_model.synthesis import lqr_discrete
        cfg = replace(BoardConfig(), initial="levitating", **board)
        self.rig = make_rig(cfg)
        self.params = p = self.rig.params
        self.pl = p.plant
        Ad, Bd = discretize_matrices(state_matrix(p), input_matrix(p), DT)
        Aa, Ba = augment_input_delay(Ad, Bd, 1)
        Q = np.diag([1e6] + [50.0] * 5 + [100.0, 200.0, 200.0] + [0.0] * 3)
        self.K = lqr_discrete(Aa, Ba, Q, np.diag([1.0, 200.0, 200.0]))[0]
        self._lin = to_linear_state
        self.board = BoardCore(cfg, self.rig, lockstep=True)
        self.driver = DriverCore(build_config({}))
        self.s = self.driver.on_datagram(self.board.start(), BOARD, 0.0)
        self.log = []

    def control(self, x_ref=0.0, slider=(0.0, 0.0)):
        pl = self.pl
        i_ref = np.sqrt(pl.m * pl.g / pl.k) * (pl.X + x_ref)       # equilibrium current at x_ref
        u_ref = np.array([pl.R * i_ref - pl.E1, *slider])
        z_ref = np.zeros(12)
        z_ref[0], z_ref[6], z_ref[9:] = x_ref, i_ref - pl.I_eq, u_ref
        z_ref[7:9] = slider
        s = self.s
        applied = np.array([s.coil_voltage - pl.E1, *s.slider_command])   # reported by the board
        z = np.concatenate([self._lin(self.rig.truth().state, self.params), applied])
        u = u_ref - self.K @ (z - z_ref)
        return pl.E1 + u[0], [float(u[1]), float(u[2])]

    def period(self, answer=True, fixed_slider=None, **ref):
        if answer:
            e, uv = self.control(**ref)
            uv = uv if fixed_slider is None else list(fixed_slider)
            dg = self.driver.command_datagram(self.s.seq, e, uv, True, self.board.time)
            assert self.board.receive(dg, DRIVER, self.board.time)
        self.s = self.driver.on_datagram(self.board.tick(), BOARD, self.board.time)
        assert self.s is not None
        self.log.append((self.s, float(self.rig.truth().state[0])))
        return self.s

    def run(self, n, **kw):
        return [self.period(**kw) for _ in range(n)]

    @property
    def x(self):
        return float(self.rig.truth().state[0])


@pytest.fixture(scope="module")
def scenario():
    """Levitate 0.3 s, lose the link 100 ms, answer again 0.2 s, re-enable, lift, levitate."""
    h = Harness()
    phases = {}
    phases["levitate"] = h.run(300)
    phases["x_before"] = h.x
    phases["loss"] = h.run(100, answer=False)
    phases["x_after_loss"] = h.x
    phases["diag_loss"] = h.driver.diagnostics(h.board.time)
    phases["back"] = h.run(200)
    phases["x_back"] = h.x
    phases["state_back"] = h.board.state
    h.driver.request_reenable()
    support = h.rig.options.support_x
    phases["lift"] = [h.period(x_ref=support * (1 - min(1.0, k / 300))) for k in range(400)]
    phases["resumed"] = h.run(300)
    phases["harness"] = h
    return phases


def test_levitation_through_the_driver_and_the_board(scenario):
    assert abs(scenario["x_before"]) < 1e-5
    assert all(s.enabled and not s.flags & (FLAG_LINK_LOSS | FLAG_LATE_COMMAND)
               for s in scenario["levitate"][1:])


def test_100_ms_link_loss_lands_the_ball_and_the_driver_reports_it(scenario):
    loss = scenario["loss"]
    h = scenario["harness"]
    tripped = [k for k, s in enumerate(loss) if s.flags & FLAG_LINK_LOSS]
    # the last command (answering sample 299) arrived at t = 0.299 s; the first tick more than
    # 50 ms later is t = 0.350 s, which latches the safe output for sample 350 = loss[49]
    assert tripped and tripped[0] == 49
    assert tripped == list(range(tripped[0], 100))                 # and it stays
    assert all(s.flags & FLAG_LATE_COMMAND for s in loss)
    for s in loss[tripped[0]:]:
        assert not s.enabled and s.coil_voltage == 0.0 and s.slider_command == (0.0, 0.0)
    landed = [k for k, s in enumerate(loss) if s.flags & FLAG_ON_SUPPORT]
    assert landed and landed[0] > tripped[0]                        # the ball lands after the trip
    assert scenario["x_after_loss"] == pytest.approx(h.rig.options.support_x)
    level, message, values = scenario["diag_loss"]
    assert level == ERROR and "time-out" in message and dict(values)["board_trips"] == "1"


def test_answers_alone_do_not_resume_levitation(scenario):
    back = scenario["back"]
    assert scenario["state_back"] == TRIPPED
    assert all(not s.enabled and s.flags & FLAG_LINK_LOSS and s.flags & FLAG_ON_SUPPORT for s in back)
    assert all(s.coil_voltage == 0.0 for s in back)
    assert scenario["x_back"] == pytest.approx(scenario["harness"].rig.options.support_x)


def test_explicit_reenable_resumes_levitation(scenario):
    lift, resumed = scenario["lift"], scenario["resumed"]
    h = scenario["harness"]
    assert lift[0].enabled and not lift[0].flags & FLAG_LINK_LOSS
    assert h.board.state == RUN and h.board.counters.reenables == 1
    assert not any(s.flags & FLAG_ON_SUPPORT for s in resumed)
    xs = [x for _, x in h.log[-200:]]
    assert max(abs(x) for x in xs) < 2e-5                           # back at the nominal gap
    assert all(s.enabled for s in resumed)


def test_driver_samples_match_the_simulator_samples():
    h = Harness()
    q = h.board.cfg.scales
    for k in range(200):
        s = h.period(fixed_slider=(0.225, -0.1) if k >= 50 else (0.0, 0.0))
        rs = h.rig.sample()
        assert s.seq == rs.seq
        assert s.current == pytest.approx(rs.current, abs=q.shunt_adc_full_scale / 32768)
        assert s.hall == pytest.approx(tuple(rs.hall), abs=q.hall_adc_full_scale / 32768)
        assert s.slider_position == pytest.approx(tuple(rs.slider_position), abs=1e-12)
        assert s.coil_voltage == pytest.approx(rs.coil_voltage, abs=q.dac_full_scale / 32768)
        assert s.slider_command == pytest.approx(tuple(rs.slider_command), abs=1e-3)
    # 0.225 m/s is 4.5 V on the speed input; the encoder difference gives it back to one count/period
    assert s.slider_command[0] == pytest.approx(0.225, abs=1e-4)
    assert s.slider_velocity[0] == pytest.approx(0.225, abs=cv.slider_speed(1, DT, q) * 1.01)
    assert s.slider_velocity[1] == pytest.approx(-0.1, abs=cv.slider_speed(1, DT, q) * 1.01)
