"""ROS node ``driver``: the I/O board's UDP link <-> ``raw_sample`` / ``actuator_command``.

A thin shell around :class:`maglev_driver.core.DriverCore`: one UDP socket
bound to ``bind_address:bind_port`` (datagrams from anything but
``board_address:board_port`` are dropped), a receive thread that turns board
samples into ``raw_sample`` (maglev_msgs/RawSample, SI), a subscription that
turns ``actuator_command`` into command datagrams, ``/diagnostics``, and the
service ``~/reenable`` (std_srvs/Trigger), the explicit re-enable after a
board command time-out.  SIGINT/SIGTERM set a flag; the node then stops its
thread, closes the socket and exits (maglev_ros.run.spin_node).

The link is :class:`maglev_driver.hardware.BoardLink` (socket + core). Each
receive gives the newest accepted sample only: older ones that waited in the
socket are counted and dropped undecoded (``samples_superseded`` in
``/diagnostics``), never queued. Built with
``on_sample`` (a control loop in this process: the board link as its
hardware), each sample goes to ``on_sample(sample, stamp_ns)`` in the receive
thread before it goes out on ``raw_sample``, and the answer is sent by
:meth:`DriverNode.send_command` (from that same thread: the datagram leaves
without a thread hand-off) instead of the ``actuator_command`` subscription.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Any, Dict

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_srvs.srv import Trigger

from maglev_msgs.msg import ActuatorCommand, RawSample
from maglev_ros import deferred_log
from maglev_ros.messages import fill_raw_sample
from maglev_ros.params import declare_parameters
from maglev_ros.qos import CONTROL, CONTROL_PUB, STATUS
from maglev_ros.run import print_help, spin_node, wants_help
from maglev_ros.slack_gc import SlackCollector

from .config import PARAMETERS, build_config
from .core import ERR, INFO, WARNING, SampleSI
from .hardware import BoardLink

#: the core's log levels as maglev_ros.deferred_log's
_LOG_LEVELS = {ERR: deferred_log.ERROR, WARNING: deferred_log.WARNING, INFO: deferred_log.INFO}

SUMMARY = """driver: the rig's I/O board over UDP (docs/board_protocol.md).
Publishes board samples in SI on raw_sample, sends actuator_command to the board
as DAC codes, supervises the link (gaps, late/stale samples, link loss, board
command time-out) on /diagnostics. After a board time-out the coil stays at its
safe output until `ros2 service call driver/reenable std_srvs/srv/Trigger`."""

TOPICS = ("pub raw_sample (maglev_msgs/RawSample)", "sub actuator_command (maglev_msgs/ActuatorCommand)",
          "pub /diagnostics (diagnostic_msgs/DiagnosticArray)", "srv ~/reenable (std_srvs/Trigger)")

_POLL = 0.002   # s, receive-thread wake-up for link supervision


class DriverNode(Node):
    """The ``driver`` node (see the module docstring).

    Parameters
    ----------
    on_sample : callable or None
        ``on_sample(sample, stamp_ns)``: each accepted sample
        (:class:`~maglev_driver.core.SampleSI`) and its stamp (ns, system clock),
        in the receive thread; its answer goes by :meth:`send_command`. None
        (default): samples go out on ``raw_sample``, answers come on
        ``actuator_command``.
    **kwargs
        rclpy ``Node`` options (``cli_args`` for node-local arguments).
    """

    def __init__(self, on_sample=None, **kwargs):
        super().__init__("driver", **kwargs)
        self._on_sample = on_sample
        self._values: Dict[str, Any] = declare_parameters(self, PARAMETERS)
        self.cfg = build_config(self._values)          # ParameterError (a ValueError) -> no start
        self.add_on_set_parameters_callback(self._check_update)
        self.add_post_set_parameters_callback(self._apply_update)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.link = BoardLink(self.cfg, start_time=time.monotonic())   # ValueError: no bind
        self.core = self.link.core
        self.sock = self.link.sock
        self.pub = self.create_publisher(RawSample, "raw_sample", CONTROL_PUB)
        self._sample_out = RawSample()
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATUS)
        if on_sample is None:
            self.create_subscription(ActuatorCommand, "actuator_command", self._on_command, CONTROL)
        self.create_service(Trigger, "~/reenable", self._on_reenable)
        self.create_timer(self.cfg.diagnostics_period, self._publish_diagnostics)
        self._gc = SlackCollector()
        #: the receive thread's log lines (:mod:`maglev_ros.deferred_log`)
        self._log = deferred_log.DeferredLog(self.get_logger(), name="driver-log")
        self._thread = threading.Thread(target=self._rx_loop, name="driver-rx", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"driver: listening on {self.cfg.bind_address}:{self.cfg.bind_port}, board at "
            f"{self.cfg.board_address}:{self.cfg.board_port}, period {self.cfg.period * 1e3:g} ms")

    # -- parameters ---------------------------------------------------------------
    def _candidate(self, params) -> Dict[str, Any]:
        values = dict(self._values)
        for p in params:
            v = p.value
            values[p.name] = v.tolist() if hasattr(v, "tolist") else v
        return values

    def _check_update(self, params) -> SetParametersResult:
        """Cross-parameter rules (e.g. limits.coil_voltage_min < max), with a reason."""
        try:
            build_config(self._candidate(params), self.cfg.scales)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_update(self, params) -> None:
        self._values = self._candidate(params)
        cfg = build_config(self._values, self.cfg.scales)    # plant_file is read-only
        with self._lock:
            self.cfg = cfg
            self.core.reconfigure(cfg)
        self.get_logger().info("driver: parameters updated: " + ", ".join(p.name for p in params))

    # -- receive path -------------------------------------------------------------
    def _rx_loop(self) -> None:
        failures = 0
        self._gc.start()                  # the cyclic collector in the slack, not amid a cycle
        try:
            while not self._stop.is_set():
                try:
                    self._rx_once()
                except Exception as exc:  # noqa: BLE001 - the link must outlive a bug in one datagram
                    if self._stop.is_set():
                        break
                    failures += 1
                    if failures == 1 or failures % 1000 == 0:
                        self._log.error(f"driver: receive loop error ({failures} so far): {exc!r}")
        finally:
            self._gc.stop()

    def _collect_in_slack(self) -> None:
        """Run the collector's due generation if the next sample is not due too soon."""
        due = self.link.core.link.next_due()
        slack = _POLL if due is None else due - time.monotonic() - self.cfg.receive_spin * self.cfg.period
        self._gc.collect(int(slack * 1e9))

    def _rx_once(self) -> None:
        if self.sock.fileno() < 0:        # socket closed under us: shutting down
            self._stop.wait(_POLL)
            return
        self.link.wait(_POLL)             # (the wait without the lock)
        with self._lock:
            s = self.link.receive(0.0)    # the newest sample; link supervision either way
            logs = self.core.drain_logs()
            stamp_ns = None if s is None else self.link.stamp_ns(s)
        if s is not None:
            hand = self._on_sample
            if hand is None:
                self._publish_sample(s, stamp_ns)
            else:
                hand(s, stamp_ns)         # the loop runs; its answer is sent from here
                if self.pub.get_subscription_count():    # (volatile: no reader, no copy)
                    self._publish_sample(s, stamp_ns)
        self._emit(logs)
        self._collect_in_slack()

    def _publish_sample(self, s: SampleSI, stamp_ns: int) -> None:
        msg = self._sample_out       # filled in place (maglev_ros.messages); the receive thread's
        stamp = msg.header.stamp
        stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = self.cfg.frame_id
        self.pub.publish(fill_raw_sample(msg, s))

    def _emit(self, logs) -> None:
        """The core's log lines, to the node's log through the writer thread (this runs in
        the receive thread and the loop's answer: never rclpy's logger here)."""
        for level, text in logs:
            self._log.log(_LOG_LEVELS.get(level, deferred_log.DEBUG), text)

    # -- command path -------------------------------------------------------------
    def _on_command(self, msg: ActuatorCommand) -> None:
        self.send_command(int(msg.seq), msg.coil_voltage, msg.slider_velocity, msg.enable)

    def send_command(self, seq: int, coil_voltage: float, slider_velocity, enable: bool) -> None:
        """Send the command answering sample ``seq`` to the board (the ``actuator_command``
        callback; a control loop in this process calls it from the receive thread)."""
        with self._lock:
            logs = self.link.send(seq, coil_voltage, slider_velocity, enable)
        self._emit(logs)

    @property
    def send_errors(self) -> int:
        return self.link.send_errors

    def _on_reenable(self, _request, response):
        with self._lock:
            response.message = self.core.request_reenable()
        response.success = True
        self.get_logger().warning(f"driver: explicit re-enable: {response.message}")
        return response

    # -- diagnostics ----------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        with self._lock:
            level, message, values = self.core.diagnostics(time.monotonic())
        gc_stats = self._gc.stats
        values = values + [("send_errors", str(self.send_errors)),
                           ("gc_collections", ",".join(str(n) for n in gc_stats.collections)),
                           ("gc_max_us", f"{gc_stats.max_us:.0f}"), ("gc_deferred", str(gc_stats.deferred))]
        status = DiagnosticStatus(level=bytes([level]), name=f"{self.get_fully_qualified_name()}: board link",
                                  message=message,
                                  hardware_id=f"io-board udp {self.cfg.board_address}:{self.cfg.board_port}",
                                  values=[KeyValue(key=k, value=v) for k, v in values])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    # -- shutdown -------------------------------------------------------------------
    def close(self) -> None:
        """Stop the receive thread and close the socket (called once on shutdown)."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self.sock.close()
        self._log.close()
        self.get_logger().info("driver: socket closed, stopped")


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        print_help("driver", SUMMARY, PARAMETERS, TOPICS)
        return 0
    return spin_node(DriverNode, argv)


if __name__ == "__main__":
    sys.exit(main())
