"""ROS node ``controller``: ``state_estimate`` -> ``actuator_command`` (same seq), mode and move services.

A thin shell around :class:`maglev_control.levitation.LevitationController`
(pure core: gap-integral LQG (default), LQG or LQI with the one-sample delay,
mode machine with lift-off supervision, conveyor).
Every StateEstimate is answered by one ActuatorCommand carrying its seq and
stamp; ``controller_status`` every ``status_decimation`` estimates and on
every change of mode, ``move_progress`` while a move runs and when it ends.
A timer on the node clock (sim time in lockstep) checks the age of the last
estimate (watchdog); another publishes ``/diagnostics`` (mode, law, the
fault reasons: a failed lift-off, a ball resting on the support or at the
pole face, ...) every ``diagnostics_period``. SIGINT/SIGTERM end the spin loop, the node is torn down
(maglev_ros.run).

The core runs as the control loop's controller stage
(:class:`maglev_model.loop.ControllerStage`): the ``state_estimate`` callback
calls ``step_estimate`` and ``publish_command``. Built with
``subscribe_inputs=False`` the node does not subscribe to ``state_estimate``:
whoever runs the loop in the node's process calls those methods instead (topics,
parameters, services and timers are the same). The core is guarded by the node's
own lock, so its services and watchdog may run in the executor's thread while
the loop runs in another.
"""
from __future__ import annotations

import sys
import threading
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from std_srvs.srv import Trigger

from maglev_model.loop import ControllerStage
from maglev_model.params import default_params_path, load_params
from maglev_msgs.msg import ActuatorCommand, ControllerStatus, MoveProgress, StateEstimate
from maglev_msgs.srv import Move, SetMode
from maglev_ros.deferred_log import DeferredLog
from maglev_ros.params import declare_parameters
from maglev_ros.qos import CONTROL, CONTROL_PUB, STATUS
from maglev_ros.run import print_help, spin_node, wants_help
from maglev_ros.stamps import Stamped

from .levitation import LevitationConfig, LevitationController
from .node_config import SPECS

SUMMARY = """controller: levitation (gap-integral LQG by default, the thesis' LQG or LQI constant-current, discrete with the one-sample
command delay) and horizontal vibration control through the slider (SPEC section 7),
lift-off/landing mode machine, conveyance moves (Conveyor, 2-DOF servo).
Answers each state_estimate with an actuator_command of the same seq.
`ros2 service call controller/set_mode maglev_msgs/srv/SetMode "{request: 1}"` lifts off."""

TOPICS = ("sub state_estimate (maglev_msgs/StateEstimate)",
          "pub actuator_command (maglev_msgs/ActuatorCommand)",
          "pub controller_status (maglev_msgs/ControllerStatus)",
          "pub move_progress (maglev_msgs/MoveProgress)",
          "pub /diagnostics (diagnostic_msgs/DiagnosticArray)",
          "srv controller/set_mode (maglev_msgs/SetMode)",
          "srv controller/move (maglev_msgs/Move)",
          "srv controller/cancel_move (std_srvs/Trigger)")

#: maglev_msgs/SetMode REQUEST_* -> core request names
REQUEST_NAMES = {1: "levitate", 2: "land", 3: "estop", 4: "reset"}


class ControllerNode(Node):
    """The ``controller`` node (see the module docstring).

    Parameters
    ----------
    subscribe_inputs : bool
        True (default): estimates arrive on ``state_estimate``. False: by calls of
        ``step_estimate`` and ``publish_command`` (a control loop in this process).
    sample_clock : callable or None
        ``() -> stamp (s) of the latest sample the rig gave, or None``: the estimate
        watchdog then counts the rig's samples, not the node clock (a loop in this
        process whose thread stalls stops samples and estimates alike: not an
        estimator that stopped). None (default): the node clock.
    **kwargs
        rclpy ``Node`` options (``cli_args`` for node-local arguments).
    """

    def __init__(self, subscribe_inputs: bool = True, sample_clock=None, **kwargs: Any) -> None:
        super().__init__("controller", **kwargs)
        self.lock = threading.RLock()   # the core: the loop's thread, services, watchdog
        self.values = declare_parameters(self, SPECS, self._on_parameter)
        self._build_core()  # ParameterError/ValueError -> the node does not start
        self._last_mode = -1
        self._logged_faults = 0   # fault reasons already logged (modes.faults is cleared on reset)
        self._log = DeferredLog(self.get_logger(), name="controller-log")
        self._last_move_state: tuple | None = None
        self._count = 0
        self._last_rx = None  # node-clock time of the last estimate (its stamp with sample_clock)
        self._last_stamp = None  # its sample's stamp (s)
        self.sample_clock = sample_clock
        self.cmd_pub = self.create_publisher(ActuatorCommand, "actuator_command", CONTROL_PUB)
        self._command_out = ActuatorCommand()   # filled in place for each command
        self.status_pub = self.create_publisher(ControllerStatus, "controller_status", STATUS)
        self.progress_pub = self.create_publisher(MoveProgress, "move_progress", STATUS)
        if subscribe_inputs:
            self.create_subscription(StateEstimate, "state_estimate", self._on_estimate, CONTROL)
        self.create_service(SetMode, "controller/set_mode", self._on_set_mode)
        self.create_service(Move, "controller/move", self._on_move)
        self.create_service(Trigger, "controller/cancel_move", self._on_cancel_move)
        self.create_timer(max(self.dt, 0.5 * self.core.config.watchdog_periods * self.dt), self._on_watchdog)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATUS)
        self.create_timer(float(self.values["diagnostics_period"]), self._publish_diagnostics)
        self.get_logger().info(
            f"controller: law {self.core.law}, vibration control {self.core.vibration_control}, "
            f"period {self.dt * 1e3:g} ms, plant {self.plant_path}")

    # -- set-up (once) ------------------------------------------------------------
    def _build_core(self) -> None:
        v = self.values
        self.plant_path = str(v["plant_file"] or default_params_path())
        self.params = load_params(self.plant_path)
        self.dt = float(v["loop_period"])
        self.core = LevitationController(self.params, LevitationConfig.from_mapping(v), self.dt)
        self.stage = ControllerStage(self.core)

    def _on_parameter(self, name: str, value: Any) -> None:
        with self.lock:
            self._apply_parameter(name, value)

    def _apply_parameter(self, name: str, value: Any) -> None:
        if name == "levitation_law":
            self.core.set_law(str(value))
        elif name == "vibration_control":
            self.core.set_vibration_control(bool(value))
        elif name == "compiled":
            self.core.compiled = bool(value)

    def _publish_diagnostics(self) -> None:
        """Mode, law and the fault reasons (failed lift-off, resting ball, ...) on /diagnostics."""
        level, message, values = self.core.diagnostics()
        levels = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}
        status = DiagnosticStatus(level=levels[level], name=f"{self.get_fully_qualified_name()}: levitation",
                                  message=message, hardware_id="maglev controller",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- callbacks -------------------------------------------------------------------
    def _on_estimate(self, msg: StateEstimate) -> None:
        est = Stamped.message(msg)
        cmd = self.step_estimate(est)
        self.publish_command(msg.header, est.seq, cmd)

    def publish_command(self, header, seq: int, cmd) -> None:
        """``actuator_command`` of the core's command ``cmd`` answering sample ``seq`` (when
        a reader is matched: the topic is volatile), then the decimated status and the
        move's progress (:meth:`after_command`). ``header``: the sample's Header, or anything
        with its ``stamp`` and ``frame_id``.

        The command message is the node's own, filled in place and published at once (as
        realtime_tools' ``RealtimePublisher`` keeps its ``msg_``). One thread calls this:
        the estimate callback's or the loop's (the watchdog's safe command is its own)."""
        if self.cmd_pub.get_subscription_count():
            out = self._command_out
            out.header.stamp = header.stamp
            out.header.frame_id = header.frame_id
            out.seq = seq
            out.coil_voltage = float(cmd.coil_voltage)
            out.slider_velocity = (float(cmd.slider_velocity[0]), float(cmd.slider_velocity[1]))
            out.enable = bool(cmd.enable)
            self.cmd_pub.publish(out)
        self.after_command(header)

    def step_estimate(self, est):
        """The controller stage's command for one estimate (``seq``, ``t`` = its sample's
        stamp (s), ``state``, ``valid``, ``fault``, ``fault_detail``, ``slider_position``,
        ``current``: a state_estimate seen as the core's estimate, or the observer's own
        Estimate at its sample's stamp in a control loop of this process)."""
        # the later of the arrival (node clock) and the sample's own stamp: composed with
        # the sim, the control path outruns the executor thread that moves /clock, and
        # a node clock that lags the estimates must not look like estimates that stopped
        stamp = est.t
        # (with the sample clock the watchdog reads stamps only: no node-clock read per period)
        self._last_rx = stamp if self.sample_clock is not None else max(self._now(), stamp)
        self._last_stamp = stamp
        with self.lock:
            return self.stage.update(stamp, self.dt, est)

    def after_command(self, header) -> None:
        """After a command went out: the decimated status and the move's progress.
        ``header``: the sample's Header, or anything with its ``stamp`` and ``frame_id``."""
        self._count += 1
        with self.lock:
            self._publish_status(header, force=self._count % int(self.values["status_decimation"]) == 0)
            self._publish_progress(header)

    def _on_watchdog(self) -> None:
        with self.lock:
            self._watchdog()

    def _watchdog(self) -> None:
        if self._last_rx is None:
            return
        if self.sample_clock is not None:   # samples published since the last estimate
            latest = self.sample_clock()
            age = 0.0 if latest is None else max(0.0, latest - self._last_stamp)
        else:
            age = self._now() - self._last_rx
        cmd = self.core.watchdog(age)
        if cmd is not None:
            out = ActuatorCommand()
            out.header.stamp = self.get_clock().now().to_msg()
            out.seq = self.core.seq + 1
            out.coil_voltage = 0.0
            out.slider_velocity = [0.0, 0.0]
            out.enable = False
            self.cmd_pub.publish(out)
        self._publish_status(None, force=False)

    def _on_set_mode(self, req: SetMode.Request, res: SetMode.Response) -> SetMode.Response:
        name = REQUEST_NAMES.get(int(req.request))
        if name is None:
            res.success, res.reason = False, f"request = {req.request}: expected 1..4 (SetMode.REQUEST_*)"
        else:
            with self.lock:
                res.success, res.reason = self.core.request(name, str(req.levitation_law))
        res.mode = self.core.mode
        self.get_logger().info(f"set_mode {name}: {'ok' if res.success else 'refused'} {res.reason}")
        with self.lock:
            self._publish_status(None, force=True)
        return res

    def _on_move(self, req: Move.Request, res: Move.Response) -> Move.Response:
        with self.lock:
            pos = self.core.last_slider_position
            r = self.core.move(req.distance_y, req.distance_z, req.max_speed, req.period, pos)
        res.accepted, res.reason = bool(r.accepted), str(r.reason)
        res.move_id, res.duration, res.max_speed = int(r.move_id), float(r.duration), float(r.max_speed)
        res.cruise_time, res.accel_time = float(r.cruise_time), float(r.accel_time)
        return res

    def _on_cancel_move(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        with self.lock:
            r = self.core.cancel_move()
        res.success, res.message = bool(r.success), str(r.message)
        return res

    # -- outputs ----------------------------------------------------------------------
    def _publish_status(self, header, force: bool) -> None:
        if not force and self.core.mode == self._last_mode:
            return
        st = self.core.status()
        if st.mode != self._last_mode or len(st.faults) != self._logged_faults:
            self._log_mode(st)
        self._last_mode = st.mode
        msg = ControllerStatus()
        if header is not None:
            msg.header.stamp, msg.header.frame_id = header.stamp, header.frame_id
        else:
            msg.header.stamp = self.get_clock().now().to_msg()
        msg.seq = st.seq
        msg.mode = st.mode
        msg.mode_name = st.mode_name
        msg.levitation_law = st.levitation_law
        msg.servo_law = st.servo_law
        msg.move_active = st.move_active
        msg.move_id = st.move_id
        msg.tracking_error = [float(v) for v in st.tracking_error]
        msg.slider_reference = [float(v) for v in st.slider_reference]
        msg.gap_reference = float(st.gap_reference)
        msg.voltage_saturated = st.voltage_saturated
        msg.current_limited = st.current_limited
        msg.integrator_clamped = st.integrator_clamped
        msg.faults = [str(f) for f in st.faults]
        msg.late_estimates = int(st.late_estimates)
        self.status_pub.publish(msg)

    def _log_mode(self, st) -> None:
        """A mode change, and each new fault reason, in the node's log: an error for FAULT
        and ESTOP and for a fault reason. Through the writer thread: this runs in the loop's
        thread (:mod:`maglev_ros.deferred_log`)."""
        new = st.faults[self._logged_faults:] if len(st.faults) > self._logged_faults else []
        self._logged_faults = len(st.faults)
        text = f"controller: mode {st.mode_name} at seq {st.seq}"
        if new:
            text += ": " + "; ".join(str(f) for f in new)
        if new or st.mode_name in ("fault", "estop"):
            self._log.error(text)
        else:
            self._log.info(text)

    def _publish_progress(self, header) -> None:
        p = self.core.move_progress
        key = (int(p.move_id), int(p.state), bool(getattr(p, "active", False)))
        if not key[2] and key == self._last_move_state:
            return
        self._last_move_state = key
        if p.move_id == 0:
            return
        msg = MoveProgress()
        msg.header.stamp, msg.header.frame_id = header.stamp, header.frame_id
        msg.move_id = int(p.move_id)
        msg.state = int(p.state)
        msg.fraction = float(p.fraction)
        msg.position_error = [float(v) for v in p.position_error]
        msg.residual_swing = [float(v) for v in p.residual_swing]
        msg.time_left = float(p.time_left)
        msg.message = str(p.message)
        self.progress_pub.publish(msg)

    def close(self) -> None:
        """Explicit shutdown (maglev_ros.run calls it before destroy_node)."""
        self._log.close()
        self.get_logger().info(f"controller: stopping in mode {self.core.mode_name}")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        print_help("controller", SUMMARY, SPECS, TOPICS)
        return 0
    return spin_node(ControllerNode, argv)


if __name__ == "__main__":
    sys.exit(main())
