"""The sim node as a real process (needs ./maglev test): lockstep determinism through the
graph, equality with the offline engine, missing commands, the command watchdog and the
link-fault injection (sample loss, late commands), services, parameters, real time,
shutdown."""

import math
import os
import re
import signal
import threading
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]


def exe(repo_root):
    path = repo_root / "install" / "maglev_sim" / "lib" / "maglev_sim" / "sim"
    assert path.exists(), f"{path} not installed"
    return path


def answer(seq, current, hall0):
    """The peer's deterministic answer to a sample (a function of the sample's values)."""
    e = min(max(6.0 - 4.0 * current + 0.5 * math.sin(seq / 7.0) + 0.0 * hall0, 0.0), 10.0)
    return e, (0.02 * math.sin(seq / 40.0), -0.01), True


class Peer:
    """In-process rclpy node in the test's namespace: answers raw_sample, records everything."""

    def __init__(self, namespace, respond=True):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from maglev_msgs.msg import ActuatorCommand, GroundTruth, RawSample
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock

        from maglev_ros.qos import CLOCK, CONTROL, STATUS
        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("sim_test_peer", namespace=namespace, context=self.context)
        self.ActuatorCommand = ActuatorCommand
        self.pub = self.node.create_publisher(ActuatorCommand, "actuator_command", CONTROL)
        self.node.create_subscription(RawSample, "raw_sample", self._on_sample, CONTROL)
        self.node.create_subscription(GroundTruth, "ground_truth", self._on_truth, STATUS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, STATUS)
        self.node.create_subscription(Clock, f"/{namespace}/clock", self._on_clock, CLOCK)
        self.respond = respond
        self.samples, self.truth, self.diagnostics, self.clock = [], [], [], []
        self.lock = threading.Lock()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.running and self.context.ok():
            self.executor.spin_once(timeout_sec=0.01)

    def _on_sample(self, msg):
        with self.lock:
            self.samples.append((time.monotonic(), msg))
        if self.respond:
            e, sv, en = answer(msg.seq, msg.current, msg.hall[0])
            cmd = self.ActuatorCommand()
            cmd.header = msg.header
            cmd.seq = msg.seq
            cmd.coil_voltage = e
            cmd.slider_velocity = list(sv)
            cmd.enable = en
            self.pub.publish(cmd)

    def _on_truth(self, msg):
        with self.lock:
            self.truth.append(msg)

    def _on_clock(self, msg):
        with self.lock:
            self.clock.append(msg.clock.sec + 1e-9 * msg.clock.nanosec)

    def _on_diag(self, msg):
        for st in msg.status:
            if "simulator" in st.name:
                with self.lock:
                    self.diagnostics.append({kv.key: kv.value for kv in st.values}
                                            | {"_level": st.level, "_message": st.message})

    def count(self):
        with self.lock:
            return len(self.samples)

    def wait(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.02)
        return False

    def call(self, srv_type, name, request, timeout=10.0):
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), name
        fut = client.call_async(request)
        assert self.wait(fut.done, timeout), name
        return fut.result()

    def set_parameter(self, name, value):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        req = SetParameters.Request()
        req.parameters = [Parameter(name, value=value).to_parameter_msg()]
        return self.call(SetParameters, "sim/set_parameters", req).results[0]

    def records(self, n=None):
        with self.lock:
            msgs = [m for _, m in self.samples][:n]
        return np.array([[m.seq, m.current, *m.hall, *m.slider_position, *m.slider_velocity,
                          m.coil_voltage, *m.slider_command, m.flags] for m in msgs])

    def enabled(self, n=None):
        with self.lock:
            return np.array([m.enabled for _, m in self.samples][:n], dtype=bool)

    def close(self):
        self.running = False
        self.thread.join(timeout=2)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


@pytest.fixture
def namespace():
    return f"simtest_{os.getpid()}_{time.monotonic_ns() % 1000000}"


def start_sim(ros_process, repo_root, config_dir, namespace, *params):
    args = [exe(repo_root), "--ros-args", "--params-file", config_dir / "sim.yaml",
            "-r", f"__ns:=/{namespace}", "-r", f"/clock:=/{namespace}/clock"]
    for p in params:
        args += ["-p", p]
    proc = ros_process(args)
    assert proc.wait_for_output("sim: ", timeout=60), proc.output()
    return proc


N = 400


def lockstep_run(ros_process, repo_root, config_dir, namespace):
    sim = start_sim(ros_process, repo_root, config_dir, namespace, "seed:=7", "command_timeout:=5.0",
                    "startup_timeout:=30.0", "pwm_frequency_jitter:=30.0")
    peer = Peer(namespace)
    try:
        assert peer.wait(lambda: peer.count() >= N, 120), sim.output()
        rec = peer.records(N)
        truth = list(peer.truth)
        clock = list(peer.clock)
    finally:
        peer.close()
        assert sim.stop() == 0, sim.output()
    return rec, truth, clock, sim.output()


def test_lockstep_is_deterministic_and_equals_the_offline_engine(ros_process, repo_root, config_dir,
                                                                namespace):
    rec1, truth1, clock1, out1 = lockstep_run(ros_process, repo_root, config_dir, namespace + "a")
    rec2, _, _, _ = lockstep_run(ros_process, repo_root, config_dir, namespace + "b")
    np.testing.assert_array_equal(rec1[:, 0], np.arange(N))            # no sample lost
    np.testing.assert_array_equal(rec1, rec2)                           # same seed, same samples
    assert not np.any(rec1[:, -1].astype(int) & 16), out1               # no late command
    # the ball lifted off and moved: the run exercised the dynamics
    assert rec1[:, 1].max() > 0.5
    # the node only moves messages: the offline Rig with the same answers gives the same samples
    from maglev_model.params import default_params
    from maglev_sim.options import option_fields, options_from_dict
    from maglev_sim.reference import Command
    from maglev_sim.rig import Rig
    import yaml
    values = yaml.safe_load((config_dir / "sim.yaml").read_text())["/**"]["ros__parameters"]
    opts = options_from_dict({k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items()
                              if k in option_fields()}).replace(pwm_frequency_jitter=30.0)
    rig = Rig(default_params(), opts, seed=7)
    offline = []
    for k in range(N):
        s = rig.sample()
        offline.append([s.seq, s.current, *s.hall, *s.slider_position, *s.slider_velocity,
                        s.coil_voltage, *s.slider_command, s.flags])
        e, sv, en = answer(s.seq, s.current, s.hall[0])
        rig.step(Command(e, sv, en), 1e-3)
    np.testing.assert_array_equal(rec1, np.array(offline))
    # /clock runs with the samples, ground truth has the same seq
    clock1 = np.array(clock1)   # best-effort QoS: a tick may be dropped (the first too), never reordered
    assert clock1[0] <= 0.01 and np.all(np.diff(clock1) > 0) and clock1.max() >= (N - 1) * 1e-3
    np.testing.assert_allclose(clock1 * 1e3, np.round(clock1 * 1e3), atol=1e-6)
    assert truth1[5].seq == 5 and len(truth1[5].state) == 11


def test_missing_commands_are_held_counted_and_diagnosed(ros_process, repo_root, config_dir, namespace):
    # (a watchdog longer than the 30 periods looked at: the hold itself; the trip is below)
    sim = start_sim(ros_process, repo_root, config_dir, namespace, "command_timeout:=0.02",
                    "startup_timeout:=30.0", "diagnostics_period:=0.05", "command_watchdog_periods:=100")
    peer = Peer(namespace)
    try:
        assert peer.wait(lambda: peer.count() >= 200, 60), sim.output()
        peer.respond = False
        n0 = peer.count()
        assert peer.wait(lambda: peer.count() >= n0 + 30, 30), sim.output()   # a dead peer does not freeze it
        rec = peer.records()
        assert np.all(rec[n0 + 2:, -1].astype(int) & 16)                       # FLAG_LATE_COMMAND
        # the last command is held
        np.testing.assert_array_equal(rec[n0 + 2:, 10:13], np.tile(rec[n0 + 1, 10:13], (len(rec) - n0 - 2, 1)))
        assert peer.wait(lambda: peer.diagnostics and int(peer.diagnostics[-1]["missing_commands"]) >= 20, 10)
        d = peer.diagnostics[-1]
        assert d["mode"] == "lockstep"
        assert d["_level"] == b"\x01" and "late or missing commands since the last status" in d["_message"], d
        # WARN is about what changed: answered again, the status is OK, the totals stay
        missing = int(d["missing_commands"])
        peer.respond = True
        assert peer.wait(lambda: peer.diagnostics[-1]["_level"] == b"\x00", 10), peer.diagnostics[-1]
        d = peer.diagnostics[-1]
        assert d["_message"] == "running" and int(d["missing_commands"]) >= missing, d
    finally:
        peer.close()
    assert sim.stop() == 0, sim.output()


def test_services_and_parameters(ros_process, repo_root, config_dir, namespace):
    from maglev_msgs.srv import InjectDisturbance
    from std_srvs.srv import Trigger
    sim = start_sim(ros_process, repo_root, config_dir, namespace, "startup_timeout:=30.0",
                    "command_timeout:=2.0", "initial:=support")
    peer = Peer(namespace)
    try:
        assert peer.wait(lambda: peer.count() >= 50, 60), sim.output()
        req = InjectDisturbance.Request(kind=InjectDisturbance.Request.KIND_STEP, force=[0.0, 0.05, 0.0],
                                        start_time=-1.0, duration=0.0)
        assert peer.call(InjectDisturbance, "sim/inject_disturbance", req).accepted
        assert peer.wait(lambda: any(abs(t.disturbance_force[1] - 0.05) < 1e-12 for t in list(peer.truth)), 10)
        bad = InjectDisturbance.Request(kind=InjectDisturbance.Request.KIND_IMPULSE, force=[0.1, 0.0, 0.0],
                                        start_time=-1.0, duration=0.0)
        res = peer.call(InjectDisturbance, "sim/inject_disturbance", bad)
        assert not res.accepted and "duration" in res.reason
        # a start the rig has passed is refused with the present named (it would never act)
        past = InjectDisturbance.Request(kind=InjectDisturbance.Request.KIND_IMPULSE, force=[0.1, 0.0, 0.0],
                                         start_time=0.001, duration=0.01)
        res = peer.call(InjectDisturbance, "sim/inject_disturbance", past)
        assert not res.accepted and res.reason.startswith("start_time = 0.001: expected a finite value >= "), res
        assert float(res.reason.split(">= ")[1].split()[0]) >= 0.05   # >= 50 samples seen
        # parameters: rejected with a reason; sensor fault accepted and effective
        r = peer.set_parameter("internal_step", 0.0)
        assert not r.successful and "internal_step" in r.reason
        r = peer.set_parameter("coil_voltage_limits", [5.0, 1.0])
        assert not r.successful and "coil_voltage_limits" in r.reason
        r = peer.set_parameter("period", 0.002)
        assert not r.successful and "read-only" in r.reason
        r = peer.set_parameter("fault_h1", "open")
        assert r.successful
        n0 = peer.count()
        assert peer.wait(lambda: peer.count() >= n0 + 20, 10)
        assert np.all(np.abs(peer.records()[n0 + 2:, 2]) < 0.02)
        # reset: seq restarts at 0, time keeps running
        res = peer.call(Trigger, "sim/reset", Trigger.Request())
        assert res.success, res.message
        assert peer.wait(lambda: any(m.seq == 0 for _, m in list(peer.samples)[n0:]), 10)
        clock = list(peer.clock)
        assert np.all(np.diff(clock) > 0)
    finally:
        peer.close()
    assert sim.stop() == 0, sim.output()


def test_realtime_paces_on_the_wall_clock(ros_process, repo_root, config_dir, namespace):
    # 4 ms period: the pacing, not the machine's load, sets the rate (a shared CI box cannot
    # always serve a 1 kHz Python loop; overruns are counted, see the diagnostics)
    sim = start_sim(ros_process, repo_root, config_dir, namespace, "mode:=realtime",
                    "period:=0.004", "diagnostics_period:=0.2")
    peer = Peer(namespace)
    try:
        assert peer.wait(lambda: peer.count() >= 750, 60), sim.output()
        with peer.lock:
            times = np.array([t for t, _ in peer.samples])
            seqs = np.array([m.seq for _, m in peer.samples])
            stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                               for _, m in peer.samples])
        i0 = len(times) // 3
        # paced, never ahead of the wall clock: at most 250 ticks per wall second (a loaded
        # host may give fewer, skipping passed deadlines, so no lower bound: no timing assert)
        rate = (seqs[-1] - seqs[i0]) / (times[-1] - times[i0])
        assert rate <= 250.0 * 1.05
        # the wall-clock stamps of the ticks: at least a period apart at the median (a tick
        # late by load is later still, never earlier)
        assert np.median(np.diff(stamps[i0:])) >= 0.004 * 0.95
        assert peer.wait(lambda: peer.diagnostics and peer.diagnostics[-1]["mode"] == "realtime", 10)
        d = peer.diagnostics[-1]
        assert "missing_commands" in d and "late_commands" in d and "overruns" in d
        # the answers' latency and the ticking thread's wake-up, as histograms (no value is
        # asserted: the machine is shared); every tick is a wake-up, every answer a latency
        wake = [float(d[k]) for k in ("wake_p50_us", "wake_p99_us", "wake_max_us")]
        lat = [float(d[k]) for k in ("latency_p50_us", "latency_p99_us", "latency_max_us")]
        assert wake == sorted(wake) and lat == sorted(lat) and min(wake + lat) > 0.0
        assert float(d["wake_samples"]) >= float(d["latency_samples"]) > 0
        # a tick's whole work: one per tick, counted once its work is done (the status itself
        # is published after that)
        work = [float(d[k]) for k in ("work_p50_us", "work_p99_us", "work_max_us")]
        assert work == sorted(work) and work[0] > 0.0
        assert float(d["work_samples"]) == float(d["wake_samples"])
        # ground truth for every sample, stamped as its sample
        with peer.lock:
            truth = {m.seq: m for m in peer.truth}
            samples = {m.seq: m for _, m in peer.samples}
        common = sorted(set(truth) & set(samples))
        assert len(common) > 0.9 * len(samples)
        assert all(truth[q].header.stamp == samples[q].header.stamp for q in common)
        # a measurement window: the histograms start afresh, the counters stay
        import re

        from std_srvs.srv import Trigger
        d = peer.diagnostics[-1]                 # built before the reset is asked for
        n_before = float(d["wake_samples"])
        res = peer.call(Trigger, "sim/reset_statistics", Trigger.Request())
        assert res.success and "reset" in res.message, res.message
        # a status of a later seq than the answer names was built after the reset
        seq_reset = int(re.search(r"at seq (\d+)", res.message).group(1))
        assert seq_reset >= int(d["seq"])
        assert peer.wait(lambda: int(peer.diagnostics[-1]["seq"]) > seq_reset + 10, 10)
        d2 = peer.diagnostics[-1]
        # counted since the reset, not since the start (n_before ticks already at d)
        ticks = int(d2["seq"]) - seq_reset
        assert float(d2["wake_samples"]) <= ticks + 1 < n_before + int(d2["seq"]) - int(d["seq"])
        assert float(d2["work_samples"]) == float(d2["wake_samples"])
    finally:
        peer.close()
    t0 = time.monotonic()
    os.killpg(sim.pgid, signal.SIGTERM)
    assert sim.popen.wait(timeout=10) == 0, sim.output()
    assert time.monotonic() - t0 < 5.0


def test_realtime_status_of_an_overloaded_sim_still_goes_out(
        ros_process, repo_root, config_dir, namespace):
    # 10 kHz: a period (100 µs) leaves no slack after the work; the due status goes out
    # after the period's work all the same (an overloaded sim must report)
    sim = start_sim(ros_process, repo_root, config_dir, namespace, "mode:=realtime",
                    "period:=0.0001", "diagnostics_period:=0.05")
    peer = Peer(namespace)
    try:
        assert peer.wait(lambda: len(peer.diagnostics) >= 3, 30), sim.output()
        d = peer.diagnostics[-1]
        assert d["mode"] == "realtime" and int(d["seq"]) > 0, d
    finally:
        peer.close()
    os.killpg(sim.pgid, signal.SIGTERM)
    assert sim.popen.wait(timeout=10) == 0, sim.output()


def test_help_and_bad_start_parameters(ros_process, repo_root, config_dir, namespace):
    import subprocess
    out = subprocess.run([str(exe(repo_root)), "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "support_x" in out.stdout and "fault_h1" in out.stdout
    sim = ros_process([exe(repo_root), "--ros-args", "--params-file", config_dir / "sim.yaml",
                       "-r", f"__ns:=/{namespace}", "-p", "support_x:=-0.5"])
    assert sim.popen.wait(timeout=60) == 1
    assert "support_x" in sim.output()


# --- command watchdog and link-fault injection (maglev_sim.command_link in the node) -----------

FLAG_LINK_LOSS, FLAG_LATE_COMMAND = 8, 16


class ParameterRejected(Exception):
    """The sim node refused a parameter update; the message is its reason."""


def set_or_raise(peer, name, value):
    r = peer.set_parameter(name, value)
    if not r.successful:
        raise ParameterRejected(r.reason)


def test_injected_sample_loss_and_late_commands_equal_the_pure_link(ros_process, repo_root,
                                                                    config_dir, namespace):
    """Lockstep with 20 % lost samples and 20 % late commands: the node publishes exactly
    what the offline Rig + CommandLink give for the same seed and answers (gaps, held
    commands, late flags)."""
    n = 600
    sim = start_sim(ros_process, repo_root, config_dir, namespace, "seed:=7", "command_timeout:=5.0",
                    "startup_timeout:=30.0", "sample_loss_fraction:=0.2", "late_command_fraction:=0.2")
    peer = Peer(namespace)
    try:
        assert peer.wait(lambda: peer.count() and peer.samples[-1][1].seq >= n, 120), sim.output()
        rec = peer.records()
    finally:
        peer.close()
        assert sim.stop() == 0, sim.output()
    rec = rec[rec[:, 0] <= n]
    from maglev_model.params import default_params
    from maglev_sim.command_link import CommandLink, LinkConfig
    from maglev_sim.options import option_fields, options_from_dict
    from maglev_sim.reference import Command
    from maglev_sim.rig import Rig
    import yaml
    values = yaml.safe_load((config_dir / "sim.yaml").read_text())["/**"]["ros__parameters"]
    opts = options_from_dict({k: (tuple(v) if isinstance(v, list) else v) for k, v in values.items()
                              if k in option_fields()})
    rig = Rig(default_params(), opts, seed=7)
    link = CommandLink(LinkConfig(sample_loss_fraction=0.2, late_command_fraction=0.2), 7)
    offline, published, flags = [], True, 0
    for _ in range(n + 1):
        s = rig.sample()
        c = None
        if published:
            offline.append([s.seq, s.current, *s.hall, *s.slider_position, *s.slider_velocity,
                            s.coil_voltage, *s.slider_command, s.flags | flags])
            e, sv, en = answer(s.seq, s.current, s.hall[0])
            c = Command(e, sv, en)
        st = link.step(c, 1e-3)
        rig.step(st.command, 1e-3)
        published, flags = st.publish, st.flags
    offline = np.array(offline)
    np.testing.assert_array_equal(rec, offline)
    lost = n + 1 - len(rec)
    assert abs(lost - 0.2 * (n + 1)) < 5 * np.sqrt(n * 0.16)                  # ~20 % not published
    late = (rec[:, -1].astype(int) & FLAG_LATE_COMMAND) > 0
    assert 0.25 < late.mean() < 0.55     # after a lost sample (20 %) or a late command (20 % of the rest)
    assert link.counters.trips == 0


def test_watchdog_safe_output_latched_until_reenable(ros_process, repo_root, config_dir, namespace):
    """The peer stops answering: N = 20 periods hold the last command, then 0 V, power stage
    off, FLAG_LINK_LOSS, /diagnostics ERROR; the coil current decays and the ball ends on the
    support. Answers again: still the safe output (no automatic recovery, as the board);
    sim/reenable: the next answer is applied. Bad watchdog/injection values are refused."""
    from std_srvs.srv import Trigger
    nwd = 20
    # lockstep: a wall-clock stall of the peer longer than N * command_timeout is N missed
    # periods too; 0.1 s per period while the peer answers keeps a loaded machine from tripping
    sim = start_sim(ros_process, repo_root, config_dir, namespace, "command_timeout:=0.1",
                    "startup_timeout:=30.0", f"command_watchdog_periods:={nwd}",
                    "diagnostics_period:=0.05")
    peer = Peer(namespace)
    try:
        assert peer.wait(lambda: peer.count() >= 300, 60), sim.output()
        r = peer.call(Trigger, "sim/reenable", Trigger.Request())
        assert not r.success and "not tripped" in r.message, r.message
        peer.respond = False
        set_or_raise(peer, "command_timeout", 0.005)       # the dead peer's periods pass quickly
        n0 = peer.count()
        assert peer.wait(lambda: peer.count() >= n0 + nwd + 300, 60), sim.output()
        rec, en = peer.records(), peer.enabled()
        seq, flags = rec[:, 0].astype(int), rec[:, -1].astype(int)
        at = {q: i for i, q in enumerate(seq)}
        t = int(np.argmax(flags & FLAG_LINK_LOSS))
        trip = seq[t]
        assert t > n0 and not np.any(flags[:t] & FLAG_LINK_LOSS)
        # exactly N held periods: late-flagged, the last fresh command repeated
        window = [at[q] for q in range(trip - nwd - 1, trip)]              # KeyError: sample lost
        fresh, held = window[0], window[1:]
        assert not flags[fresh] & FLAG_LATE_COMMAND and np.all(flags[held] & FLAG_LATE_COMMAND)
        np.testing.assert_array_equal(rec[held, 10:13], np.tile(rec[fresh, 10:13], (nwd, 1)))
        assert np.all(en[window])
        # from the trip on: the safe output
        assert np.all(flags[t:] & FLAG_LINK_LOSS) and not np.any(en[t:])
        assert np.all(rec[t:, 10:13] == 0.0)
        # physics: the coil current decays (L/R) and the ball rests on the support
        assert rec[t, 1] > 0.3 and np.all(np.abs(rec[seq >= trip + 250, 1]) < 0.02)
        with peer.lock:
            truth = list(peer.truth)
        after = [g for g in truth if g.seq >= trip + 250]
        assert after and after[-1].on_support and not after[-1].pole_contact
        assert abs(after[-1].state[6]) < 1e-3 and abs(after[-1].state[0] - 1.5e-3) < 1e-6
        assert peer.wait(lambda: peer.diagnostics and peer.diagnostics[-1]["watchdog_state"] == "tripped", 10)
        d = peer.diagnostics[-1]
        assert d["_level"] == b"\x02" and "command watchdog tripped" in d["_message"]
        assert int(d["watchdog_trips"]) == 1 and d["command_watchdog_periods"] == str(nwd)
        # answers again: still tripped
        set_or_raise(peer, "command_timeout", 0.1)
        peer.respond = True
        n1 = peer.count()
        assert peer.wait(lambda: peer.count() >= n1 + 50, 30), sim.output()
        rec = peer.records()
        assert np.all(rec[n1 + 1:, -1].astype(int) & FLAG_LINK_LOSS) and np.all(rec[n1 + 1:, 10] == 0.0)
        # explicit re-enable: the next answer is applied again
        r = peer.call(Trigger, "sim/reenable", Trigger.Request())
        assert r.success, r.message
        n2 = peer.count()
        assert peer.wait(lambda: peer.count() >= n2 + 50, 30), sim.output()
        rec, en = peer.records(), peer.enabled()
        flags = rec[:, -1].astype(int)
        back = n2 + int(np.argmin(flags[n2:] & FLAG_LINK_LOSS))
        assert back < n2 + 5 and np.all(en[back:]) and not np.any(flags[back:] & FLAG_LINK_LOSS)
        for k in range(back + 1, len(rec)):     # each sample applies the answer to the previous one
            if not flags[k] & FLAG_LATE_COMMAND and rec[k - 1, 0] == rec[k, 0] - 1:
                assert rec[k, 10] == pytest.approx(answer(rec[k - 1, 0], rec[k - 1, 1], rec[k - 1, 2])[0],
                                                   abs=1e-12)
        assert peer.wait(lambda: peer.diagnostics[-1]["watchdog_state"] == "run", 10)
        assert int(peer.diagnostics[-1]["watchdog_reenables"]) == 1
        # bad values: refused with the reason (rclpy checks the declared range first, then the
        # node's own rule; the type by rclpy)
        rng = r"^Parameter {} out of range\.? Min: {}, Max: {}, value: {}$"
        with pytest.raises(ParameterRejected, match=rng.format("sample_loss_fraction", r"0\.0", r"1\.0", r"1\.5")):
            set_or_raise(peer, "sample_loss_fraction", 1.5)
        with pytest.raises(ParameterRejected, match=rng.format("late_command_fraction", r"0\.0", r"1\.0", r"-0\.1")):
            set_or_raise(peer, "late_command_fraction", -0.1)
        with pytest.raises(ParameterRejected, match=rng.format("command_watchdog_periods", "1", "1000000", "0")):
            set_or_raise(peer, "command_watchdog_periods", 0)
        with pytest.raises(ParameterRejected, match=r"sample_loss_fraction.*nan"):
            set_or_raise(peer, "sample_loss_fraction", float("nan"))
        with pytest.raises(ParameterRejected, match=r"(?i)type"):
            set_or_raise(peer, "late_command_fraction", "often")
        # a good value takes effect at run time: samples go missing
        set_or_raise(peer, "sample_loss_fraction", 0.5)
        n3 = peer.count()
        assert peer.wait(lambda: peer.count() >= n3 + 100, 30), sim.output()
        seqs = peer.records()[n3:, 0]
        assert 0.3 < 1.0 - len(seqs) / (seqs[-1] - seqs[0] + 1) < 0.7
        assert peer.wait(lambda: int(peer.diagnostics[-1]["lost_samples"]) > 0, 10)
        assert "fault injection: sample loss 50 %" in peer.diagnostics[-1]["_message"]
    finally:
        peer.close()
    assert sim.stop() == 0, sim.output()
    assert "command watchdog tripped" in sim.output()


def test_bad_injection_parameter_at_start_is_refused(ros_process, repo_root, config_dir, namespace):
    sim = ros_process([exe(repo_root), "--ros-args", "--params-file", config_dir / "sim.yaml",
                       "-r", f"__ns:=/{namespace}", "-p", "sample_loss_fraction:=2.0"])
    assert sim.popen.wait(timeout=60) == 1
    assert re.search(r"^error: .*Parameter sample_loss_fraction out of range Min: 0\.0, Max: 1\.0, value: 2\.0",
                     sim.output(), re.M), sim.output()
