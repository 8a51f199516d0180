"""Scenarios through the real nodes (issue 6): ``maglev_bringup.graph_scenarios``.

The pure parts (parameter mapping, the creep metric, the figure sets, input
checks of ``./maglev simulate --graph``) run without ROS. The graph tests run
scenario files through the lockstep graph (``sim``, ``estimator``,
``controller`` as processes) and check the issue's physics with its bounds:
the matched-period 2-DOF move leaves residual swing and final error within
0.1 mm; under the 0.05 N step force the 2-DOF servo brings slider and ball to
rest while the optimal servo keeps creeping in the direction of the force.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from maglev_analysis import metrics as M
from maglev_bringup import graph as G
from maglev_bringup import graph_scenarios as GS
from maglev_bringup import offline



# ----------------------------------------------------------------------------
# pure


def _truth(t, ys, ysd):
    x = np.zeros((t.size, 11))
    x[:, 7], x[:, 8] = ys, ysd
    return x


def test_creep_speed_leaves_out_the_travel_stop():
    t = np.arange(0.0, 6.0, 1e-3)
    ysd = np.where(t < 5.0, 0.01, 0.0)  # creeps at 10 mm/s, then stands at the stop
    ys = np.minimum(0.25 + 0.01 * t, 0.30)
    ys[t >= 5.0] = 0.30
    moves = [{"accepted": True, "planned_end": 3.0}]
    c = GS.creep_speed(t, _truth(t, ys, ysd), moves, travel=((-0.3, 0.3), (-0.3, 0.3)))
    assert c["creep_speed_m_s"] == pytest.approx(0.01)
    assert c["creep_speed_axes_m_s"]["y"] == pytest.approx(0.01)
    assert c["slider_at_travel_stop"] is True
    # without the stops the standing samples dilute it
    c2 = GS.creep_speed(t, _truth(t, ys, ysd), moves)
    assert c2["creep_speed_m_s"] < 0.01 and c2["slider_at_travel_stop"] is False
    # no move: nan
    assert math.isnan(GS.creep_speed(t, _truth(t, ys, ysd), [])["creep_speed_m_s"])
    with pytest.raises(ValueError, match="truth shape"):
        GS.creep_speed(t, np.zeros((3, 11)), moves)
    with pytest.raises(ValueError, match="window"):
        GS.creep_speed(t, _truth(t, ys, ysd), moves, window=(2.0, 1.0))


def test_controller_parameters_map_the_scenario_vocabulary():
    p = GS.controller_parameters({"levitation_law": "lqg", "vibration_control": False,
                                  "servo_law": "two_dof", "servo_W": 3000})
    assert p == {"levitation_law": "lqg", "vibration_control": False,
                 "conveyor.servo_mode": "2dof", "conveyor.servo_w": 3000.0}
    assert GS.controller_parameters({"servo_law": "optimal"}) == {"conveyor.servo_mode": "optimal"}
    with pytest.raises(ValueError, match="servo_law = 'fast'"):
        GS.controller_parameters({"servo_law": "fast"})
    with pytest.raises(ValueError, match="'no_such_parameter'"):
        GS.controller_parameters({"no_such_parameter": 1})
    with pytest.raises(ValueError, match="conveyor.servo_w"):
        GS.controller_parameters({"conveyor.servo_w": -1.0})


def test_sim_parameters_and_prepare_check_before_starting():
    assert GS.sim_parameters({"anti_alias_filter": False}, 3) == {
        "anti_alias_filter": False, "initial": "support", "seed": 3}
    with pytest.raises(ValueError, match="no_such_option"):
        GS.sim_parameters({"no_such_option": 1})
    with pytest.raises(ValueError, match="seed"):
        GS.sim_parameters({}, -1)
    # a sensor fault is a sim parameter, not a service: refused up front
    with pytest.raises(ValueError, match="sensor_fault"):
        GS.prepare("sensor_fault_h1_open")
    with pytest.raises(ValueError, match="duration"):
        GS.prepare("conveyance_2dof_period_0p4", duration=-1.0)
    plan = GS.prepare("conveyance_step_disturbance_two_dof")
    assert plan.controller["conveyor.servo_mode"] == "2dof"
    assert plan.travel == ((-0.3, 0.3), (-0.3, 0.3))


def test_prepare_keeps_only_the_events_within_the_duration():
    # liftoff_landing: levitate at 0.2 s, land at 4.0 s (6 s long)
    times = lambda plan: [(round(float(e.t), 6), e.action) for e in plan.events]  # noqa: E731
    assert times(GS.prepare("liftoff_landing")) == [(0.2, "levitate"), (4.0, "land")]
    assert times(GS.prepare("liftoff_landing", duration=3.0)) == [(0.2, "levitate")]
    # on the sample grid, as offline applies them: an event at the last tick happens
    assert times(GS.prepare("liftoff_landing", duration=4.0)) == [(0.2, "levitate"), (4.0, "land")]
    assert times(GS.prepare("liftoff_landing", duration=3.999)) == [(0.2, "levitate")]
    # an event the graph cannot apply is refused only when the run would reach it
    # (sensor_fault_h1_open: the fault at 2.0 s is its only event)
    assert GS.prepare("sensor_fault_h1_open", duration=1.5).events == []


def test_figure_sets_are_scenario_files():
    known = offline.list_scenarios()
    assert set(GS.FIGURE_SCENARIOS) <= set(known)
    assert len(GS.FIGURE_SETS["disturbance"]) == 4
    assert GS.scenario_names(["a,b", "a"], known=None) == ["a", "b"]
    assert GS.scenario_names([], ["moves"]) == list(GS.FIGURE_SETS["moves"])
    with pytest.raises(ValueError, match="set = 'nope'"):
        GS.scenario_names([], ["nope"])
    with pytest.raises(ValueError, match="no_such_scenario"):
        GS.scenario_names(["no_such_scenario"], known=known)


def _simulate(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "simulate", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_simulate_graph_refuses_bad_input_before_starting_anything():
    r = _simulate("--scenario", "conveyance_2dof_period_0p4", "--graph", "--controller", "servo_law=fast")
    assert r.returncode == 2 and "servo_law = 'fast'" in r.stderr, r.stderr
    r = _simulate("--scenario", "sensor_fault_h1_open", "--graph")
    assert r.returncode == 2 and "sensor_fault" in r.stderr, r.stderr
    r = _simulate("--scenario", "conveyance_2dof_period_0p4", "--graph", "--histories", "--json")
    assert r.returncode == 2 and "--histories" in r.stderr, r.stderr
    r = _simulate("--set", "nope")
    assert r.returncode == 2 and "moves" in r.stderr, r.stderr


def test_simulate_offline_json_has_through_and_creep():
    r = _simulate("--scenario", "conveyance_2dof_period_0p4", "--json", "--duration", "3.5", "-q")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["through"] == "offline"
    assert "creep_speed_m_s" in out["metrics"] and "residual_swing_m" in out["metrics"]


# ----------------------------------------------------------------------------
# through the graph


def _run(name, repo_root, ros_env, tmp_path):
    res = GS.run(name, root=repo_root, env=ros_env, log_dir=tmp_path / name, timeout=800.0)
    print(f"{name} (graph): {res.steps} steps, {res.steps_per_second:.0f} steps/s, "
          f"swing {res.metrics['residual_swing_m']}, creep {res.metrics['creep_speed_m_s']}, "
          f"final error {res.metrics['final_position_error_m']}")
    assert res.metrics["touched_pole_face"] is False
    assert len(res.moves) == 1 and res.moves[0]["accepted"]
    return res


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_matched_period_2dof_move_through_the_graph(repo_root, ros_env, tmp_path, graph_nodes):
    res = _run("conveyance_2dof_period_0p4", repo_root, ros_env, tmp_path)
    m = res.metrics
    mv = res.moves[0]
    assert mv["period"] == 0.4 and mv["distance"] == [0.25, 0.0]
    # the move ran to its planned end and the window after it is in the run
    assert res.truth[-1, 0] >= mv["planned_end"] + 1.5
    assert m["residual_swing_m"]["y"] <= 0.1e-3 and m["residual_swing_m"]["z"] <= 0.1e-3, m
    assert m["final_position_error_m"] <= 0.1e-3, m
    out = res.as_dict()
    assert out["through"] == "graph"
    # the same metric keys as the offline path
    off = offline.run("conveyance_2dof_period_0p4", duration=2.0, record_every=10)
    off_keys = set(GS.add_creep(off.metrics, off.t, off.truth, off.moves)) - {"ring_down"}
    assert off_keys <= set(out["metrics"])
    json.dumps(out, allow_nan=False)


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_step_force_two_dof_comes_to_rest_optimal_servo_creeps(repo_root, ros_env, tmp_path, graph_nodes):
    runs = {name: _run(f"conveyance_step_disturbance_{name}", repo_root, ros_env, tmp_path)
            for name in ("two_dof", "optimal")}
    for res in runs.values():
        mv = res.moves[0]
        force = [e for e in res.events if e["action"] == "force"]
        # 0.05 N in +y from 1 s after the start of the move (2.5 s vs 1.5 s of the scenario)
        assert len(force) == 1 and force[0]["kind"] == "step" and force[0]["force"] == [0.0, 0.05, 0.0]
        assert force[0]["t"] - mv["t"] == pytest.approx(1.0, abs=2e-3)
        # the force reached the ball (ground truth carries it)
        gt = res.truth
        assert np.any(np.isclose(gt[:, 14], 0.05)) and not np.any(gt[gt[:, 0] < force[0]["t"] - 2e-3, 14])
    two, opt = runs["two_dof"], runs["optimal"]
    end = two.moves[0]["planned_end"]
    gt = two.truth
    # 2-DOF: the slider stops (velocity error integrated away) and the ball hangs still,
    # deflected by the force, at the end of the settle window
    assert abs(two.metrics["creep_speed_m_s"]) <= 1.0e-3, two.metrics
    late_swing = M.residual_swing(gt[:, 0], gt[:, 2], end, (2.0, 2.5))
    assert late_swing <= 0.1e-3, late_swing
    # optimal servo: no integral, the slider keeps creeping with the force (+y)
    assert opt.metrics["creep_speed_axes_m_s"]["y"] >= 5.0e-3, opt.metrics
    assert opt.metrics["creep_speed_m_s"] >= 10.0 * abs(two.metrics["creep_speed_m_s"])
