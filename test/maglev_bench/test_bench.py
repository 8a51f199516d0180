"""./maglev bench machinery: each sub-benchmark runs and reports its keys.

Functional checks only (the machine is shared): no timing is asserted.
"""

import json
import os
import signal
import sys
import time

import pytest

from maglev_bringup import cli
from maglev_bench import report


def test_bench_lists_and_rejects_unknown_names(capsys):
    assert cli.main(["bench", "nosuch"]) == 2
    assert "expected one of" in capsys.readouterr().err
    assert cli.main(["bench", "floor", "--rounds", "0"]) == 2


def test_bench_markdown_names_the_machine():
    results = {"machine": {"cpu": "Test CPU", "cores": 2, "load_average": [1.0, 1.0, 1.0],
                           "load_average_end": [2.0, 2.0, 2.0]},
               "floor": {"hop_latency_us": 123.0, "rtt_p50_us": 250.0, "rtt_p99_us": 900.0,
                         "variants": {"baseline": {"ok": True, "hop_latency_us": 123.0}}},
               "realtime_1khz": {"on_time_fraction": 0.5, "latency_p99_ms": 3.0, "lost_samples": 2,
                                 "config": "realtime/sim/all", "cpu": {"sim": 0.3}},
               "lockstep": {"steps_per_second": 800.0, "config": "lockstep/sim/all"},
               "targets": [{"key": "lockstep.steps_per_second", "target": ">= 2000.0", "value": 800.0,
                            "met": False}]}
    text = report.markdown(results)
    assert "Test CPU" in text and "2 cores" in text
    assert "| floor: hop latency" in text and "missed" in text and "| baseline |" in text


@pytest.mark.graph
@pytest.mark.slow
def test_bench_floor_reports_hop_latency(ros_env, capsys):
    assert cli.main(["bench", "floor", "--json", "--quick", "--variants", "baseline,events_executor",
                     "--rounds", "1", "-q"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["machine"]["cores"] >= 1
    fl = res["floor"]
    assert fl["hop_latency_us"] is not None and fl["hop_latency_us"] > 0
    for name in ("baseline", "events_executor"):
        v = fl["variants"][name]
        assert v["ok"], v
        for key in ("hop_latency_us", "rtt_p50_us", "rtt_p99_us", "lost", "cpu_ping", "cpu_answer"):
            assert key in v, key


@pytest.mark.slow
def test_bench_sim_prints_the_simulator_keys_at_top_level(capsys):
    pytest.importorskip("control")
    assert cli.main(["bench", "sim", "--json", "--quick", "-q"]) == 0
    res = json.loads(capsys.readouterr().out)
    for key in ("real_time_factor", "python_control_real_time_factor", "speedup_vs_python_control"):
        assert key in res and key in res["sim"], key
    assert {t["key"] for t in res["targets"]} >= {"sim.real_time_factor", "sim.speedup_vs_python_control"}


@pytest.mark.graph
@pytest.mark.slow
def test_bench_realtime_and_lockstep_report_their_keys(ros_env, capsys, tmp_path):
    """The shipped graphs only: the simulated rig and the board emulator through the rig
    host with the recorder on, each key with the same rounds' timer floor; lockstep."""
    md = tmp_path / "bench.md"
    assert cli.main(["bench", "realtime", "lockstep", "--json", "--quick", "--duration", "3",
                     "--rigs", "realtime_1khz,realtime_1khz_board_recorded", "--markdown", str(md),
                     "-q"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert "realtime_1khz_board" not in res and "realtime_1khz_recorded" not in res
    from maglev_bench import realtime

    for key, board in (("realtime_1khz", "/sim/"), ("realtime_1khz_board_recorded", "/emulator/")):
        rt = res[key]
        for name in ("on_time_fraction", "latency_p50_ms", "latency_p99_ms", "latency_max_ms",
                     "lost_samples", "duration_s", "rounds", "cpu", "wake_p99_us", "work_p50_us",
                     "probe_latency_p99_ms", "touched_pole_face"):
            assert name in rt, (key, name, rt)
        assert rt["ok"] and rt["rounds"] == 1 and board in rt["config"], rt
        assert rt["config"] == realtime.shipped("realtime", *realtime.RIGS[key]).label()
        assert 0.0 <= rt["on_time_fraction"] <= 1.0 and rt["lost_samples"] >= 0
        # the window's latency from the sim's own histogram, or the board's own view
        assert rt["latency_p50_ms"] <= rt["latency_p99_ms"] <= rt["latency_max_ms"]
        assert rt["probe_samples"] > 0 and rt["probe_commands"] > 0, rt
        floor = rt["floor"]
        assert floor["ok"] and 0.0 <= floor["on_time_fraction"] <= 1.0, floor
        # the floor's work: the graph's median work before its command, then the rest of its tick
        pre, rest = realtime.floor_work(rt, res["realtime_1khz"]["floor"]["work_us"])   # one round
        assert floor["work_us"] == pytest.approx(pre, abs=0.1) and floor["rest_us"] == pytest.approx(rest, abs=0.1)
        assert floor["work_p50_us"] <= floor["work_p99_us"] <= floor["work_max_us"]
        assert [r["floor_on_time_fraction"] for r in rt["runs"]] == [floor["on_time_fraction"]]
        assert {t["key"] for t in res["targets"]} >= {f"{key}.on_time_fraction", f"{key}.touched_pole_face"}
    assert "recorder" in res["realtime_1khz_board_recorded"]["cpu"], res["realtime_1khz_board_recorded"]["cpu"]
    text = md.read_text()
    assert "realtime_1khz_board_recorded" in text and "timer floor" in text
    assert res["lockstep"]["steps_per_second"] > 0, res["lockstep"]
    assert "lockstep" in text


def test_bench_check_judges_real_time_against_the_targets_or_the_same_rounds_floor():
    from maglev_bench.commands import bench

    good = {"on_time_fraction": 0.9995, "latency_p99_ms": 0.2, "lost_samples": 0, "touched_pole_face": False,
            "floor": {"on_time_fraction": 0.9999}}
    slow = {"on_time_fraction": 0.60, "latency_p99_ms": 20.0, "lost_samples": 3, "touched_pole_face": False,
            "floor": {"on_time_fraction": 0.62}}
    worse = dict(slow, on_time_fraction=0.10)
    targets = bench.check_targets({"realtime_1khz": good, "realtime_1khz_board": slow,
                                   "realtime_1khz_recorded": worse})
    by_key = {t["key"]: t for t in targets}
    assert all(by_key[f"realtime_1khz.{k}"]["met"] for k in bench.REALTIME_TARGETS)
    # a slow host: within 0.5 points of its floor, never the pole face; p99 and losses not judged
    assert by_key["realtime_1khz_board.on_time_fraction"] == {
        "key": "realtime_1khz_board.on_time_fraction", "target": ">= 0.615", "value": 0.60, "met": False}
    assert "realtime_1khz_board.latency_p99_ms" not in by_key
    assert not by_key["realtime_1khz_recorded.on_time_fraction"]["met"]
    assert bench.check_targets({"realtime_1khz": dict(slow, on_time_fraction=0.616)})[0]["met"]
    assert not bench.check_targets({"realtime_1khz": dict(good, touched_pole_face=True)})[-1]["met"]


def test_bench_check_exits_1_naming_the_missed_target(capsys, monkeypatch):
    from maglev_bench import sim

    monkeypatch.setattr(sim, "run", lambda _o: {"real_time_factor": 1.0, "speedup_vs_python_control": 20.0})
    assert cli.main(["bench", "sim", "--json", "-q"]) == 0
    capsys.readouterr()
    assert cli.main(["bench", "sim", "--json", "--check", "-q"]) == 1
    assert "target missed: sim.real_time_factor = 1.0, expected >= 50.0" in capsys.readouterr().err
    assert cli.main(["bench", "realtime", "--stress", "-2"]) == 2
    assert cli.main(["bench", "realtime", "--rigs", "nosuch"]) == 2


@pytest.mark.graph
@pytest.mark.slow
def test_bench_recorder_and_multirig_report_their_keys(ros_env):
    from maglev_bench import multirig, recorder

    rec = recorder.run({"rates": [1000.0], "duration": 1.0})
    assert rec["runs"][0].get("written") is not None, rec
    assert "max_rate_zero_drops_hz" in rec and "zero_drops_at_1khz" in rec
    mr = multirig.run({"max_rigs": 1, "duration": 2.0})
    assert mr["runs"][0]["rigs"] == 1 and "worst_on_time_fraction" in mr["runs"][0], mr
    assert "max_rigs_on_time" in mr


@pytest.mark.graph
@pytest.mark.parametrize("executor,spin", [("single", "spin"), ("multi", "spin"), ("events", "once")])
def test_pingpong_stops_on_sigterm(ros_process, executor, spin):
    p = ros_process([sys.executable, "-m", "maglev_bench.pingpong", "pong", "--executor", executor,
                     "--spin", spin, "--ns", f"term_{executor}"])
    assert p.wait_for_output("pingpong: ready", timeout=30), p.output()
    p.popen.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + 10
    while p.popen.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert p.popen.poll() == 0, p.output()


@pytest.mark.graph
def test_composed_hosts_estimator_and_controller(ros_process, repo_root):
    exe = repo_root / "install/maglev_bringup/lib/maglev_bringup/composed"
    p = ros_process([exe, "estimator", "controller", "--direct", "--executor", "events",
                     "--params", f"estimator={repo_root / 'config/estimator.yaml'}",
                     "--params", f"controller={repo_root / 'config/controller.yaml'}",
                     "--ros-args", "-r", "__ns:=/composed_test"])
    assert p.wait_for_output("composed: running estimator, controller (direct)", timeout=60), p.output()
    p.popen.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + 10
    while p.popen.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert p.popen.poll() == 0, p.output()


def test_timer_floor_reports_every_tick_and_refuses_work_longer_than_its_period():
    from maglev_bench import timer_floor

    res = timer_floor.run(0.05, 1e-3, 100.0, rest_us=50.0)
    assert res["ticks"] == 50 and 0.0 <= res["on_time_fraction"] <= 1.0
    assert res["wake_p50_us"] <= res["wake_p99_us"] <= res["wake_p999_us"] <= res["wake_max_us"]
    assert res["work_p50_us"] <= res["work_p99_us"] <= res["work_max_us"]
    assert (res["work_us"], res["rest_us"]) == (100.0, 50.0)
    with pytest.raises(ValueError, match=r"work_us = 800\.0, rest_us = 200\.0.*0 <= work \+ rest < period"):
        timer_floor.run(0.05, 1e-3, 800.0, rest_us=200.0)
    with pytest.raises(ValueError, match=r"per_us = 0\.0: expected > 0 iterations per µs"):
        timer_floor.run(0.05, 1e-3, 100.0, per_us=0.0)


def test_floor_work_splits_the_graphs_tick_at_its_command():
    from maglev_bench import realtime

    assert realtime.floor_work({"latency_p50_ms": 0.17, "wake_p50_us": 20.0, "work_p50_us": 340.0}) \
        == pytest.approx((150.0, 190.0))
    assert realtime.floor_work({}) == (250.0, 0.0)
    # a graph slower than its period: at most 90 % of it, the rest cut first
    assert realtime.floor_work({"latency_p50_ms": 0.8, "wake_p50_us": 0.0, "work_p50_us": 1500.0}) \
        == pytest.approx((800.0, 100.0))
    assert realtime.floor_work({"latency_p50_ms": 1.8, "work_p50_us": 2500.0}) == pytest.approx((900.0, 0.0))
    # the board: its own tick's work, then the control path's (not its latency: mostly waiting)
    board = {"config": "realtime/emulator/direct", "latency_p50_ms": 0.73, "work_p50_us": 83.0}
    assert realtime.floor_work(board, 90.0) == pytest.approx((173.0, 0.0))
    assert realtime.floor_work(board) == pytest.approx((333.0, 0.0))


class _Observer:
    """A reader of the control path's topics in the test process: per seq, the writer's
    source timestamp of each topic (when its DDS copy was written)."""

    TOPICS = ("raw_sample", "state_estimate", "actuator_command", "controller_status")

    def __init__(self, namespace):
        import threading

        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from maglev_msgs.msg import ActuatorCommand, ControllerStatus, RawSample, StateEstimate
        from rclpy.executors import SingleThreadedExecutor

        from rclpy.qos import QoSProfile, ReliabilityPolicy

        # a deep reader history: a Python reader of four 1 kHz topics stalls now and then
        deep = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
        CONTROL = STATUS = deep

        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("slack_observer", namespace=namespace, context=self.ctx)
        self.stamps = {t: {} for t in self.TOPICS}
        self.current = {t: {} for t in ("raw_sample", "state_estimate")}   # the same value
        self.sim_status: dict = {}
        for t, topic, qos in ((RawSample, "raw_sample", CONTROL), (StateEstimate, "state_estimate", CONTROL),
                              (ActuatorCommand, "actuator_command", CONTROL),
                              (ControllerStatus, "controller_status", STATUS)):
            self.node.create_subscription(
                t, topic, lambda m, info, _d=self.stamps[topic]: _d.setdefault(m.seq, info["source_timestamp"]),
                qos)
        for t, topic in ((RawSample, "raw_sample"), (StateEstimate, "state_estimate")):
            self.node.create_subscription(
                t, topic, lambda m, _d=self.current[topic]: _d.setdefault(m.seq, m.current), CONTROL)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, STATUS)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.running and self.ctx.ok():
            self.executor.spin_once(timeout_sec=0.02)

    @staticmethod
    def wait_for(predicate, timeout):
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def _on_diag(self, msg):
        for st in msg.status:
            if "simulator" in st.name:
                self.sim_status = {kv.key: kv.value for kv in st.values}

    def close(self):
        import rclpy

        self.running = False
        self.thread.join(2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.mark.graph
@pytest.mark.slow
def test_composed_graph_gives_observers_every_topic(ros_env):
    """The shipped graph (sim + estimator + controller in one process, the control path by
    calls): an observer in another process gets the samples, estimates and commands of a
    window of 2000 periods, each copy with its own sample's values, and the status (every
    10th period). Lockstep, at 250 periods per wall second. Not every copy: a reliable
    writer keeps 200 (maglev_ros.qos.CONTROL_PUB), 0.8 s here, and a copy the transport
    dropped while the machine was loaded is repaired only if it is still there when the
    reader asks again; copies of a few seqs (351, 352, 555, ...) went missing so in a run beside the
    suite. So at least 99 % of the window's seqs with all three copies, the misses named;
    ``./maglev bench realtime`` counts the real-time ones (``probe_missing_commands``, the
    recorder's drops)."""
    from maglev_bench.common import unique_ns
    from maglev_bench.graphrun import GraphRun, shipped

    cfg = shipped("lockstep")
    cfg.sim_parameters["lockstep_max_rate"] = 250.0
    ns = unique_ns("observed")
    run = GraphRun(cfg, ns).start()
    obs = _Observer(ns)
    try:
        raw, est, cmd = (obs.stamps[t] for t in ("raw_sample", "state_estimate", "actuator_command"))
        deadline = time.monotonic() + 300.0     # a start-up budget, not a rate
        while min(len(raw), len(est), len(cmd)) < 2500 and time.monotonic() < deadline \
                and not run.dead():
            time.sleep(0.1)
        assert min(len(raw), len(est), len(cmd)) >= 2500, (run.dead(), run.log_tail("rig"))
        # a window from when all three writers were matched (discovery ends at other times),
        # up to 100 periods before the newest sample (their estimate and command copies are
        # waited for below)
        first = max(min(raw), min(est), min(cmd)) + 100
        seqs = [s for s in sorted(raw)[:-100] if s >= first][:2000]
        assert len(seqs) >= 1980
        seqs = list(range(seqs[0], seqs[0] + 2000))

        def missed():
            return [s for s in seqs if s not in raw or s not in est or s not in cmd]

        obs.wait_for(lambda: not missed(), 30.0)
        assert len(missed()) <= 20, missed()
        # a copy carries its own sample's values (not the next one's)
        cur = obs.current
        both = [s for s in seqs if s in cur["raw_sample"] and s in cur["state_estimate"]]
        assert len(both) >= 1980 and all(cur["raw_sample"][s] == cur["state_estimate"][s] for s in both)
        assert obs.wait_for(lambda: sum(seqs[0] <= s <= seqs[-1]
                                        for s in list(obs.stamps["controller_status"])) >= 0.99 * 2000 // 10,
                            30.0)
    finally:
        obs.close()
        run.stop()


def test_composed_rejects_bad_arguments(capsys):
    from maglev_bringup import composed

    assert composed.main(["estimator", "--direct"]) == 2
    assert composed.main(["nosuchnode"]) == 2
    assert composed.main(["sim", "driver", "estimator", "controller", "--direct"]) == 2
    assert "at most one of ['sim', 'driver']" in capsys.readouterr().err


@pytest.mark.graph
@pytest.mark.slow
def test_a_stall_of_the_real_time_rig_loses_no_sample():
    """A stall longer than 100 periods (the VM's, a debugger's, here SIGSTOP for 0.3 s)
    restarts the sim's tick schedule; the sample already stepped for the next tick is
    still published: no seq gap at the estimator and no period without a command. Counts,
    not rates: the waits are budgets, and the window after the stalls is 1000 samples
    however long they take."""
    import signal
    from dataclasses import replace

    from maglev_bench.common import unique_ns
    from maglev_bench.graphrun import GraphRun, shipped
    from maglev_bench.realtime import _est_counters, _sim_counters
    from maglev_bringup.graph import RigClient

    ns = unique_ns("stall")
    run = GraphRun(replace(shipped("realtime"), rt_priority=0), ns).start()
    probe = None
    try:
        probe = RigClient(ns, use_sim_time=False, truth=False, estimates=False)

        def counters():
            n = len(probe.diag_series("simulator"))   # a status made from now on
            assert probe.wait_for(lambda: len(probe.diag_series("simulator")) > n + 1, 60.0)
            return _sim_counters(probe), _est_counters(probe)

        assert probe.wait_for(lambda: _sim_counters(probe) is not None
                              and _est_counters(probe).get("samples", 0) > 500, 300.0), run.log_tail("rig")
        (s0, e0) = counters()
        pid = run.pids()["rig"]
        for _ in range(3):
            os.kill(pid, signal.SIGSTOP)
            time.sleep(0.3)
            os.kill(pid, signal.SIGCONT)
            time.sleep(0.5)
        assert probe.wait_for(lambda: _est_counters(probe).get("samples", 0) > e0["samples"] + 1000, 120.0)
        (s1, e1) = counters()
        assert e1["seq_gaps"] == e0["seq_gaps"], (e0, e1)
        assert s1["missing_commands"] == s0["missing_commands"], (s0, s1)
        assert not run.dead(), run.log_tail("rig")
    finally:
        if probe is not None:
            probe.close()
        run.stop()
