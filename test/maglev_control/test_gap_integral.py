"""The default levitation law (gap_integral) under plant error, and the lift-off supervision.

The simulated rig runs a *scaled* plant (the truth), the observer and the
controller design from the nominal config/plant.yaml, wired as the nodes are
(sample -> estimate -> command, the rig latching each command for the next
period; maglev_bringup.offline). Targets of issue 19: m, k and R from 0.7 to
1.3 of the model lift off within 3 s and hold the true gap's 1 s mean within
50 um of the levitation point, the pole face never touched; a lift-off that
cannot succeed is reported as such (never LEVITATE) and moves are refused.
"""

import dataclasses

import numpy as np
import pytest

from maglev_control.levitation import LAWS, LevitationConfig
from maglev_control.modes import Mode
from maglev_control.supervision import SupervisionConfig, Supervisor
from maglev_model.params import load_params
from maglev_model.validation import ParameterError

offline = pytest.importorskip("maglev_bringup.offline")

DT = 1.0e-3
NOMINAL = load_params()
SUPPORT = 1.5e-3
POLE = -NOMINAL.plant.X1


def _truth(**factors):
    pl = {k: getattr(NOMINAL.plant, k) * f for k, f in factors.items()}
    return dataclasses.replace(NOMINAL, plant=dataclasses.replace(NOMINAL.plant, **pl))


def _lift(truth, duration, controller=None, levitate_at=0.1):
    """Lift-off from the support on the ``truth`` plant; histories of t, true x, mode."""
    from maglev_sim.rig import Rig

    rig = Rig(truth, offline.sim_options(), 0)
    obs = offline.make_observer(NOMINAL, DT)
    ctl = offline.make_controller(NOMINAL, DT, controller or {})
    rig.reset()
    n = int(round(duration / DT))
    t, x, mode = np.zeros(n), np.zeros(n), np.zeros(n, dtype=int)
    s = rig.sample()
    for k in range(n):
        if k == int(round(levitate_at / DT)):
            assert ctl.request("levitate") == (True, "")
        cmd = ctl.update(DT, obs.update(DT, s), s.current)
        t[k], x[k], mode[k] = s.t, rig.state[0], ctl.mode
        rig.step(cmd, DT)
        s = rig.sample()
    return t, x, mode, ctl, rig


def test_the_default_law_is_gap_integral_and_the_thesis_laws_stay_selectable():
    assert LevitationConfig().levitation_law == "gap_integral"
    flat = offline._node_parameters("controller", {})
    assert flat["levitation_law"] == "gap_integral"
    assert set(LAWS) == {"gap_integral", "lqg", "lqi"}
    for law in LAWS:
        assert LevitationConfig.from_mapping({"levitation_law": law}).levitation_law == law


@pytest.mark.slow
@pytest.mark.parametrize("factors", [{"m": 1.3}, {"m": 0.7}, {"R": 1.3}, {"k": 0.7}],
                         ids=lambda f: ",".join(f"{k}x{v:g}" for k, v in f.items()))
def test_default_law_lifts_off_and_holds_the_gap_under_plant_error(factors):
    t, x, mode, ctl, rig = _lift(_truth(**factors), 4.6)
    lifted = np.nonzero(x < SUPPORT - 0.2e-3)[0]
    assert lifted.size and t[lifted[0]] - 0.1 <= 3.0, "never left the support"
    assert rig.events().pole_contacts == 0 and x.min() > POLE + 1.0e-3
    assert mode[-1] == Mode.LEVITATE and ctl.modes.faults == []
    gap_mean = float(np.mean(x[t > t[-1] - 1.0]))
    print(factors, f"lift-off {t[lifted[0]] - 0.1:.3f} s, 1 s mean of x {gap_mean * 1e6:.1f} um, "
                   f"lowest x {x.min() * 1e3:.2f} mm")
    assert abs(gap_mean) <= 50e-6


@pytest.mark.slow
def test_lqg_on_a_heavier_ball_is_a_failed_liftoff_not_levitate():
    """The thesis LQG leaves a +2 % ball on the support: reported, never LEVITATE."""
    t, x, mode, ctl, _ = _lift(_truth(m=1.02), 2.0, {"levitation_law": "lqg"})
    assert np.all(x > SUPPORT - 0.2e-3)  # the ball did stay on the support
    assert Mode.LEVITATE not in mode
    assert any(f.startswith("lift-off failed") and "on the support" in f for f in ctl.modes.faults)
    assert mode[-1] in (Mode.LANDING, Mode.FAULT)
    assert not ctl.move(0.1, 0.0, 0.2, 0.0, (0.0, 0.0)).accepted


@pytest.mark.slow
def test_default_law_reports_an_impossible_liftoff_and_refuses_moves():
    """A ball 4x the model's mass (1.85 A at the support, twice the model's lift-off current,
    close to the coil's 2 A): not off the support 2 s after the ramp, the lift-off is declared
    failed, the coil lands and the controller ends in FAULT."""
    t, x, mode, ctl, _ = _lift(_truth(m=4.0), 5.5)
    assert np.all(x > SUPPORT - 0.2e-3)
    assert Mode.LEVITATE not in mode
    reason = [f for f in ctl.modes.faults if f.startswith("lift-off failed")]
    assert reason and "on the support" in reason[0]
    assert mode[-1] == Mode.FAULT
    res = ctl.move(0.1, 0.0, 0.2, 0.0, (0.0, 0.0))
    assert not res.accepted and "fault" in res.reason
    level, message, values = ctl.diagnostics()
    assert level == "error" and message.startswith("lift-off failed") and values["mode"] == "fault"


def test_supervisor_verdicts():
    c = SupervisionConfig()
    sv = Supervisor(c, SUPPORT, 5.0e-3)
    common = dict(current=1.0, liftoff_current=1.05)
    # resting on the support while levitating: after resting_time
    ts = np.arange(0.0, c.resting_time + 0.0015, DT)
    verdicts = [sv.update(t, 1.4e-3, 0.0, levitating=True, ramp_end=None, awaiting=False, **common) for t in ts]
    assert all(v is None for v in verdicts[:-2]) and verdicts[-1].kind == "resting"
    assert "1.40 mm" in verdicts[-1].reason
    # at the pole face: after pole_time, in any coil-on mode
    sv.reset()
    ts = np.arange(0.0, c.pole_time + 0.0015, DT)
    verdicts = [sv.update(t, -4.5e-3, 0.0, levitating=False, ramp_end=None, awaiting=False, **common)
                for t in ts]
    assert verdicts[0] is None and verdicts[-1].kind == "pole"
    # a ball that stays near the reference after the ramp: confirmed after liftoff_confirm
    sv.reset()
    ts = np.arange(1.0, 1.0 + c.liftoff_confirm + 0.0015, DT)
    verdicts = [sv.update(t, 0.1e-3, 0.0, levitating=False, ramp_end=1.0, awaiting=True, **common) for t in ts]
    assert verdicts[0] is None and verdicts[-1].kind == "confirm"
    # ... and one that does not: failed at liftoff_timeout
    sv.reset()
    assert sv.update(1.0 + c.liftoff_timeout - 0.01, 1.2e-3, 0.0, levitating=False, ramp_end=1.0,
                     awaiting=True, **common) is None
    v = sv.update(1.0 + c.liftoff_timeout, 1.2e-3, 0.0, levitating=False, ramp_end=1.0, awaiting=True, **common)
    assert v.kind == "failed" and "on the support" in v.reason and "2 s after the ramp" in v.reason
    # laws that do not wait (LQG, LQI): judged once, when the ramp ends
    sv.reset()
    assert sv.update(1.0, 0.0, 0.0, levitating=False, ramp_end=1.0, awaiting=False, **common) is None
    v = sv.update(1.0, 1.3e-3, 0.0, levitating=False, ramp_end=1.0, awaiting=False, **common)
    assert v.kind == "failed" and "at the end of the ramp" in v.reason


def test_supervision_parameters_are_checked():
    with pytest.raises(ParameterError, match="supervision.resting_time"):
        SupervisionConfig.from_mapping({"supervision.resting_time": 0.0})
    with pytest.raises(ParameterError, match="gap_integral.precharge_level"):
        LevitationConfig.from_mapping({"gap_integral.precharge_level": 1.5})


def test_gap_integral_loop_is_in_zone_a():
    from maglev_control.margins import ZONE_A_PEAK, margin_table

    rows = [r for r in margin_table(NOMINAL, LevitationConfig().weights) if r["design"] == "gap_integral"]
    assert {r["loop"] for r in rows} == {"e", "uy", "uz"}
    for r in rows:
        assert r["sensitivity_peak"] < ZONE_A_PEAK, r
