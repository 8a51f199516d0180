"""maglev_sim.command_link (pure): the board's command watchdog and the link-fault injection
(sample loss, late commands), alone and in closed loop on the simulated rig.

The expected behaviour is the board's (docs/board_protocol.md section 5,
maglev_sim.board_emulator.BoardCore); the physics facts come from the rig with
the truth-state feedback of maglev_sim.reference. The node side (the same
link through the real ``sim`` process) is in test_sim_node.py.
"""

import math

import numpy as np
import pytest

from maglev_model import dynamics
from maglev_model.params import default_params
from maglev_model.validation import ParameterError
from maglev_sim import command_link as CL
from maglev_sim.command_link import RUN, SAFE_COMMAND, TRIPPED, WAITING, CommandLink, LinkConfig
from maglev_sim.options import SimOptions
from maglev_sim.reference import Command, TruthStateFeedback
from maglev_sim.rig import FLAG_LATE_COMMAND, FLAG_LINK_LOSS, Rig

DT = 1.0e-3


def cmd(v):
    return Command(float(v), (0.0, 0.0), True)


@pytest.fixture(scope="module")
def params():
    return default_params()


@pytest.fixture(scope="module")
def feedback(params):
    return TruthStateFeedback(params, DT)


def levitating_rig(params, x=0.0, y=0.0):
    rig = Rig(params, SimOptions(), 0)
    s = dynamics.equilibrium_state(params)
    s[0], s[2] = x, y
    rig.reset(s, command=Command(params.plant.E1, (0.0, 0.0), True))
    return rig


# --- validation ----------------------------------------------------------------------------

@pytest.mark.parametrize("changes, match", [
    ({"sample_loss_fraction": 1.5}, r"^sample_loss_fraction = 1\.5: expected a finite value >= 0\.0 and <= 1\.0$"),
    ({"sample_loss_fraction": -0.01}, r"^sample_loss_fraction = -0\.01: expected a finite value >= 0\.0"),
    ({"late_command_fraction": math.nan}, r"^late_command_fraction = nan: expected a finite value"),
    ({"late_command_fraction": "0.1"}, r"^late_command_fraction = '0\.1': expected a finite value"),
    ({"command_watchdog_periods": 0}, r"^command_watchdog_periods = 0: expected an integer >= 1 <= 1000000$"),
    ({"command_watchdog_periods": 2.5}, r"^command_watchdog_periods = 2\.5: expected an integer"),
    ({"command_watchdog_periods": True}, r"^command_watchdog_periods = True: expected an integer"),
])
def test_link_config_rejects_bad_values_naming_value_and_rule(changes, match):
    with pytest.raises(ParameterError, match=match):
        LinkConfig(**changes)
    with pytest.raises(ParameterError, match=match):
        LinkConfig().replace(**changes)


def test_step_rejects_a_bad_period():
    link = CommandLink()
    for dt in (0.0, -1e-3, math.inf, math.nan):
        with pytest.raises(ParameterError, match=r"^dt = .*: expected a finite value > 0 \(s\)$"):
            link.step(cmd(1.0), dt)


def test_flags_are_the_raw_sample_bits():
    assert (CL.FLAG_LATE_COMMAND, CL.FLAG_LINK_LOSS) == (FLAG_LATE_COMMAND, FLAG_LINK_LOSS)
    msg = pytest.importorskip("maglev_msgs.msg")
    assert (CL.FLAG_LATE_COMMAND, CL.FLAG_LINK_LOSS) == (msg.RawSample.FLAG_LATE_COMMAND,
                                                         msg.RawSample.FLAG_LINK_LOSS)


# --- the watchdog ----------------------------------------------------------------------------

def test_watchdog_holds_n_periods_then_safe_output_latched_until_reenable():
    n = 7
    link = CommandLink(LinkConfig(command_watchdog_periods=n))
    assert link.state == WAITING
    for k in range(5):
        st = link.step(cmd(k), DT)
        assert st.command == cmd(k) and st.flags == 0 and st.state == RUN
    # the peer stops: n periods hold the last command (None = the rig holds), late-flagged
    for _ in range(n):
        st = link.step(None, DT)
        assert st.command is None and st.flags == FLAG_LATE_COMMAND and st.state == RUN
    st = link.step(None, DT)
    assert st.event == "tripped" and st.state == TRIPPED
    assert st.command == SAFE_COMMAND and st.command.coil_voltage == 0.0 and not st.command.enable
    assert tuple(st.command.slider_velocity) == (0.0, 0.0)
    assert st.flags == FLAG_LATE_COMMAND | FLAG_LINK_LOSS
    # commands return: the board stays tripped (no automatic recovery)
    for k in range(20):
        st = link.step(cmd(10 + k), DT)
        assert st.command == SAFE_COMMAND and st.flags == FLAG_LINK_LOSS and st.state == TRIPPED
    # re-enable: armed, then the next arriving command is applied
    assert link.request_reenable() and link.reenable_pending
    st = link.step(None, DT)                      # no command at this tick: still safe
    assert st.command == SAFE_COMMAND and st.state == TRIPPED
    st = link.step(cmd(42), DT)
    assert st.event == "reenabled" and st.state == RUN and st.command == cmd(42) and st.flags == 0
    assert not link.request_reenable()            # running: nothing to re-enable
    c = link.counters
    assert (c.trips, c.reenables, c.safe_periods) == (1, 1, 22)
    assert c.missed_periods == n + 2


def test_watchdog_waits_for_the_first_command_and_restarts_on_reset():
    link = CommandLink(LinkConfig(command_watchdog_periods=3))
    for _ in range(1000):                         # no command since start: never armed
        st = link.step(None, DT)
        assert st.state == WAITING and st.command is None
    link.step(cmd(1.0), DT)
    for _ in range(4):
        st = link.step(None, DT)
    assert st.state == TRIPPED
    link.reset()
    assert link.state == WAITING and link.counters.trips == 0


def test_a_smaller_watchdog_at_run_time_applies_at_the_next_tick():
    link = CommandLink(LinkConfig(command_watchdog_periods=1000))
    link.step(cmd(1.0), DT)
    for _ in range(30):
        link.step(None, DT)
    link.configure(link.config.replace(command_watchdog_periods=10))
    assert link.step(None, DT).event == "tripped"


# --- injection ---------------------------------------------------------------------------------

def publish_pattern(seed, loss, late=0.0, n=20000):
    link = CommandLink(LinkConfig(sample_loss_fraction=loss, late_command_fraction=late), seed)
    return np.array([link.step(cmd(1.0), DT).publish for _ in range(n)])


def test_sample_loss_is_seeded_deterministic_and_at_its_fraction():
    a, b = publish_pattern(3, 0.3), publish_pattern(3, 0.3)
    np.testing.assert_array_equal(a, b)                                  # same seed, same losses
    assert not np.array_equal(a, publish_pattern(4, 0.3))                # another seed, others
    n = len(a)
    lost = n - a.sum()
    assert abs(lost - 0.3 * n) < 5 * math.sqrt(n * 0.3 * 0.7)            # binomial, 5 sigma
    # the late-command fraction draws from its own uniform: the loss stream does not shift
    np.testing.assert_array_equal(a, publish_pattern(3, 0.3, late=0.5))
    assert publish_pattern(3, 0.0).all()


def test_late_commands_are_latched_one_period_late_unless_superseded():
    # every command late: the latch is the previous period's command, always flagged late
    link = CommandLink(LinkConfig(late_command_fraction=1.0, command_watchdog_periods=1))
    out = [link.step(cmd(k), DT) for k in range(100)]
    assert out[0].command is None                                        # nothing arrived yet
    assert [s.command.coil_voltage for s in out[1:]] == [float(k) for k in range(99)]
    assert all(s.flags == FLAG_LATE_COMMAND for s in out) and link.state == RUN
    # some late: each late command holds the previous one over its period; the next tick takes
    # the newest arrival (an on-time successor supersedes the late one, as on the board)
    link = CommandLink(LinkConfig(late_command_fraction=0.2), seed=5)
    applied, late = [], 0
    for k in range(5000):
        st = link.step(cmd(k), DT)
        late += bool(st.flags & FLAG_LATE_COMMAND)
        applied.append(st.command.coil_voltage if st.command is not None else None)
        if st.command is not None:
            assert st.command.coil_voltage in (k, k - 1)                 # on time or one late
            assert (st.command.coil_voltage == k - 1) == bool(st.flags & FLAG_LATE_COMMAND)
    c = link.counters
    assert c.late_injected == late and abs(late - 1000) < 5 * math.sqrt(5000 * 0.2 * 0.8)
    assert c.late_applied + c.superseded + link.late_pending == c.late_injected
    assert applied.count(None) == c.missed_periods and c.trips == 0


# --- closed loop on the rig: physics ------------------------------------------------------------

def run_dead_controller(params, feedback, watchdog, last_offset, n_before=500, n_after=2500):
    """Levitate with the truth feedback, then the controller sends one last command
    E1 + last_offset (V) and dies; returns (rig, link, min x after, pole contact)."""
    rig = levitating_rig(params)
    link = CommandLink(LinkConfig(command_watchdog_periods=watchdog))
    pole, xmin, xmax = False, math.inf, -math.inf
    for k in range(n_before + n_after):
        if k < n_before:
            c = feedback.for_rig(rig)
        elif k == n_before:
            c = Command(params.plant.E1 + last_offset, (0.02, -0.02), True)
        else:
            c = None
        rig.step(link.step(c, DT).command, DT)
        if k >= n_before:
            pole |= bool(rig.engine.pole_contact)
            xmin, xmax = min(xmin, rig.state[0]), max(xmax, rig.state[0])
    return rig, link, xmin, pole


def test_dead_controller_board_watchdog_drops_the_ball_onto_the_support(params, feedback):
    # a last command 0.1 V above E1 pulls the ball up; held for ever it reaches the pole face
    # (gap 0: x = -X1 = -5 mm), which is what the simulator did before it had a watchdog
    rig, link, xmin, pole = run_dead_controller(params, feedback, 1_000_000, 0.1)
    assert pole and xmin == pytest.approx(-params.plant.X1, abs=1e-6)
    # with the board's 50 ms: coil at 0 V after 50 periods, the current decays, the ball falls
    rig, link, xmin, pole = run_dead_controller(params, feedback, 50, 0.1)
    assert link.state == TRIPPED and link.counters.trips == 1
    assert not pole and xmin > -2.0e-3                                   # 3 mm from the pole face
    tr = rig.truth()
    assert tr.on_support and tr.state[0] == pytest.approx(rig.options.support_x, abs=1e-6)
    assert abs(tr.state[6]) < 1e-6                                       # coil current gone (A)
    smp = rig.sample()
    assert smp.coil_voltage == 0.0 and not smp.enabled
    assert np.all(smp.slider_command == 0.0)
    assert np.all(np.abs(tr.state[[8, 10]]) < 1e-9)                      # sliders stopped


@pytest.mark.parametrize("watchdog,offset,reaches_pole", [
    (20, 1.0, False),    # the default: a last command up to E1 + 1 V is cut in time
    (50, 0.3, True),     # the board emulator's 50 ms: E1 + 0.3 V already reaches the pole
    (20, 2.0, True),     # what 20 periods do not cover
])
def test_the_watchdogs_hold_time_bounds_the_last_command_a_dead_controller_may_leave(
        params, feedback, watchdog, offset, reaches_pole):
    # the plant is open-loop unstable: a held voltage above E1 pulls the ball up, faster
    # the more it is above; the hold must end (coil to 0 V) before the ball gets there
    assert LinkConfig().command_watchdog_periods == 20
    _, link, xmin, pole = run_dead_controller(params, feedback, watchdog, offset, n_after=1500)
    assert link.state == TRIPPED
    assert pole == reaches_pole, (watchdog, offset, xmin)


def test_levitation_rides_through_sample_loss_and_late_commands(params, feedback):
    """A 0.3 mm / 1 mm initial offset settles with 30 % lost samples and 10 % late commands:
    each lost or late period holds the previous command, and the watchdog never trips."""
    for loss, late in ((0.0, 0.0), (0.3, 0.0), (0.0, 0.1), (0.3, 0.1)):
        rig = levitating_rig(params, x=0.3e-3, y=1.0e-3)
        link = CommandLink(LinkConfig(sample_loss_fraction=loss, late_command_fraction=late), 11)
        published, xs, held_ok = True, [], True
        for _ in range(3000):
            before = rig.sample().coil_voltage
            st = link.step(feedback.for_rig(rig) if published else None, DT)
            rig.step(st.command, DT)
            if st.command is None:                                       # held over the period
                held_ok &= rig.sample().coil_voltage == before
            published = st.publish
            xs.append(rig.state[0])
        xs = np.abs(np.array(xs))
        assert held_ok and link.state == RUN and not rig.events().pole_contacts
        assert xs.max() < 1.0e-3 and xs[-500:].max() < 20e-6, (loss, late, xs.max(), xs[-500:].max())
        assert abs(link.counters.lost_samples - loss * 3000) <= 5 * math.sqrt(3000 * 0.25) + 1
