"""driver + board_emulator as real processes over UDP (needs ./maglev test).

The test itself plays the controller: it answers every raw_sample on
actuator_command with 2 V (too little to lift the ball off its support, so
nothing moves), stops answering to trigger the board's time-out, and calls
driver/reenable.
"""
import socket
import threading
import time

import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

COIL = 2.0


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def exe(repo_root, pkg, name):
    path = repo_root / "install" / pkg / "lib" / pkg / name
    assert path.exists(), f"{path} not installed"
    return path


class Controller:
    """Minimal in-process graph peer: answers samples, watches diagnostics."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from maglev_msgs.msg import ActuatorCommand, RawSample
        from rclpy.executors import SingleThreadedExecutor
        from std_srvs.srv import Trigger

        from maglev_ros.qos import CONTROL, STATUS
        self.rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("test_driver_peer", context=self.context)
        self.ActuatorCommand = ActuatorCommand
        self.pub = self.node.create_publisher(ActuatorCommand, "actuator_command", CONTROL)
        self.node.create_subscription(RawSample, "raw_sample", self._on_sample, CONTROL)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, STATUS)
        self.reenable = self.node.create_client(Trigger, "driver/reenable")
        self.Trigger = Trigger
        self.answer = True
        self.samples = []
        self.diagnostics = []
        self.lock = threading.Lock()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.running = True
        self.thread.start()

    def _spin(self):
        while self.running and self.context.ok():
            self.executor.spin_once(timeout_sec=0.01)

    def _on_sample(self, msg):
        with self.lock:
            self.samples.append((time.monotonic(), msg))
        if self.answer:
            cmd = self.ActuatorCommand()
            cmd.header = msg.header
            cmd.seq = msg.seq
            cmd.coil_voltage = COIL
            cmd.slider_velocity = [0.0, 0.0]
            cmd.enable = True
            self.pub.publish(cmd)

    def _on_diag(self, msg):
        for st in msg.status:
            if "board link" in st.name:
                with self.lock:
                    self.diagnostics.append((time.monotonic(), st))

    def since(self, t):
        with self.lock:
            return [m for tm, m in self.samples if tm >= t]

    def wait(self, predicate, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.02)
        return False

    def call_reenable(self, timeout=5.0):
        assert self.reenable.wait_for_service(timeout_sec=timeout)
        fut = self.reenable.call_async(self.Trigger.Request())
        assert self.wait(fut.done, timeout)
        return fut.result()

    def close(self):
        self.running = False
        self.thread.join(timeout=2)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


@pytest.fixture
def rig(ros_process, repo_root, config_dir):
    board_port, driver_port = free_udp_port(), free_udp_port()
    board = ros_process([exe(repo_root, "maglev_sim", "board_emulator"), "--config", config_dir / "board.yaml",
                         "--port", board_port, "--driver-port", driver_port, "--initial", "support",
                         # 0.5 s: a stall of this Python peer on a loaded machine does not trip it
                         "--command-timeout", "0.5"])
    assert board.wait_for_output("board_emulator: listening", timeout=30), board.output()
    driver = ros_process([exe(repo_root, "maglev_driver", "driver"), "--ros-args",
                          "--params-file", config_dir / "driver.yaml",
                          "-p", f"bind_port:={driver_port}", "-p", f"board_port:={board_port}"])
    assert driver.wait_for_output("driver: listening", timeout=30), driver.output()
    peer = Controller()
    yield board, driver, peer
    peer.close()


def test_driver_help_lists_parameters(repo_root):
    import subprocess
    out = subprocess.run([str(exe(repo_root, "maglev_driver", "driver")), "--help"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "limits.coil_voltage_max" in out.stdout and "board_address" in out.stdout
    assert "reenable" in out.stdout


def test_driver_and_emulator_processes_time_out_and_reenable(rig):
    board, driver, peer = rig
    # 1. the loop runs: samples in order, the applied 2 V reported back (counts, not a rate)
    assert peer.wait(lambda: len(peer.samples) > 300, 30), driver.output() + board.output()
    t = time.monotonic()
    assert peer.wait(lambda: len(peer.since(t)) > 300, 30)
    recent = peer.since(t)
    seqs = [m.seq for m in recent]
    assert seqs == sorted(seqs)
    last = recent[-1]
    assert last.enabled and abs(last.coil_voltage - COIL) < 1e-3 and last.period == pytest.approx(1e-3)
    assert not last.flags & 8
    # 2. stop answering: the board trips (after its command time-out); the driver reports it
    peer.answer = False
    t_stop = time.monotonic()
    assert peer.wait(lambda: any(m.flags & 8 for m in peer.since(t_stop)), 30)
    tripped = [m for m in peer.since(t_stop) if m.flags & 8]
    assert not tripped[-1].enabled and tripped[-1].coil_voltage == 0.0
    assert peer.wait(lambda: any(st.level == b"\x02" and "time-out" in st.message
                                 for tm, st in peer.diagnostics if tm > t_stop), 30)
    # 3. answers alone do not bring it back
    peer.answer = True
    t_back = time.monotonic()
    assert peer.wait(lambda: len(peer.since(t_back)) > 100, 30)
    back = peer.since(t_back)
    assert all(not m.enabled and m.flags & 8 for m in back)
    # 4. the explicit re-enable does
    res = peer.call_reenable()
    assert res.success
    t_re = time.monotonic()
    assert peer.wait(lambda: any(m.enabled for m in peer.since(t_re)), 30)
    time.sleep(0.2)
    after = [m for m in peer.since(t_re) if m.enabled]
    assert after and abs(after[-1].coil_voltage - COIL) < 1e-3 and not after[-1].flags & 8
    # 5. clean shutdown on SIGINT: socket closed, exit 0
    assert driver.stop() == 0, driver.output()
    assert "socket closed" in driver.output()
    assert board.stop() == 0, board.output()


def test_driver_rejects_bad_parameter_updates(rig):
    _board, _driver, peer = rig
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = peer.node.create_client(SetParameters, "driver/set_parameters")
    assert client.wait_for_service(timeout_sec=10)

    def set_(name, value):
        req = SetParameters.Request()
        req.parameters = [Parameter(name, value=value).to_parameter_msg()]
        fut = client.call_async(req)
        assert peer.wait(fut.done, 5)
        return fut.result().results[0]

    r = set_("limits.coil_voltage_min", 20.0)
    assert not r.successful and "limits.coil_voltage_min" in r.reason and "expected" in r.reason
    r = set_("bind_port", 50000)
    assert not r.successful and "read-only" in r.reason
    r = set_("calibration.current_gain", 5.0)
    assert not r.successful and "calibration.current_gain" in r.reason
    r = set_("calibration.current_offset", 0.01)
    assert r.successful


def _driver_board_out(rig):
    board, driver, _ = rig
    return driver.output()[-3000:] + "\n----\n" + board.output()[-3000:]
