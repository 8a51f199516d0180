"""Scenario files of the source's experiments (SPEC sections 7-9): schema, loader, validation."""

import numpy as np
import pytest

from maglev_model.params import default_params
from maglev_model.validation import ParameterError
from maglev_sim.reference import TruthStateFeedback
from maglev_sim.rig import Rig
from maglev_sim.scenarios import list_scenarios, load_scenario, scenario_from_dict

EXPERIMENTS = [
    "impulse_no_vibration_control", "impulse_vibration_control",            # Figs. 4.9, 4.10
    "conveyance_250mm_225mms", "conveyance_150mm_225mms", "conveyance_250mm_150mms",  # 5.9-5.11
    "conveyance_period_0p3_open", "conveyance_period_0p5_open",             # 5.12, 5.13
    "conveyance_2dof_period_0p3", "conveyance_2dof_period_0p4", "conveyance_2dof_period_0p5",
    "conveyance_step_disturbance_none", "conveyance_step_disturbance_optimal",
    "conveyance_step_disturbance_integral", "conveyance_step_disturbance_two_dof",  # 5.17, 5.18
    "conveyance_2dof_W0", "conveyance_2dof_W3000", "conveyance_2dof_W5000",  # 5.33-5.35
    "drift_lqg_60min", "drift_lqi_60min",                                     # 6.9, 6.10
    "pwm_noise_without_filter", "pwm_noise_with_filter",                      # 6.12, 6.16
    "liftoff_landing", "sensor_fault_h1_open",
]


def test_all_scenarios_load_and_validate():
    names = list_scenarios()
    assert set(EXPERIMENTS) <= set(names)
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name and sc.duration > 0 and sc.source and sc.description
        sc.sim_options()                       # overrides are valid SimOptions


def test_impulse_scenarios_are_the_sources():
    for name, vib in (("impulse_no_vibration_control", False), ("impulse_vibration_control", True)):
        sc = load_scenario(name)
        assert sc.controller["vibration_control"] is vib and sc.initial == "levitating"
        assert [(d.kind, d.force, d.start, d.duration) for d in sc.disturbances] == [
            ("impulse", (0.10, 0.15, 0.20), 1.0, 0.010), ("impulse", (0.10, 0.15, 0.20), 4.5, 0.010)]


def test_conveyance_scenarios():
    sc = load_scenario("conveyance_150mm_225mms")
    (m,) = sc.moves
    assert (m.distance_y, m.max_speed, m.period) == (0.150, 0.225, 0.0)
    assert sc.expect["moves.0.max_speed"]["thesis"] == pytest.approx(0.150 / (2 * 0.4))
    sc = load_scenario("conveyance_step_disturbance_two_dof")
    assert sc.moves[0].start == 1.5 and sc.controller["servo_law"] == "two_dof"
    (d,) = sc.disturbances
    assert (d.kind, d.force, d.start, d.duration) == ("step", (0.0, 0.05, 0.0), 2.5, 0.0)
    assert load_scenario("conveyance_2dof_period_0p3").moves[0].period == 0.3
    assert load_scenario("pwm_noise_with_filter").sim_options().anti_alias_filter
    assert not load_scenario("pwm_noise_without_filter").sim_options().anti_alias_filter
    assert load_scenario("drift_lqi_60min").duration == 3600.0


def test_apply_resets_the_rig_and_schedules_the_forces():
    params = default_params()
    sc = load_scenario("impulse_vibration_control")
    rig = Rig(params, sc.sim_options(), seed=99)
    rig.step(None, 1e-3)
    sc.apply(rig)
    assert rig.seq == 0 and rig.seed == sc.seed and not rig.truth().on_support
    ctl = TruthStateFeedback(params, sc.period)
    forces = []
    for _ in range(1020):
        rig.step(ctl.for_rig(rig), sc.period)
        forces.append(rig.truth().force)
    forces = np.array(forces)
    on = np.where(np.abs(forces[:, 0]) > 0)[0]
    assert len(on) == 10 and on[0] == 999                # active on [1.000, 1.010) s
    np.testing.assert_allclose(forces[on[0]], [0.10, 0.15, 0.20])


BASE = {"name": "t", "duration": 2.0}


@pytest.mark.parametrize("change, message", [
    ({"durations": 1.0}, "no such key"),
    ({"duration": -1.0}, "duration"),
    ({"name": "other"}, "file name"),
    ({"initial": "floating"}, "initial"),
    ({"sim": {"support_x": -1.0}}, "support_x"),
    ({"sim": {"supportx": 1.0}}, "supportx"),
    ({"disturbances": [{"kind": "impulse", "force": [0.1, 0, 0], "start": 1.0}]}, "duration"),
    ({"disturbances": [{"kind": "kick", "force": [0.1, 0, 0], "start": 1.0}]}, "kind"),
    ({"disturbances": [{"kind": "step", "force": [0.1, 0], "start": 1.0}]}, "force"),
    ({"disturbances": [{"kind": "step", "force": [0.1, 0, 0], "start": 3.0}]}, "start"),
    ({"moves": [{"start": 0.5, "max_speed": 0.2}]}, "distance"),
    ({"moves": [{"start": 0.5, "distance_y": 0.1, "max_speed": 0.0}]}, "max_speed"),
    ({"mode_requests": [{"time": 0.0, "request": "fly"}]}, "request"),
    ({"sensor_faults": [{"time": 0.5, "channel": "h9", "mode": "open"}]}, "channel"),
    ({"controller": {"weights": {"a": 1}}}, "controller.weights"),
    ({"period": 5.0}, "period"),
])
def test_bad_scenarios_are_rejected_with_the_key(change, message):
    with pytest.raises(ParameterError, match=message):
        scenario_from_dict({**BASE, **change}, name="t")


def test_unknown_scenario_names_the_known_ones():
    with pytest.raises(ParameterError, match="impulse_vibration_control"):
        load_scenario("no_such_scenario")
