"""ROS node ``estimator``: ``raw_sample`` -> ``state_estimate`` (same seq), /diagnostics,
and the steady-Hall calibration service ``estimator/calibrate``.

A thin shell around :class:`maglev_estimator.observer.Observer` (pure core):
every RawSample is answered by one StateEstimate carrying its seq and stamp.
``actuator_command`` is watched for diagnostics only (the observer predicts
with the input each sample reports, docs/architecture.md). The calibration
averages the Hall voltages while ``controller_status`` says LEVITATE under
"lqi" and writes them to the plant file (old file kept as a timestamped copy).
SIGINT/SIGTERM end the spin loop, the node is torn down (maglev_ros.run).

The observer runs as the control loop's estimator stage
(:class:`maglev_model.loop.ObserverStage`): the ``raw_sample`` callback calls
:meth:`EstimatorNode.step_sample`, :meth:`~EstimatorNode.publish_estimate` and
:meth:`~EstimatorNode.finish_sample`. Built with ``subscribe_inputs=False`` the
node does not subscribe to ``raw_sample`` and ``actuator_command``: whoever runs
the loop in the node's process calls those methods and
:meth:`~EstimatorNode.note_command` instead (its topics, parameters, services
and ``/diagnostics`` are the same).
"""
from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import replace
from typing import Any

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.task import Future
from rclpy.node import Node

from maglev_model.hall import hall_rows
from maglev_model.linear import linear_model
from maglev_model.params import default_params_path, load_params, params_from_dict
from maglev_msgs.msg import ActuatorCommand, ControllerStatus, RawSample, StateEstimate
from maglev_msgs.srv import Calibrate
from maglev_ros.params import declare_parameters
from maglev_ros.qos import CONTROL, CONTROL_PUB, STATUS
from maglev_ros.run import print_help, spin_node, wants_help
from maglev_ros.stamps import Stamped

from . import calibration as cal
from . import health
from .node_config import SPECS
from maglev_model.loop import ObserverStage

from .observer import Observer, ObserverConfig

SUMMARY = """estimator: Kalman filter of the ball's 3-D position from the coil current and
four Hall voltages (SPEC sections 6, 7, 9). Answers each raw_sample with a
state_estimate of the same seq; NIS and raw-sensor health on /diagnostics;
`ros2 service call estimator/calibrate maglev_msgs/srv/Calibrate "{duration: 10.0, write: true}"`
re-measures H11..H14 while levitating under LQI (Table 6.3)."""

TOPICS = ("sub raw_sample (maglev_msgs/RawSample)", "pub state_estimate (maglev_msgs/StateEstimate)",
          "sub actuator_command (maglev_msgs/ActuatorCommand, diagnostics only)",
          "sub controller_status (maglev_msgs/ControllerStatus)",
          "pub /diagnostics (diagnostic_msgs/DiagnosticArray)", "srv estimator/calibrate (maglev_msgs/Calibrate)")

class EstimatorNode(Node):
    """The ``estimator`` node (see the module docstring).

    Parameters
    ----------
    subscribe_inputs : bool
        True (default): samples and commands arrive on ``raw_sample`` and
        ``actuator_command``. False: by calls of :meth:`step_sample`,
        :meth:`publish_estimate`, :meth:`finish_sample` and :meth:`note_command`
        (a control loop in this process).
    on_estimate : callable or None
        ``on_estimate(header, est)``: each estimate made from a ``raw_sample``, with
        the sample's Header, before it goes out on ``state_estimate`` (a controller
        in this process answers it by a call). None (default): published only.
    **kwargs
        rclpy ``Node`` options (``cli_args`` for node-local arguments).
    """

    def __init__(self, subscribe_inputs: bool = True, on_estimate=None, **kwargs: Any) -> None:
        super().__init__("estimator", **kwargs)
        self._on_estimate = on_estimate
        self.values = declare_parameters(self, SPECS, self._on_parameter)
        self._build_core()                       # ParameterError/ValueError -> the node does not start
        self._lock = threading.Lock()
        self._init_state()
        sample_group = MutuallyExclusiveCallbackGroup()
        self.pub = self.create_publisher(StateEstimate, "state_estimate", CONTROL_PUB)
        self._estimate_out = StateEstimate()     # filled in place for each estimate
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATUS)
        if subscribe_inputs:
            self.create_subscription(RawSample, "raw_sample", self._on_sample, CONTROL,
                                     callback_group=sample_group)
            self.create_subscription(ActuatorCommand, "actuator_command", self._on_command, CONTROL,
                                     callback_group=sample_group)
        self.create_subscription(ControllerStatus, "controller_status", self._on_status, STATUS,
                                 callback_group=sample_group)
        self.create_service(Calibrate, "estimator/calibrate", self._on_calibrate,
                            callback_group=ReentrantCallbackGroup())
        self.create_timer(self.values["diagnostics_period"], self._publish_diagnostics,
                          callback_group=MutuallyExclusiveCallbackGroup())
        self.get_logger().info(
            f"estimator: profile {self.config.profile}, augmented {self.config.augmented}, "
            f"period {self.dt * 1e3:g} ms, plant {self.plant_path}")

    def _on_parameter(self, name: str, value: Any) -> None:
        if name == "compiled":      # (a rebuilt filter keeps it: the config has it too)
            self.config = replace(self.config, compiled=bool(value))
            self.observer.compiled = bool(value)

    # -- set-up helpers (called once from __init__) -------------------------------
    def _build_core(self) -> None:
        v = self.values
        self.plant_path = str(v["plant_file"] or default_params_path())
        self.params = load_params(self.plant_path)
        self.config = ObserverConfig.from_mapping(v)
        self.dt = float(v["loop_period"])
        self.observer = Observer(self.params, self.config, self.dt)
        self.stage = ObserverStage(self.observer)
        lm = linear_model(self.params, self.config.hall_model)
        self._cal_model = (hall_rows(self.params, self.config.hall_model), lm.A, lm.B)

    def _init_state(self) -> None:
        self.samples = 0
        self.commands = 0
        self.command_lag = 0  # samples between the newest sample and the newest command's seq
        self.rebuilds = 0
        self.last_seq = None
        self.seq_gaps = 0
        self.last_sample_wall = None
        self.status: ControllerStatus | None = None
        self.last_estimate = None
        self._cal_avg: cal.HallAverager | None = None
        self._cal_needed = 0
        self._cal_future: Future | None = None
        self._cal_abort = ""

    # -- callbacks ----------------------------------------------------------------
    def _on_sample(self, msg: RawSample) -> None:
        sample = Stamped.message(msg)
        est = self.step_sample(sample, msg.period)
        if self._on_estimate is not None:
            self._on_estimate(msg.header, est)
        self.publish_estimate(msg.header, est)
        self.finish_sample(sample, est)

    def publish_estimate(self, header, est) -> None:
        """``state_estimate`` of the core's Estimate ``est`` at its sample's ``header`` (a
        Header, or anything with its ``stamp`` and ``frame_id``), when a reader is matched
        (the topic is volatile: a reader not matched yet would not get it either).

        The message is the node's own, filled in place and published at once (as
        realtime_tools' ``RealtimePublisher`` keeps its ``msg_``): building one costs as much
        as publishing it. One thread calls this: the sample callback's or the loop's."""
        if not self.pub.get_subscription_count():
            return
        self.pub.publish(self._fill_estimate(header, est))

    def step_sample(self, sample, period: float):
        """The estimator stage's answer to one sample (``SampleLike`` with ``t`` its stamp's
        time, s: a raw_sample seen as the core's sample, or a control loop's own): returns
        the core's Estimate."""
        period = float(period) if period > 0.0 else self.dt
        if abs(period - self.dt) > 1e-6 * self.dt:
            self.get_logger().warning(f"estimator: sample period {period} s != {self.dt} s: filter rebuilt")
            self.dt = period
            self.observer = Observer(self.params, self.config, self.dt)
            self.stage = ObserverStage(self.observer)
            self.rebuilds += 1
        if self.last_seq is not None and sample.seq != self.last_seq + 1:
            self.seq_gaps += 1
        self.last_seq = sample.seq
        return self.stage.update(sample.t, self.dt, sample)

    def finish_sample(self, sample, est) -> None:
        """The bookkeeping after an estimate went out (counters, calibration average)."""
        self.samples += 1
        self.last_sample_wall = time.monotonic()
        self.last_estimate = est
        if self._cal_avg is not None:
            self._calibration_sample(sample, est)

    def _fill_estimate(self, header, est) -> StateEstimate:
        """The node's state_estimate message filled from ``est`` and its sample's ``header``."""
        out = self._estimate_out
        out.header.stamp = header.stamp
        out.header.frame_id = header.frame_id
        out.seq = est.seq
        out.state = est.state
        out.state_std = est.state_std
        out.current = est.current
        out.slider_position = est.slider_position
        out.hall_bias = est.hall_bias
        out.resistance_drift = est.resistance_drift
        out.nis = est.nis if math.isfinite(est.nis) else 1e300
        out.nis_threshold = est.nis_threshold
        out.valid = est.valid
        out.fault = est.fault
        out.fault_detail = est.fault_detail
        return out

    def _calibration_sample(self, sample, est) -> None:
        with self._lock:
            avg = self._cal_avg
            if avg is None:
                return
            if not est.valid:
                self._cal_abort = f"estimate invalid during calibration: {est.fault_detail}"
            else:
                avg.add(sample.current, sample.hall)
            if self._cal_abort or avg.n >= self._cal_needed:
                self._finish_calibration(True)

    def _finish_calibration(self, finished: bool) -> None:
        fut = self._cal_future
        if fut is not None and not fut.done():
            fut.set_result(finished)

    def _on_command(self, msg: ActuatorCommand) -> None:
        self.note_command(int(msg.seq))

    def note_command(self, seq: int) -> None:
        """A command answered sample ``seq`` (diagnostics only)."""
        self.commands += 1
        if self.last_seq is not None:
            self.command_lag = int(self.last_seq) - seq

    def _on_status(self, msg: ControllerStatus) -> None:
        self.status = msg
        with self._lock:
            if self._cal_avg is not None and cal.calibration_refusal(msg, 1.0):
                self._cal_abort = "controller left LEVITATE/lqi: " + cal.calibration_refusal(msg, 1.0)
                self._finish_calibration(True)

    async def _on_calibrate(self, request: Calibrate.Request, response: Calibrate.Response) -> Calibrate.Response:
        reason = cal.calibration_refusal(self.status, request.duration, self.values["calibration.max_duration"])
        if not reason and self._cal_avg is not None:
            reason = "a calibration is already running"
        if reason:
            response.success, response.reason = False, reason
            return response
        with self._lock:
            self._cal_avg = cal.HallAverager()
            self._cal_needed = max(1, int(round(request.duration / self.dt)))
            self._cal_abort = ""
            self._cal_future = Future()
        # a coroutine: the executor keeps running the sample callbacks while this waits
        # (no second thread needed); a steady-clock timer bounds the wait
        fut = self._cal_future
        timer = self.create_timer(request.duration * 3.0 + 2.0, lambda: self._finish_calibration(False),
                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
        try:
            finished = bool(await fut)
        finally:
            timer.cancel()
            self.destroy_timer(timer)
        with self._lock:
            avg, self._cal_avg = self._cal_avg, None
            abort = self._cal_abort
        if not finished:
            abort = abort or f"only {avg.n} of {self._cal_needed} samples arrived in time"
        if abort:
            response.success, response.reason = False, abort
            return response
        mean, std = avg.mean, avg.std
        rows, A, B = self._cal_model
        H = cal.steady_hall_voltages(mean[1:], mean[0], self.params.plant.I_eq, rows, A, B)
        response.hall_mean = [float(v) for v in H]
        response.hall_std = [float(v) for v in std[1:]]
        if max(std[1:]) > self.values["calibration.max_std"]:
            response.success = False
            response.reason = (f"hall std = {max(std[1:]):.4g} V: expected <= "
                               f"{self.values['calibration.max_std']} V (ball not steady)")
            return response
        if request.write:
            try:
                written, backup = cal.write_calibration(
                    self.plant_path, H, validate=lambda text: params_from_dict(yaml.safe_load(text)))
            except (OSError, ValueError) as exc:
                response.success, response.reason = False, f"plant_file = {self.plant_path!r}: {exc}"
                return response
            response.written_file, response.backup_file = str(written), str(backup)
            self.get_logger().info(f"estimator: H11..H14 = {response.hall_mean} written to {written} "
                                   f"(old file kept as {backup}); restart the nodes to use them")
        response.success = True
        return response

    def _publish_diagnostics(self) -> None:
        obs = self.observer
        now = time.monotonic()
        values = dict(obs.health_summary())
        values.update(samples=str(self.samples), commands=str(self.commands), command_lag=str(self.command_lag),
                      seq_gaps=str(self.seq_gaps), rebuilds=str(self.rebuilds))
        est = self.last_estimate
        if est is not None:
            values.update(nis=f"{est.nis:.2f}", x_std_m=f"{est.state_std[0]:.3g}",
                          hall_bias_V=" ".join(f"{b:.4f}" for b in est.hall_bias),
                          resistance_drift_ohm=f"{est.resistance_drift:.4f}")
        level, message = DiagnosticStatus.OK, "estimate valid"
        if self.last_sample_wall is None:
            level, message = DiagnosticStatus.WARN, "no raw_sample yet"
        elif now - self.last_sample_wall > self.values["sample_timeout"]:
            level = DiagnosticStatus.ERROR
            message = (f"{health.FAULT_NAMES[health.FAULT_TIMEOUT]}: no raw_sample for "
                       f"{now - self.last_sample_wall:.3f} s")
        elif est is not None and not est.valid:
            level, message = DiagnosticStatus.ERROR, est.fault_detail
        status = DiagnosticStatus(level=level, name=f"{self.get_fully_qualified_name()}: state estimate",
                                  message=message, hardware_id="maglev estimator",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    # -- shutdown -------------------------------------------------------------------
    def close(self) -> None:
        """Release a waiting calibration request (called once on shutdown)."""
        with self._lock:
            if self._cal_avg is not None:
                self._cal_abort = "estimator shutting down"
        self._finish_calibration(True)
        self.get_logger().info("estimator: stopped")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        print_help("estimator", SUMMARY, SPECS, TOPICS)
        return 0
    # Single-threaded: rclpy's MultiThreadedExecutor busy-waits on the busy sample
    # callback group and starved the graph (lockstep demo 488 steps/s single against a
    # crawl with two threads); estimator/calibrate is a coroutine instead of a wait.
    return spin_node(EstimatorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
