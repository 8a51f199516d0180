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
from maglev_bringup.bench import report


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
                                 "selected": "naive", "cpu": {"sim": 0.3}},
               "lockstep": {"steps_per_second": 800.0, "selected": "direct_events"},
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
    md = tmp_path / "bench.md"
    assert cli.main(["bench", "realtime", "lockstep", "--json", "--quick", "--duration", "3",
                     "--configs", "direct_events", "--markdown", str(md), "-q"]) == 0
    res = json.loads(capsys.readouterr().out)
    rt = res["realtime_1khz"]
    for key in ("on_time_fraction", "latency_p50_ms", "latency_p99_ms", "latency_max_ms", "lost_samples",
                "cpu", "wake_p99_us", "probe_latency_p99_ms"):
        assert key in rt, (key, rt)
    assert rt["configs"]["direct_events"]["ok"], rt
    # the window's latency comes from the sim's own histogram, reset at the window's start
    assert rt["latency_p50_ms"] <= rt["latency_p99_ms"] <= rt["latency_max_ms"]
    floor = rt["floor"]
    assert floor["ok"] and 0.0 <= floor["on_time_fraction"] <= 1.0, floor
    from maglev_bringup.bench import realtime
    # the floor's work: the graph's median tick -> command time, then the rest of its tick
    pre, rest = realtime.floor_work(rt["configs"]["direct_events"])   # one round: its median
    assert floor["work_us"] == pytest.approx(pre, abs=0.1) and floor["rest_us"] == pytest.approx(rest, abs=0.1)
    assert rt["work_p50_us"] <= rt["work_p99_us"] <= rt["work_max_us"]
    assert floor["work_p50_us"] <= floor["work_p99_us"] <= floor["work_max_us"]
    assert "timer floor" in md.read_text()
    assert res["lockstep"]["steps_per_second"] > 0, res["lockstep"]
    assert "lockstep" in md.read_text()


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.parametrize("which,on_key,off_key,parameter", [
    ("compiled", "compiled", "numpy", "compiled")])   # (the sim's A/B parameters are retired)
def test_bench_paired_switches_the_parameter_in_one_running_graph(ros_env, capsys, which, on_key,
                                                                   off_key, parameter):
    """``bench slack`` / ``relay`` / ``fastlane`` / ``compiled``: one graph, the parameter switched window by
    window (A B B A), each window's on-time fraction, tick work and latency from the sim's
    counters; the pairs' differences are theirs."""
    assert cli.main(["bench", which, "--json", "--rounds", "2", "--duration", "2", "-q"]) == 0
    ab = json.loads(capsys.readouterr().out)[which]
    assert ab["ok"] and ab["dead"] == [] and ab["pairs"] == 2 and ab["parameter"] == parameter, ab
    on, off = ab[on_key]["windows"], ab[off_key]["windows"]
    assert len(on) == len(off) == 2 and all(0.0 <= f <= 1.0 for f in on + off)
    assert ab["paired_differences"] == pytest.approx([on[0] - off[0], on[1] - off[1]])
    assert 0 <= ab[f"pairs_in_favour_of_{which}"] <= 2
    for key in (on_key, off_key):        # the histograms are the window's own
        w = ab[key]
        assert 0 < w["work_p50_us"] <= w["work_p99_us"] and len(w["work_p50_us_windows"]) == 2, w
        assert 0 < w["latency_p50_us"] <= w["latency_p99_us"], w
    text = report.markdown({"machine": {"cpu": "x", "cores": 2}, which: ab})
    assert f"## {parameter} A/B in one graph" in text and f"| {which} minus " in text, text


def test_bench_slack_refuses_a_graph_without_the_composed_path():
    from maglev_bringup.bench import slack

    with pytest.raises(ValueError, match="config = 'direct_events_fifo': expected a composition 'all'"):
        slack.run({"configs": ["direct_events_fifo"]})
    with pytest.raises(ValueError, match="config = 'nosuch': expected one of"):
        slack.run({"configs": ["nosuch"]})
    with pytest.raises(ValueError, match=r"duration = 0.5: expected a finite value > 1.0 \(s\)"):
        slack.run({"duration": 0.5})
    from maglev_bringup.bench import paired, relay

    with pytest.raises(ValueError, match="config = 'all_events_fifo': expected a composition 'all' "
                                         "with a relay"):
        relay.run({"configs": ["all_events_fifo"]})
    with pytest.raises(ValueError, match="which = 'nosuch': expected one of slack, relay, fastlane, compiled"):
        paired.run({}, "nosuch")


@pytest.mark.graph
@pytest.mark.slow
def test_bench_recorder_and_multirig_report_their_keys(ros_env):
    from maglev_bringup.bench import multirig, recorder

    rec = recorder.run({"rates": [1000.0], "duration": 1.0})
    assert rec["runs"][0].get("written") is not None, rec
    assert "max_rate_zero_drops_hz" in rec and "zero_drops_at_1khz" in rec
    mr = multirig.run({"config": "direct_events", "max_rigs": 1, "duration": 2.0})
    assert mr["runs"][0]["rigs"] == 1 and "worst_on_time_fraction" in mr["runs"][0], mr
    assert "max_rigs_on_time" in mr


@pytest.mark.graph
@pytest.mark.parametrize("executor,spin", [("single", "spin"), ("multi", "spin"), ("events", "once")])
def test_pingpong_stops_on_sigterm(ros_process, executor, spin):
    p = ros_process([sys.executable, "-m", "maglev_bringup.pingpong", "pong", "--executor", executor,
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


def test_timer_floor_counts_a_tick_late_when_its_work_ends_after_the_next():
    from maglev_bringup.bench import timer_floor

    res = timer_floor.run(0.05, 1e-3, 100.0, rest_us=50.0)
    assert res["ticks"] == 50 and 0.0 <= res["on_time_fraction"] <= 1.0
    assert res["wake_p50_us"] <= res["wake_p99_us"] <= res["wake_p999_us"] <= res["wake_max_us"]
    # calibrated at the best speed: about its nominal length (a loose bound: on this VM the
    # calibration's own trials scatter, and one run took 0.91 of it)
    assert res["work_p50_us"] >= 0.5 * 150.0 and res["slowdown_p99"] >= 0.5
    # the work is counted in iterations, not in time: told the machine is 20 times faster
    # than it is, 100 µs of work take ~2 ms, and every tick misses its deadline
    slow = timer_floor.run(0.02, 1e-3, 100.0, per_us=20.0 * timer_floor.calibrate())
    assert slow["on_time_fraction"] == 0.0 and slow["work_p50_us"] > 1000.0
    with pytest.raises(ValueError, match=r"work_us = 800\.0, rest_us = 200\.0.*0 <= work \+ rest < period"):
        timer_floor.run(0.05, 1e-3, 800.0, rest_us=200.0)
    with pytest.raises(ValueError, match=r"per_us = 0\.0: expected > 0 iterations per µs"):
        timer_floor.run(0.05, 1e-3, 100.0, per_us=0.0)


def test_floor_work_splits_the_graphs_tick_at_its_command():
    from maglev_bringup.bench import realtime

    assert realtime.floor_work({"latency_p50_ms": 0.17, "wake_p50_us": 20.0, "work_p50_us": 340.0}) \
        == pytest.approx((150.0, 190.0))
    assert realtime.floor_work({}) == (250.0, 0.0)
    # a graph slower than its period: at most 90 % of it, the rest cut first
    assert realtime.floor_work({"latency_p50_ms": 0.8, "wake_p50_us": 0.0, "work_p50_us": 1500.0}) \
        == pytest.approx((800.0, 100.0))
    assert realtime.floor_work({"latency_p50_ms": 1.8, "work_p50_us": 2500.0}) == pytest.approx((900.0, 0.0))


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
def test_composed_real_time_graph_gives_observers_every_topic(ros_env):
    """The shipped real-time graph (sim + estimator + controller in one process, the control
    loop by calls in the sim's ticking thread): an observer gets every sample, estimate and
    command, and the status (every 10th period); each node publishes its own topics after
    the command is in, the estimate before the command, with its own sample's values."""
    from maglev_bringup.bench.common import unique_ns
    from maglev_bringup.bench.graphrun import GraphConfig, GraphRun

    cfg = GraphConfig(mode="realtime", compose="all", executor="events")
    ns = unique_ns("loop_graph")
    run = GraphRun(cfg, ns).start()
    obs = _Observer(ns)
    try:
        raw, est, cmd = (obs.stamps[t] for t in ("raw_sample", "state_estimate", "actuator_command"))
        deadline = time.monotonic() + 90.0
        while min(len(raw), len(est), len(cmd)) < 2500 and time.monotonic() < deadline \
                and not run.dead():
            time.sleep(0.1)
        assert min(len(raw), len(est), len(cmd)) >= 2500, (run.dead(), run.log_tail("rig"))
        time.sleep(0.2)                    # the last ones' copies
        # a window from when all three writers were matched (discovery ends at other times)
        first = max(min(raw), min(est), min(cmd)) + 100
        seqs = [s for s in sorted(raw)[:-100] if s >= first]
        assert len(seqs) > 2000
        missed = [s for s in seqs if s not in est or s not in cmd]
        assert not missed, (f"copies missed: {len(missed)} of {len(seqs)}, from seq {missed[0]} "
                            f"(sim status {obs.sim_status})")
        cur = obs.current
        assert all(cur["raw_sample"][s] == cur["state_estimate"][s] for s in seqs
                   if s in cur["raw_sample"] and s in cur["state_estimate"])
        assert len(set(cur["raw_sample"]) & set(seqs)) > 0.9 * len(seqs)
        assert all(est[s] <= cmd[s] for s in seqs)
        status = [s for s in list(obs.stamps["controller_status"])   # (a copy: the spin thread adds)
                  if seqs[0] <= s <= seqs[-1]]
        assert len(status) >= 0.9 * len(seqs) / 10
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
    still published: no seq gap at the estimator and no period without a command."""
    import signal

    from maglev_bringup.bench.common import unique_ns
    from maglev_bringup.bench.graphrun import GraphConfig, GraphRun
    from maglev_bringup.bench.probe import Probe
    from maglev_bringup.bench.realtime import _est_counters, _sim_counters

    ns = unique_ns("stall")
    run = GraphRun(GraphConfig(mode="realtime", compose="all", executor="events"), ns).start()
    probe = None
    try:
        probe = Probe(ns, use_sim_time=False, commands=False, status=True, diagnostics=True)

        def counters():
            n = len(probe.diag_series("simulator"))   # a status made from now on
            assert probe.wait_for(lambda: len(probe.diag_series("simulator")) > n + 1, 30.0)
            return _sim_counters(probe), _est_counters(probe)

        assert probe.wait_for(lambda: _sim_counters(probe) is not None
                              and _est_counters(probe).get("samples", 0) > 500, 60.0), run.log_tail("rig")
        (s0, e0) = counters()
        # composed, the sim is built last and the control path wired right after it: its
        # first periods are answered (built first, ~700 went without a command at start)
        assert s0["missing_commands"] < 100, s0
        pid = run.pids()["rig"]
        for _ in range(3):
            os.kill(pid, signal.SIGSTOP)
            time.sleep(0.3)
            os.kill(pid, signal.SIGCONT)
            time.sleep(0.5)
        (s1, e1) = counters()
        assert s1["seq"] - s0["seq"] > 1000, (s0, s1)
        assert e1["samples"] - e0["samples"] > 1000, (e0, e1)
        assert e1["seq_gaps"] == e0["seq_gaps"], (e0, e1)
        assert s1["missing_commands"] == s0["missing_commands"], (s0, s1)
        assert not run.dead(), run.log_tail("rig")
    finally:
        if probe is not None:
            probe.close()
        run.stop()
