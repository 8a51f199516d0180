"""A light observer node of a running rig, for the benchmarks, the soak and the fault cases.

Unlike :class:`maglev_bringup.graph.RigClient` it keeps no per-sample Python
objects: per ``actuator_command`` it stores the seq and the latency (arrival
on this host's ``CLOCK_REALTIME`` minus the header stamp, which is the stamp
of the answered sample: in real time the sim's wall-clock tick), in
preallocated numpy arrays. Optional subscriptions: ``ground_truth`` (x,
pole contact, support, seq), ``state_estimate`` (estimate - truth drift),
``controller_status`` (mode), ``/diagnostics`` (latest key/values by status name).
"""

from __future__ import annotations

import math
import os
import threading
import time
from typing import Any, Sequence

import numpy as np
from maglev_ros.stamps import stamp_seconds

_COUNT = 0


class _Ring:
    """Preallocated growing float array of fixed width."""

    def __init__(self, width: int, capacity: int = 1 << 16):
        self.data = np.zeros((capacity, width))
        self.n = 0

    def append(self, *values: float) -> None:
        if self.n == self.data.shape[0]:
            self.data = np.concatenate([self.data, np.zeros_like(self.data)])
        self.data[self.n, :len(values)] = values
        self.n += 1

    def array(self) -> np.ndarray:
        return self.data[:self.n]

    def clear(self) -> None:
        self.n = 0


class Probe:
    """See the module docstring. ``close()`` tears it down (idempotent)."""

    def __init__(self, namespace: str = "", use_sim_time: bool = False, commands: bool = True,
                 truth: bool = False, estimates: bool = False, status: bool = True,
                 diagnostics: bool = True, rt_priority: int = 0):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from maglev_msgs.msg import ActuatorCommand, ControllerStatus, GroundTruth, StateEstimate
        from maglev_msgs.srv import InjectDisturbance, SetMode
        from maglev_ros.qos import CONTROL, STATUS
        from std_srvs.srv import Trigger
        from rcl_interfaces.srv import GetParameters, SetParameters

        global _COUNT
        _COUNT += 1
        self._rclpy = rclpy
        self.rt_priority = int(rt_priority)
        self.namespace = namespace.strip("/")
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        ns = "/" + self.namespace if self.namespace else "/"
        args = ["--ros-args", "-r", f"/clock:=/{self.namespace}/clock"] if self.namespace else None
        self.node = rclpy.create_node(
            f"bench_probe_{os.getpid()}_{_COUNT}", namespace=ns, context=self.context, cli_args=args,
            parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, bool(use_sim_time))])
        self.lock = threading.Lock()
        self.cmd = _Ring(4)     # seq, latency s, enable, coil_voltage
        self.gt = _Ring(8)      # seq, t, x, y, z, pole_contact, on_support, i
        self.est = _Ring(5)     # seq, x, y, z, valid
        self.last_status = None
        self.modes: list[tuple[float, int]] = []
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.diag_messages: dict[str, tuple[int, str]] = {}
        self.diag_history: dict[str, list[tuple[float, dict[str, str]]]] = {}
        self.record = True
        if commands:
            self.node.create_subscription(ActuatorCommand, "actuator_command", self._on_cmd, CONTROL)
        if truth:
            self.node.create_subscription(GroundTruth, "ground_truth", self._on_truth, STATUS)
        if estimates:
            self.node.create_subscription(StateEstimate, "state_estimate", self._on_est, CONTROL)
        if status:
            self.node.create_subscription(ControllerStatus, "controller_status", self._on_status, STATUS)
        if diagnostics:
            from diagnostic_msgs.msg import DiagnosticArray
            self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, STATUS)
        self.types = {"SetMode": SetMode, "InjectDisturbance": InjectDisturbance,
                      "SetParameters": SetParameters, "Trigger": Trigger}
        self.clients = {
            "set_mode": self.node.create_client(SetMode, "controller/set_mode"),
            "inject_disturbance": self.node.create_client(InjectDisturbance, "sim/inject_disturbance"),
            "sim_set_parameters": self.node.create_client(SetParameters, "sim/set_parameters"),
            "estimator_set_parameters": self.node.create_client(SetParameters, "estimator/set_parameters"),
            "controller_set_parameters": self.node.create_client(SetParameters, "controller/set_parameters"),
            "sim_get_parameters": self.node.create_client(GetParameters, "sim/get_parameters"),
            "sim_reset_statistics": self.node.create_client(Trigger, "sim/reset_statistics"),
        }
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="bench-probe", daemon=True)
        self._thread.start()
        self._closed = False

    # -- spinning --------------------------------------------------------------------
    def _spin(self) -> None:
        # executor.spin() in this thread; close() shuts the executor down (wakes the wait set)
        if self.rt_priority > 0:
            # measure at the graph's priority, or the probe's own wake-up delay is measured
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            except OSError:
                pass
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - at shutdown
            pass

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        try:
            self.executor.shutdown(timeout_sec=2.0)
        except Exception:  # noqa: BLE001
            pass
        self._thread.join(3.0)
        try:
            self.node.destroy_node()
        except Exception:  # noqa: BLE001
            pass
        self._rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- callbacks ---------------------------------------------------------------------
    def _on_cmd(self, msg) -> None:
        now = time.time_ns()
        if not self.record:
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self.lock:
            self.cmd.append(msg.seq, (now - stamp) * 1e-9, msg.enable, msg.coil_voltage)

    def _on_truth(self, msg) -> None:
        s = msg.state
        t = stamp_seconds(msg.header.stamp)
        with self.lock:
            self.gt.append(msg.seq, t, s[0], s[2], s[4], msg.pole_contact, msg.on_support, s[6])

    def _on_est(self, msg) -> None:
        s = msg.state
        with self.lock:
            self.est.append(msg.seq, s[0], s[2], s[4], msg.valid)

    def _on_status(self, msg) -> None:
        self.last_status = msg
        if not self.modes or self.modes[-1][1] != msg.mode:
            self.modes.append((time.monotonic(), int(msg.mode)))

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            values = {kv.key: kv.value for kv in st.values}
            self.diagnostics[st.name] = values
            self.diag_messages[st.name] = (int(level), st.message)
            hist = self.diag_history.setdefault(st.name, [])
            hist.append((time.monotonic(), values))
            if len(hist) > 4096:
                del hist[:2048]

    # -- queries ------------------------------------------------------------------------
    def mode(self) -> int | None:
        return None if self.last_status is None else int(self.last_status.mode)

    def wait_for(self, predicate, timeout: float, poll: float = 0.02) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(poll)
        return bool(predicate())

    def wait_for_services(self, names: Sequence[str], timeout: float) -> list[str]:
        deadline = time.monotonic() + timeout
        missing = list(names)
        while missing and time.monotonic() < deadline:
            missing = [n for n in missing if not self.clients[n].service_is_ready()]
            if missing:
                time.sleep(0.05)
        return missing

    def call(self, name: str, request, timeout: float = 10.0):
        client = self.clients[name]
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            return None
        return future.result()

    def set_mode(self, request: str, law: str = "", timeout: float = 10.0):
        SetMode = self.types["SetMode"]
        codes = {"levitate": SetMode.Request.REQUEST_LEVITATE, "land": SetMode.Request.REQUEST_LAND,
                 "estop": SetMode.Request.REQUEST_ESTOP, "reset": SetMode.Request.REQUEST_RESET}
        return self.call("set_mode", SetMode.Request(request=codes[request], levitation_law=law), timeout)

    def trigger(self, name: str, timeout: float = 10.0):
        """Call one std_srvs/Trigger client; returns (success, message) or None on time-out."""
        res = self.call(name, self.types["Trigger"].Request(), timeout)
        return None if res is None else (bool(res.success), str(res.message))

    def set_sim_parameter(self, name: str, value: Any, timeout: float = 10.0):
        """Set one parameter of the ``sim`` node; returns (successful, reason) or None on time-out."""
        return self.set_parameter("sim", name, value, timeout)

    def set_parameter(self, node: str, name: str, value: Any, timeout: float = 10.0):
        """Set one parameter of ``node`` (``sim``, ``estimator``, ``controller``); returns
        (successful, reason) or None on time-out."""
        from rclpy.parameter import Parameter

        req = self.types["SetParameters"].Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        res = self.call(f"{node}_set_parameters", req, timeout)
        if res is None:
            return None
        r = res.results[0]
        return bool(r.successful), str(r.reason)

    def commands(self) -> np.ndarray:
        with self.lock:
            return self.cmd.array().copy()

    def truth(self) -> np.ndarray:
        with self.lock:
            return self.gt.array().copy()

    def estimates(self) -> np.ndarray:
        with self.lock:
            return self.est.array().copy()

    def clear(self) -> None:
        with self.lock:
            self.cmd.clear()
            self.gt.clear()
            self.est.clear()

    def diag(self, name_part: str) -> dict[str, str]:
        for name, values in self.diagnostics.items():
            if name_part in name:
                return values
        return {}

    def diag_series(self, name_part: str) -> list[tuple[float, dict[str, str]]]:
        for name, hist in self.diag_history.items():
            if name_part in name:
                return list(hist)
        return []

    def last_gt_seq(self) -> int:
        with self.lock:
            return int(self.gt.data[self.gt.n - 1, 0]) if self.gt.n else -1

    def last_cmd_seq(self) -> int:
        with self.lock:
            return int(self.cmd.data[self.cmd.n - 1, 0]) if self.cmd.n else -1


def latency_stats(cmds: np.ndarray, period: float) -> dict:
    """Latency (ms) statistics of probe command rows ``[seq, latency, ...]``."""
    if cmds.size == 0:
        return {"commands": 0}
    lat = cmds[:, 1] * 1e3
    return {
        "commands": int(len(lat)),
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p90_ms": float(np.percentile(lat, 90)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
        "latency_max_ms": float(lat.max()),
        "arrived_within_period": float(np.mean(lat < period * 1e3)),
    }


def is_finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False
