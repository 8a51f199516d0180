"""``sim`` node: the simulated rig on the ROS graph (``ros2 run maglev_sim sim``).

Moves messages to and from :class:`maglev_sim.rig.Rig` (all numerics are in
the pure core):

- publishes ``raw_sample`` (maglev_msgs/RawSample) and ``ground_truth``
  (maglev_msgs/GroundTruth) every period, ``/clock`` (rosgraph_msgs/Clock) in
  lockstep, ``/diagnostics`` (late/missing command counts, overruns, faults);
- subscribes ``actuator_command`` (maglev_msgs/ActuatorCommand): the command
  with ``seq = k`` answers sample k and is latched at the next tick
  (docs/architecture.md);
- services ``sim/inject_disturbance`` (maglev_msgs/InjectDisturbance) and
  ``sim/reset`` (std_srvs/Trigger); sensor faults are the parameters
  ``fault_current``, ``fault_h1`` .. ``fault_h4`` (none|stuck|saturated|open),
  settable at run time through the parameter services
  (``ros2 param set /sim fault_h1 open``).

Clock modes (parameter ``mode``):

``lockstep``
    Sample k is published, then the stepping thread waits for the command
    with ``seq = k``; when it arrives (or after ``command_timeout`` wall
    seconds: the last command is held and a missing command counted) the rig
    advances one period and publishes ``/clock`` and sample k+1. Deterministic
    for a given seed. Sample 0 waits (up to ``startup_timeout``) for a
    ``raw_sample`` subscriber and an ``actuator_command`` publisher.
``realtime``
    A dedicated timing thread ticks on absolute deadlines ``t0 + k dt``
    (``CLOCK_MONOTONIC``): ``time.sleep`` to ``spin_margin`` before the
    deadline, then a short spin. A command that has not arrived by the tick
    is missing (the last one is held, ``FLAG_LATE_COMMAND`` set); if it
    arrives afterwards it is counted late and dropped.

Every parameter is declared with a description, unit and range and mirrored
in ``config/sim.yaml``; a bad update is rejected with the reason.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from maglev_msgs.msg import ActuatorCommand, GroundTruth, RawSample
from maglev_msgs.srv import InjectDisturbance
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from maglev_model.dynamics import equilibrium_state
from maglev_model.params import load_params
from maglev_model.validation import ParameterError
from maglev_ros.params import ParamSpec, declare_parameters
from maglev_ros.qos import CLOCK, CONTROL, STATUS
from maglev_ros.run import print_help, spin_node, wants_help

from .node_config import all_param_rows
from .options import SimOptions, option_fields, options_from_dict
from .reference import Command
from .rig import Rig

SUMMARY = """\
sim: the simulated levitation rig (non-linear 3-D plant, sensors, actuators) on the
graph, in lockstep (deterministic, publishes /clock) or real time."""

TOPICS = (
    "publishes raw_sample (maglev_msgs/RawSample), ground_truth (maglev_msgs/GroundTruth)",
    "publishes /clock (rosgraph_msgs/Clock, lockstep), /diagnostics",
    "subscribes actuator_command (maglev_msgs/ActuatorCommand)",
    "services sim/inject_disturbance (maglev_msgs/InjectDisturbance), sim/reset (std_srvs/Trigger)",
    "sensor faults: parameters fault_current, fault_h1..fault_h4 (ros2 param set)",
)

_OPTION_NAMES = frozenset(option_fields())


def _to_time_msg(t: float) -> TimeMsg:
    ns = int(round(t * 1e9))
    return TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class SimNode(Node):
    """The ``sim`` node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("sim")
        self._lock = threading.RLock()           # guards the rig and the command slot
        self._wake = threading.Condition(self._lock)
        self._stop = threading.Event()
        self.rig: Rig | None = None
        self.values = declare_parameters(self, self._specs(), on_change=self._on_param)
        v = self.values
        self.mode = v["mode"]
        self.dt = float(v["period"])
        self.params = load_params(v["plant_file"] or None)
        options = options_from_dict({k: (tuple(x) if isinstance(x, list) else x)
                                     for k, x in v.items() if k in _OPTION_NAMES})
        self.rig = Rig(self.params, options, int(v["seed"]))
        self._t_offset = 0.0            # published sim time = offset + rig.t (monotonic over resets)
        self._answer: Command | None = None
        self._awaiting = 0              # seq of the published sample awaiting its answer
        self._answered = False
        self._reset_request: threading.Event | None = None
        self._lockstep_running = False  # lockstep: answers step the rig in the callback
        self.late_commands = 0          # answers that arrived after their tick
        self.stray_commands = 0         # commands for a sample not yet published
        self.overruns = 0               # realtime: periods whose work ended after the next deadline
        self._wall0 = time.monotonic()
        self._next_diag = 0.0

        self.sample_pub = self.create_publisher(RawSample, "raw_sample", CONTROL)
        self.truth_pub = self.create_publisher(GroundTruth, "ground_truth", STATUS)
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK) if self.mode == "lockstep" else None
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATUS)
        self.create_subscription(ActuatorCommand, "actuator_command", self._on_command, CONTROL)
        self.create_service(InjectDisturbance, "sim/inject_disturbance", self._on_disturbance)
        self.create_service(Trigger, "sim/reset", self._on_reset)

        self._reset_rig()
        target = self._run_lockstep if self.mode == "lockstep" else self._run_realtime
        self._thread = threading.Thread(target=self._guarded(target), name="sim-stepper", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"sim: {self.mode}, dt = {self.dt:g} s, internal step {options.internal_step:g} s "
            f"({self.rig.engine.binding}), seed {v['seed']}, initial {v['initial']}")

    # --- parameters -----------------------------------------------------------------
    def _specs(self) -> list[ParamSpec]:
        specs = []
        for row in all_param_rows():
            check = self._option_check(row.name) if row.name in _OPTION_NAMES else None
            specs.append(ParamSpec(row.name, row.default, row.description, row.unit, row.low,
                                   row.high, row.choices, row.read_only, check))
        return specs

    def _option_check(self, name: str):
        def check(value: Any) -> str | None:
            base = self.rig.options if self.rig is not None else SimOptions()
            try:
                base.replace(**{name: tuple(value) if isinstance(value, list) else value})
            except (ParameterError, TypeError) as exc:
                return str(exc)
            return None
        return check

    def _on_param(self, name: str, value: Any) -> None:
        if self.rig is None or name not in _OPTION_NAMES:
            return
        with self._lock:
            if name.startswith("fault_"):
                self.rig.set_sensor_fault(name[len("fault_"):], value)
                self.get_logger().warning(f"sim: sensor {name[6:]} fault set to {value!r}")
            else:
                new = self.rig.options.replace(**{name: tuple(value) if isinstance(value, list) else value})
                self.rig.configure(new)
                self.get_logger().info(f"sim: {name} = {value!r}")

    # --- callbacks ---------------------------------------------------------------------
    def _on_command(self, msg: ActuatorCommand) -> None:
        cmd = Command(float(msg.coil_voltage),
                      (float(msg.slider_velocity[0]), float(msg.slider_velocity[1])), bool(msg.enable))
        seq = int(msg.seq)
        with self._wake:
            if seq == self._awaiting and not self._answered:
                if self._lockstep_running:
                    # lockstep: advance right here (no thread hand-off), publish in order
                    self._publish(*self._advance(cmd))
                    self._wake.notify_all()
                else:
                    self._answer = cmd
                    self._answered = True
            elif seq < self._awaiting or (seq == self._awaiting and self._answered):
                self.late_commands += 1
            else:
                self.stray_commands += 1

    def _on_disturbance(self, request, response):
        kind = int(request.kind)
        try:
            with self._lock:
                start = float(request.start_time)
                start = start - self._t_offset if start >= 0.0 else -1.0
                self.rig.schedule_force(kind, list(request.force), start, float(request.duration))
            response.accepted, response.reason = True, ""
        except (ParameterError, ValueError, TypeError) as exc:
            response.accepted, response.reason = False, str(exc)
        return response

    def _on_reset(self, _request, response):
        done = threading.Event()
        with self._wake:
            self._reset_request = done
            self._wake.notify_all()
        if done.wait(timeout=max(2.0, 4 * self.dt)):
            response.success, response.message = True, "reset: seq 0, ball " + self.values["initial"]
        else:
            response.success, response.message = False, "reset not done within 2 s (stepping thread busy?)"
        return response

    # --- stepping ------------------------------------------------------------------------
    def _reset_rig(self) -> None:
        """Reset the rig to the configured initial condition (caller holds the lock)."""
        self._t_offset += self.rig.t + (self.dt if self.rig.seq else 0.0)
        v = self.values
        if v["initial"] == "levitating":
            self.rig.reset(equilibrium_state(self.params), seed=int(v["seed"]),
                           command=Command(self.params.plant.E1, (0.0, 0.0), True))
        else:
            self.rig.reset(seed=int(v["seed"]))
        self._awaiting = 0
        self._answer = None
        self._answered = False

    def _take_answer(self) -> Command | None:
        """The command answering the awaited sample, or None (missing); caller holds the lock."""
        cmd = self._answer if self._answered else None
        self._answer = None
        return cmd

    def _advance(self, cmd: Command | None) -> tuple:
        """Step the rig one period with ``cmd``; returns what to publish (caller holds the lock)."""
        rig = self.rig
        rig.step(cmd, self.dt)
        self._awaiting = rig.seq
        self._answered = False
        return self._snapshot()

    def _snapshot(self) -> tuple:
        rig = self.rig
        truth = rig.truth(False) if rig.seq % int(self.values["truth_decimation"]) == 0 else None
        return rig.sample(), truth, self._t_offset + rig.t

    def _publish(self, sample, truth, t: float, stamp=None) -> None:
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=_to_time_msg(t)))
        stamp = _to_time_msg(t) if stamp is None else stamp
        msg = RawSample()
        msg.header.stamp = stamp
        msg.header.frame_id = self.values["frame_id"]
        msg.seq = sample.seq
        msg.period = sample.period
        msg.current = sample.current
        msg.hall = sample.hall
        msg.slider_position = sample.slider_position
        msg.slider_velocity = sample.slider_velocity
        msg.coil_voltage = sample.coil_voltage
        msg.slider_command = sample.slider_command
        msg.enabled = sample.enabled
        msg.flags = sample.flags
        self.sample_pub.publish(msg)
        if truth is not None:
            g = GroundTruth()
            g.header.stamp = stamp
            g.header.frame_id = msg.header.frame_id
            g.seq = truth.seq
            g.state = truth.state
            g.disturbance_force = truth.force
            g.hall_drift = truth.hall_drift
            g.resistance = truth.resistance
            g.pole_contact = truth.pole_contact
            g.on_support = truth.on_support
            self.truth_pub.publish(g)
        if t >= self._next_diag:
            self._next_diag = t + float(self.values["diagnostics_period"])
            self._publish_diagnostics(stamp, t)

    def _handle_reset_request(self) -> bool:
        """Serve a pending sim/reset (caller holds the lock); True if one was served."""
        done = self._reset_request
        if done is None:
            return False
        self._reset_request = None
        self._reset_rig()
        snap = self._snapshot()
        self._publish(*snap, stamp=None if self.mode == "lockstep" else self.get_clock().now().to_msg())
        done.set()
        self.get_logger().info("sim: reset")
        return True

    def _wait_for_peers(self) -> None:
        timeout = float(self.values["startup_timeout"])
        deadline = time.monotonic() + timeout
        while not self._stop.is_set() and time.monotonic() < deadline:
            if (self.sample_pub.get_subscription_count() > 0
                    and self.count_publishers("actuator_command") > 0):
                time.sleep(0.2)   # let the reverse direction of discovery settle
                return
            time.sleep(0.02)
        if timeout > 0 and not self._stop.is_set():
            self.get_logger().warning(
                f"sim: no raw_sample subscriber / actuator_command publisher after {timeout:g} s; "
                "starting anyway")

    def _run_lockstep(self) -> None:
        """Lockstep watchdog: sample 0 after the start gate, then a step with the held command
        whenever no answer arrived within ``command_timeout`` (the answers themselves step the
        rig in :meth:`_on_command`), and the sim/reset requests."""
        self._wait_for_peers()
        with self._wake:
            self._publish(*self._snapshot())
            self._lockstep_running = True
        while not self._stop.is_set():
            with self._wake:
                if self._handle_reset_request():
                    continue
                seq0 = self._awaiting
                deadline = time.monotonic() + float(self.values["command_timeout"])
                while (self._awaiting == seq0 and not self._stop.is_set()
                       and self._reset_request is None):
                    left = deadline - time.monotonic()
                    if left <= 0.0:
                        break
                    self._wake.wait(left)
                if self._stop.is_set():
                    break
                if self._reset_request is None and self._awaiting == seq0:
                    self._publish(*self._advance(None))   # time-out: hold, count a miss

    def _run_realtime(self) -> None:
        period_ns = int(round(self.dt * 1e9))
        with self._lock:
            snap = self._snapshot()
        self._publish(*snap, stamp=self.get_clock().now().to_msg())
        t0 = time.monotonic_ns()
        k = 0
        while not self._stop.is_set():
            k += 1
            deadline = t0 + k * period_ns
            margin_ns = int(float(self.values["spin_margin"]) * 1e9)
            now = time.monotonic_ns()
            if deadline - now > margin_ns:
                time.sleep((deadline - now - margin_ns) * 1e-9)
            while time.monotonic_ns() < deadline:
                time.sleep(0)            # short spin; releases the GIL
            if self._stop.is_set():
                break
            stamp = self.get_clock().now().to_msg()
            with self._lock:
                if self._handle_reset_request():
                    t0, k = time.monotonic_ns(), 0
                    continue
                snap = self._advance(self._take_answer())
            self._publish(*snap, stamp=stamp)
            behind = time.monotonic_ns() - (deadline + period_ns)
            if behind > 0:
                self.overruns += 1
                if behind > 100 * period_ns:   # stalled (debugger, suspend): restart the schedule
                    t0, k = time.monotonic_ns(), 0

    def _guarded(self, target):
        def run():
            try:
                target()
            except Exception as exc:  # noqa: BLE001 - report, then let the process end
                self.get_logger().error(f"sim: stepping thread failed: {type(exc).__name__}: {exc}")
                self.finished = True
        return run

    # --- diagnostics -----------------------------------------------------------------------
    def _publish_diagnostics(self, stamp, t: float) -> None:
        rig = self.rig
        faults = rig.faults()
        missing = rig.missing_commands
        level = DiagnosticStatus.OK
        message = "running"
        if missing or self.late_commands or self.overruns:
            level, message = DiagnosticStatus.WARN, "late or missing commands"
        if faults:
            level, message = DiagnosticStatus.WARN, "; ".join(faults)
        if rig.engine.pole_contact:
            level = DiagnosticStatus.ERROR
        wall = time.monotonic() - self._wall0
        values = [
            ("mode", self.mode), ("seq", str(rig.seq)), ("sim_time", f"{t:.6f}"),
            ("missing_commands", str(missing)), ("late_commands", str(self.late_commands)),
            ("stray_commands", str(self.stray_commands)), ("invalid_commands", str(rig.invalid_commands)),
            ("overruns", str(self.overruns)), ("real_time_factor", f"{t / wall:.3f}" if wall > 0 else "0"),
            ("faults", "; ".join(faults)), ("binding", rig.engine.binding),
        ]
        status = DiagnosticStatus(level=bytes([level]) if isinstance(level, int) else level,
                                  name=f"{self.get_fully_qualified_name()}: simulator", message=message,
                                  hardware_id="maglev_sim",
                                  values=[KeyValue(key=k, value=v) for k, v in values])
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = stamp
        self.diag_pub.publish(arr)

    # --- shutdown ---------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the stepping thread (called once by spin_node before destroy_node)."""
        self._stop.set()
        with self._wake:
            self._wake.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


def main(argv=None) -> int:
    """``sim`` console entry point."""
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        print_help("sim", SUMMARY, [ParamSpec(r.name, r.default, r.description, r.unit, r.low, r.high,
                                              r.choices, r.read_only) for r in all_param_rows()],
                   TOPICS)
        return 0
    return spin_node(SimNode, argv)


if __name__ == "__main__":
    sys.exit(main())
