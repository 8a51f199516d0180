"""``./maglev demo``: the whole sequence through the real graph (lockstep), and its arguments."""

import json
import os
import re
import subprocess
import sys

import pytest

from maglev_bringup import graph as G



def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False


def _demo(args, env, timeout):
    return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "demo", *args], env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_demo_bad_arguments_exit_2(ros_env):
    r = _demo(["--ns", "9bad"], ros_env, 60)
    assert r.returncode == 2 and "namespace" in r.stderr
    r = _demo(["--mode", "fast"], ros_env, 60)
    assert r.returncode == 2


def test_board_truth_refuses_an_unknown_force_kind_and_posts_nothing(tmp_path):
    """The demo's side of the emulator's truth file: a kind that is not impulse, step or clear
    is named and no request reaches the board."""
    from maglev_bringup.commands.demo import BoardTruth
    from maglev_model.validation import ParameterError
    from maglev_sim.truth_tap import TruthStore

    truth = BoardTruth(TruthStore.create(8, directory=str(tmp_path)))
    try:
        with pytest.raises(ParameterError, match=r"^kind = 'pulse': expected one of 'impulse', 'step', 'clear'"):
            truth.inject((0.1, 0.0, 0.0), 1.0, 0.01, kind="pulse")
        assert truth.store.request() is None
    finally:
        truth.close()


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_demo_lockstep_end_to_end(repo_root, ros_env, tmp_path, graph_nodes):
    bag = tmp_path / "demo_bag"
    record = True
    try:
        G.find_executable("maglev_analysis", "recorder", repo_root)
    except G.GraphError:
        record = False
    args = ["--json", "--ns", f"demo_{os.getpid()}", "--log-dir", str(tmp_path / "logs"),
            "--timeout", "1100"] + (["--bag", str(bag)] if record else ["--no-record"])
    r = _demo(args, ros_env, 1180)
    assert r.returncode in (0, 1), r.stderr[-3000:]
    summary = json.loads(r.stdout)
    print("demo:", {k: summary[k] for k in ("steps", "wall_time_s", "steps_per_second", "passed")},
          json.dumps(summary["metrics"])[:1500])
    # exit status = the targets
    assert (r.returncode == 0) == summary["passed"] == all(c["ok"] for c in summary["checks"])
    m = summary["metrics"]
    for key in ("max_abs_x_m", "settling_time_s", "ring_down_time_s", "residual_swing_m",
                "final_position_error_m"):
        assert key in m
    # the parts the rest of the stack is tested for elsewhere hold through the graph too
    assert m["touched_pole_face"] is False
    assert m["max_abs_x_m"] <= 1.0e-3
    assert len(m["ring_down"]) == 2
    assert summary["landed"] is True, (summary["controller_modes"], summary["deadlines"])
    if summary["moves"]:
        assert summary["moves"][0]["distance"] == [0.25, 0.0]
        assert m["residual_swing_after"] == "move"
    # every node stopped
    pids = [int(p) for p in re.findall(r"\((\d+)\)", r.stderr.split("demo: graph up", 1)[1].splitlines()[0])]
    assert len(pids) >= 1  # the shipped default hosts sim, estimator, controller in one process
    assert not [p for p in pids if _alive(p)]
    if record:
        assert (bag / "metadata.yaml").is_file(), os.listdir(tmp_path)


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_demo_realtime_reports_deadline_statistics(repo_root, ros_env, tmp_path, graph_nodes):
    """The same demo at 1 kHz on the wall clock: it levitates, takes the impulses, lands,
    and reports the simulator's deadline counters (the figures themselves are the
    benchmark's: ``./maglev bench realtime``)."""
    args = ["--json", "--mode", "realtime", "--no-record", "--no-move", "--ns", f"rt_{os.getpid()}",
            "--log-dir", str(tmp_path / "logs"), "--timeout", "500"]
    r = _demo(args, ros_env, 560)
    assert r.returncode in (0, 1), r.stderr[-3000:]
    summary = json.loads(r.stdout)
    assert summary["mode"] == "realtime"
    dl = summary["deadlines"]
    # a real-time run of ~14 s: the sim ticked on the wall clock the whole time
    assert dl["ticks"] >= 8000, dl
    assert 0.0 <= dl["on_time_fraction"] <= 1.0
    # the sim's own latency histogram: scheduled tick -> arrival of the answering command
    assert 0.0 < dl["latency_p50_us"] <= dl["latency_p99_us"] <= dl["latency_max_us"]
    assert 0.0 <= dl["late_answers"] <= dl["ticks"] + 5000
    m = summary["metrics"]
    assert m["touched_pole_face"] is False
    modes = summary["controller_modes"]
    if summary["landed"]:
        assert len(m["ring_down"]) == 2
    else:
        # a starved host (this machine's hypervisor takes CPU from it): the sim overran its
        # ticks and the controller's own rule for missed estimates landed the ball, under
        # control and never at the pole face (issue 20 item 6), then reported FAULT
        starved = ("no state_estimate for", "persistent misses")
        assert dl["overruns"] > 0, (modes, dl)
        assert modes[-1]["mode"] == "fault" and any(f.startswith(starved) for f in modes[-1]["faults"]), modes
        assert "landing" in [e["mode"] for e in modes], modes


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_demo_board_emulator_lockstep_meets_the_targets(ros_env, tmp_path, graph_nodes):
    """``./maglev demo --board emulator`` in lockstep: the board emulator (UDP, its own
    rig, no ground_truth on the graph), the driver, the estimator and the controller pass
    every target of the demo (SPEC sections 7, 8): the move is found on the board's time
    base, so the final error and the residual swing are measured after it."""
    args = ["--board", "emulator", "--json", "--no-record", "--ns", f"demo_board_{os.getpid()}",
            "--log-dir", str(tmp_path / "logs"), "--timeout", "800"]
    r = _demo(args, ros_env, 880)
    assert r.returncode in (0, 1), r.stderr[-3000:]
    summary = json.loads(r.stdout)
    failed = [c for c in summary["checks"] if not c["ok"]]
    assert r.returncode == 0 and summary["passed"], (failed, r.stderr[-2000:])
    m = summary["metrics"]
    mv = summary["moves"][0]
    assert mv["distance"] == [0.25, 0.0] and mv["t"] is not None and mv["planned_end"] is not None
    assert mv["planned_end"] - mv["t"] == pytest.approx(mv["duration"], abs=2e-3)
    assert m["residual_swing_after"] == "move"
    assert m["final_position_error_m"] <= 0.1e-3
    assert max(m["residual_swing_m"]["y"], m["residual_swing_m"]["z"]) <= 0.1e-3
    assert m["touched_pole_face"] is False and m["max_abs_x_m"] <= 1.0e-3
    assert summary["landed"] is True
