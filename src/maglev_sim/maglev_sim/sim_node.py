"""``sim`` node: the simulated rig on the ROS graph (``ros2 run maglev_sim sim``).

Moves messages to and from :class:`maglev_sim.rig.Rig` (all numerics are in
the pure core):

- publishes ``raw_sample`` (maglev_msgs/RawSample) and ``ground_truth``
  (maglev_msgs/GroundTruth) every period, ``/clock`` (rosgraph_msgs/Clock) in
  lockstep, ``/diagnostics`` (late/missing command counts, overruns, faults);
- subscribes ``actuator_command`` (maglev_msgs/ActuatorCommand): the command
  with ``seq = k`` answers sample k and is latched at the next tick
  (docs/architecture.md);
- services ``sim/inject_disturbance`` (maglev_msgs/InjectDisturbance),
  ``sim/reset``, ``sim/reenable`` and ``sim/reset_statistics`` (std_srvs/Trigger:
  the real-time latency histograms start afresh); sensor faults are the
  parameters ``fault_current``, ``fault_h1`` .. ``fault_h4``
  (none|stuck|saturated|open), settable at run time through the parameter
  services (``ros2 param set /sim fault_h1 open``).

Between the command subscription and the rig stands the board's command
input, :class:`maglev_sim.command_link.CommandLink` (pure):

- **command watchdog** (``command_watchdog_periods``, N): a held command
  covers at most N consecutive periods without a command; at the next such
  tick the coil goes to the safe output (0 V: the ball drops onto the
  support) and the slider commands to 0. Latched as on the board: the
  samples carry ``FLAG_LINK_LOSS`` with ``enabled`` false and
  ``/diagnostics`` is ERROR until ``sim/reenable`` (then the next command is
  applied) or ``sim/reset``. Armed by the first command after start/reset.
- **link-fault injection**, seeded by ``seed``, settable at run time:
  ``sample_loss_fraction`` (a sample is not published; the command is held
  over that period, as a board does with a lost packet) and
  ``late_command_fraction`` (an arriving command misses its tick and is
  latched one period late unless a newer one came).

Clock modes (parameter ``mode``):

``lockstep``
    Sample k is published, then the stepping thread waits for the command
    with ``seq = k``; when it arrives (or after ``command_timeout`` wall
    seconds: the last command is held and a missing command counted, one
    period for the watchdog; at once when sample k was lost, since no one can
    answer it) the rig advances one period and publishes ``/clock`` and
    sample k+1. Deterministic for a given seed. Sample 0 waits (up to ``startup_timeout``) for a
    ``raw_sample`` subscriber and an ``actuator_command`` publisher.
``realtime``
    A dedicated timing thread ticks on absolute deadlines ``t0 + k dt``
    (``CLOCK_MONOTONIC``): ``time.sleep`` to ``spin_margin`` before the
    deadline, then a short spin. A command that has not arrived by the tick
    is missing (the last one is held, ``FLAG_LATE_COMMAND`` set); if it
    arrives afterwards it is counted late and dropped. Once the answer to
    sample k is in, the rig is stepped over [t_k, t_k+1] at once, so that the
    next tick only publishes (the physics is the same as stepping at the
    tick). A tick whose work ends after the next deadline is an overrun,
    and the deadlines it passed are skipped (``skipped_ticks``), never caught up:
    no backlog, and no period's work grows with lateness. While it ticks, the process' cyclic garbage collector runs only
    in the rest of a period whose work is done (:mod:`maglev_ros.slack_gc`);
    ``/diagnostics`` reports the collections, the latency (tick -> command),
    wake-up (deadline -> thread running) and work (a tick's whole work)
    histograms' p50/p99/max, since the start or the last
    ``sim/reset_statistics``. ``ground_truth`` is built and published only
    while a reader is matched (a volatile topic). A due ``/diagnostics`` is
    published after the period's work (never between a sample and its command).

Every parameter is declared with a description, unit and range and mirrored
in ``config/sim.yaml``; a bad update is rejected with the reason.

Built with ``on_sample`` (a control loop in this process: the simulated rig as
its hardware), each sample goes to ``on_sample(sample, stamp)`` in the thread
that made it, before it goes out on ``raw_sample`` for the other readers, and
the command comes back by :meth:`SimNode.answer` instead of the
``actuator_command`` subscription (the topic is still published by the
controller for observers).
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from typing import Any

import numpy as np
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
from maglev_ros.messages import fill_raw_sample
from maglev_ros.params import ParamSpec, declare_parameters
from maglev_ros.qos import CLOCK, CONTROL, CONTROL_PUB, STATUS
from maglev_ros.deferred_log import DeferredLog
from maglev_ros.run import print_help, spin_node, wants_help
from maglev_ros.slack_gc import SlackCollector

from .command_link import TRIPPED, CommandLink, LinkConfig, LinkStep
from .node_config import LINK_PARAMS, all_param_rows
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
    "services sim/inject_disturbance (maglev_msgs/InjectDisturbance), sim/reset, sim/reenable, "
    "sim/reset_statistics (std_srvs/Trigger)",
    "sensor faults: parameters fault_current, fault_h1..fault_h4 (ros2 param set)",
    "command watchdog: command_watchdog_periods; link faults: sample_loss_fraction, "
    "late_command_fraction (ros2 param set)",
)

_OPTION_NAMES = frozenset(option_fields())
_LINK_NAMES = frozenset(LINK_PARAMS)


#: realtime latency histogram: bin width (ns) and number of bins (10 µs .. 20 ms)
LATENCY_BIN_NS = 10_000
LATENCY_BINS = 2000


def _bin(ns: int) -> int:
    """The histogram bin of a delay of ``ns`` (negative: the first; beyond 20 ms: the last)."""
    return min(max(ns // LATENCY_BIN_NS, 0), LATENCY_BINS)


def _hist_stats(h: np.ndarray, name: str, qs) -> dict[str, float]:
    """``{name}_samples``, ``{name}_p<q>_us`` and ``{name}_max_us`` of a LATENCY_BIN_NS histogram
    (bin upper edges; the samples only when it is empty)."""
    n = int(h.sum())
    out = {f"{name}_samples": float(n)}
    if n == 0:
        return out
    c = np.cumsum(h)
    for q in qs:
        out[f"{name}_p{q:g}_us"] = (int(np.searchsorted(c, q / 100.0 * n)) + 1) * LATENCY_BIN_NS * 1e-3
    out[f"{name}_max_us"] = (int(np.nonzero(h)[0][-1]) + 1) * LATENCY_BIN_NS * 1e-3
    return out


def _wall_stamp() -> TimeMsg:
    """The present CLOCK_REALTIME as a stamp."""
    ns = time.time_ns()
    return TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _to_time_msg(t: float) -> TimeMsg:
    ns = int(round(t * 1e9))
    return TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class SimNode(Node):
    """The ``sim`` node (see the module docstring).

    Parameters
    ----------
    on_sample : callable or None
        ``on_sample(sample, stamp)``: each sample (a :class:`maglev_sim.rig.Sample`
        with the command link's flags) and its stamp (builtin_interfaces/Time), in
        the thread that made it; its answer comes by :meth:`answer`. None
        (default): samples go out on ``raw_sample``, answers come on
        ``actuator_command``.
    **kwargs
        rclpy ``Node`` options (``cli_args`` for node-local arguments).
    """

    def __init__(self, on_sample=None, **kwargs: Any) -> None:
        super().__init__("sim", **kwargs)
        self._on_sample = on_sample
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
        self.link = CommandLink(LinkConfig(**{k: v[k] for k in LINK_PARAMS}), int(v["seed"]))
        self._sample_lost = False       # the awaited sample was not published (injected loss)
        self._tripped_seq = -1          # first sample at the safe output of the last watchdog trip
        self._t_offset = 0.0            # published sim time = offset + rig.t (monotonic over resets)
        self._answer: Command | None = None
        self._awaiting = 0              # seq of the published sample awaiting its answer
        self._answered = False
        self._reset_request: threading.Event | None = None
        self._lockstep_running = False  # lockstep: answers step the rig in the callback
        self.late_commands = 0          # answers that arrived after their tick
        # realtime: sample tick (its scheduled time) -> arrival of the command answering it,
        # in LATENCY_BIN_NS bins (the last one: everything beyond), and the scheduled time
        # of the awaited sample's tick
        self.latency_hist = np.zeros(LATENCY_BINS + 1, dtype=np.int64)
        # realtime: deadline -> the ticking thread running (the OS's and the GIL's share of
        # the latency: what no work of ours can shorten), same bins
        self.wake_hist = np.zeros(LATENCY_BINS + 1, dtype=np.int64)
        # realtime: a tick's whole work, from the thread running to the rig stepped for the
        # next tick (before the slack work: diagnostics, collection), same bins
        self.work_hist = np.zeros(LATENCY_BINS + 1, dtype=np.int64)
        # realtime: the process' cyclic collector runs at the end of a period's work
        self.gc = SlackCollector()
        self._tick_ns = 0               # realtime: scheduled time of the last tick ...
        self._tick_seq = 0              # ... and the seq of the sample it published
        # lockstep_max_rate: (wall time, seq) the pace counts from, one tuple (read unlocked)
        self._ls_anchor = (0.0, 0)
        self.stray_commands = 0         # commands for a sample not yet published
        self.overruns = 0               # realtime: periods whose work ended after the next deadline
        self.skipped_ticks = 0          # realtime: deadlines skipped after an overrun (no catch-up)
        self._wall0 = time.monotonic()
        self._diag_counts = (0, 0, 0, 0)  # missing, held, late, overruns at the last status
        self._next_diag = 0.0
        # realtime: the due /diagnostics (building and publishing it costs ~350 µs, a third
        # of the period, once a second) waits for the end of the period's work: (stamp, t)
        self._diag_due: tuple | None = None

        self.sample_pub = self.create_publisher(RawSample, "raw_sample", CONTROL_PUB)
        self.truth_pub = self.create_publisher(GroundTruth, "ground_truth", STATUS)
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK) if self.mode == "lockstep" else None
        # the per-period messages, filled in place (maglev_ros.messages); the thread that
        # publishes is the tick's (real time) or the one holding the lock (lockstep)
        self._sample_out, self._truth_out, self._clock_out = RawSample(), GroundTruth(), Clock()
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", STATUS)
        if on_sample is None:
            self.create_subscription(ActuatorCommand, "actuator_command", self._on_command, CONTROL)
        self.create_service(InjectDisturbance, "sim/inject_disturbance", self._on_disturbance)
        self.create_service(Trigger, "sim/reset", self._on_reset)
        self.create_service(Trigger, "sim/reenable", self._on_reenable)
        self.create_service(Trigger, "sim/reset_statistics", self._on_reset_statistics)

        self._log = DeferredLog(self.get_logger(), name="sim-log")    # the stepper's log lines
        self._reset_rig()
        target = self._run_lockstep if self.mode == "lockstep" else self._run_realtime
        self._thread = threading.Thread(target=self._guarded(target), name="sim-stepper", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"sim: {self.mode}, dt = {self.dt:g} s, internal step {options.internal_step:g} s "
            f"({self.rig.engine.binding}), seed {v['seed']}, initial {v['initial']}, command "
            f"watchdog {self.link.config.command_watchdog_periods} periods")

    @property
    def ticking_thread_id(self) -> int | None:
        """``threading.get_ident()`` of the thread that ticks (steps the rig, publishes)."""
        return self._thread.ident

    # --- parameters -----------------------------------------------------------------
    def _specs(self) -> list[ParamSpec]:
        specs = []
        for row in all_param_rows():
            check = (self._option_check(row.name) if row.name in _OPTION_NAMES else
                     self._link_check(row.name) if row.name in _LINK_NAMES else None)
            specs.append(dataclasses.replace(row, check=check))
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

    def _link_check(self, name: str):
        def check(value: Any) -> str | None:
            base = getattr(self, "link", None)
            try:
                (base.config if base is not None else LinkConfig()).replace(**{name: value})
            except (ParameterError, TypeError) as exc:
                return str(exc)
            return None
        return check

    def _on_param(self, name: str, value: Any) -> None:
        if self.rig is None:
            return
        if name == "lockstep_max_rate":     # the pace counts from the change on
            self._ls_anchor = (time.monotonic(), self.rig.seq)
            return
        if name in _LINK_NAMES:
            with self._lock:
                self.link.configure(self.link.config.replace(**{name: value}))
            self.get_logger().warning(f"sim: {name} = {value!r}")
            return
        if name not in _OPTION_NAMES:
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
        self.answer(Command(float(msg.coil_voltage),
                            (float(msg.slider_velocity[0]), float(msg.slider_velocity[1])),
                            bool(msg.enable)), int(msg.seq))

    def answer(self, cmd: Command, seq: int) -> None:
        """The command ``cmd`` answering sample ``seq`` (the actuator_command callback; the
        composed control path's fast lane calls it directly)."""
        rate = self.values["lockstep_max_rate"]
        if rate > 0.0 and self._lockstep_running:
            # outside the lock: the services (inject_disturbance, parameters) take it meanwhile
            self._pace_lockstep(rate)
        with self._wake:
            if seq == self._awaiting and not self._answered:
                if self._lockstep_running:
                    # lockstep: advance right here (no thread hand-off), publish in order
                    self._publish(*self._advance(cmd))
                    self._wake.notify_all()
                else:
                    self.latency_hist[_bin(time.monotonic_ns() - self._tick_ns)] += 1
                    self._answer = cmd
                    self._answered = True
            elif seq < self._awaiting or (seq == self._awaiting and self._answered):
                self.late_commands += 1
                if not self._lockstep_running and seq < self._tick_seq:
                    # from its own sample's tick, ``tick_seq - seq`` periods before the last one
                    # (a second answer to the last tick's sample is a duplicate: not a latency)
                    self.latency_hist[_bin(time.monotonic_ns() - self._tick_ns
                                           + (self._tick_seq - seq) * int(self.dt * 1e9))] += 1
            else:
                self.stray_commands += 1

    def _on_disturbance(self, request, response):
        try:
            with self._lock:
                self.rig.request_force(int(request.kind), list(request.force), request.start_time,
                                       float(request.duration), offset=self._t_offset)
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

    def _on_reset_statistics(self, _request, response):
        """Start the latency and wake-up histograms afresh (a measurement window); the
        counters (seq, missing, late, overruns) stay cumulative."""
        with self._wake:
            n = int(self.latency_hist.sum())
            self.latency_hist[:] = 0
            self.wake_hist[:] = 0
            self.work_hist[:] = 0
            seq = int(self.rig.seq)
        response.success = True
        # the seq: a status with a later one counts from the reset on
        response.message = f"latency statistics reset at seq {seq} ({n} answers dropped from the histogram)"
        return response

    def _on_reenable(self, _request, response):
        with self._lock:
            armed = self.link.request_reenable()
            state = self.link.state
        if armed:
            response.success = True
            response.message = ("re-enable armed: the next command leaves the safe output "
                                "(command watchdog tripped -> run)")
            self.get_logger().warning("sim: re-enable requested")
        else:
            response.success = False
            response.message = f"command watchdog is {state}, not tripped: nothing to re-enable"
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
        self.link.reset(int(v["seed"]))
        self._sample_lost = False
        self._awaiting = 0
        self._answer = None
        self._answered = False

    def _pace_lockstep(self, rate: float) -> None:
        """Hold the answer to the lockstep sample ``seq`` until ``seq / rate`` wall seconds
        after the start or the last change of ``lockstep_max_rate``; without the lock."""
        wall0, seq0 = self._ls_anchor
        ahead = wall0 + (self.rig.seq - seq0) / rate - time.monotonic()
        if ahead > 0.0:
            time.sleep(ahead)

    def latency_percentiles(self, qs=(50.0, 99.0)) -> dict[str, float]:
        """Realtime: percentiles and max (µs, bin upper edges) of the sample-to-command latency,
        from the sample's scheduled tick to the command's arrival in the sim (``latency_*``),
        of the ticking thread's wake-up, from the deadline to it running (``wake_*``), and of
        a tick's whole work, from the thread running to the rig stepped for the next tick
        (``work_*``); all since the start or the last ``sim/reset_statistics``."""
        # copies under the lock: the command callback counts answers in another thread, and
        # numpy's nonzero() raises on an array that changes under it (it killed the ticking
        # thread of a 10 kHz sim whose peer answered from its own process)
        with self._lock:
            lat, wake, work = self.latency_hist.copy(), self.wake_hist.copy(), self.work_hist.copy()
        out = _hist_stats(lat, "latency", qs)
        if "latency_max_us" in out:
            # answered after the next sample's tick: too late for the period they answer
            out["late_answers"] = float(lat[int(self.dt * 1e9) // LATENCY_BIN_NS:].sum())
        out.update(_hist_stats(wake, "wake", qs))
        out.update(_hist_stats(work, "work", qs))
        return out

    def _take_answer(self) -> Command | None:
        """The command answering the awaited sample, or None (missing); caller holds the lock."""
        cmd = self._answer if self._answered else None
        self._answer = None
        return cmd

    def _advance(self, cmd: Command | None) -> tuple:
        """Step the rig one period with what the command link makes of ``cmd`` (the answer to
        the awaited sample, or None); returns what to publish (caller holds the lock)."""
        rig = self.rig
        step = self.link.step(cmd, self.dt)
        rig.step(step.command, self.dt)
        self._awaiting = rig.seq
        self._answered = False
        self._sample_lost = not step.publish
        if step.event:
            self._on_link_event(step)
        return self._snapshot(step.flags, step.publish)

    def _on_link_event(self, step: LinkStep) -> None:
        """Log a watchdog trip or re-enable (the stepper's thread: through the writer thread,
        :mod:`maglev_ros.deferred_log`) and publish /diagnostics with the next sample."""
        self._next_diag = -1.0
        if step.event == "tripped":
            self._tripped_seq = self.rig.seq
            self._log.error(f"sim: seq {self.rig.seq}: {self.link.describe()}")
        else:
            self._log.warning(f"sim: seq {self.rig.seq}: command watchdog re-enabled: "
                              "commands applied again")

    def _snapshot(self, flags: int = 0, publish: bool = True) -> tuple:
        """(sample, truth or None, sim time, extra flags, publish the sample) at the present tick.
        No truth when no reader is matched on ``ground_truth`` (volatile: a reader not matched
        yet would not get it either; building and publishing it costs ~30 µs a period)."""
        rig = self.rig
        truth = (rig.truth(False) if rig.seq % int(self.values["truth_decimation"]) == 0
                 and self.truth_pub.get_subscription_count() > 0 else None)
        return rig.sample(), truth, self._t_offset + rig.t, flags, publish

    def _publish(self, sample, truth, t: float, flags: int = 0, publish: bool = True,
                 stamp=None) -> None:
        """/clock (lockstep), raw_sample (unless lost), ground_truth, due /diagnostics."""
        if self.clock_pub is not None:           # lockstep: the sim's time, also the stamp
            clock = self._clock_out
            clock.clock = _to_time_msg(t)
            self.clock_pub.publish(clock)
            if stamp is None:
                stamp = clock.clock
        elif stamp is None:
            stamp = _to_time_msg(t)
        if publish:
            self._publish_sample(sample, flags, stamp)
        if truth is not None:
            self._publish_truth((truth, stamp))
        if t >= self._next_diag:
            self._next_diag = t + float(self.values["diagnostics_period"])
            if self.mode == "realtime":         # after the period's work (_slack_work)
                self._diag_due = (stamp, t)
            else:
                self._publish_diagnostics(stamp, t)

    def _publish_truth(self, truth_stamp: tuple) -> None:
        truth, stamp = truth_stamp
        g = self._truth_out
        g.header.stamp = stamp
        g.header.frame_id = self.values["frame_id"]
        g.seq = truth.seq
        g.state = truth.state
        g.disturbance_force = truth.force
        g.hall_drift = truth.hall_drift
        g.resistance = truth.resistance
        g.pole_contact = truth.pole_contact
        g.on_support = truth.on_support
        self.truth_pub.publish(g)

    def _slack_work(self, slack_ns: int) -> None:
        """Realtime, after a period's work, with ``slack_ns`` left before the next deadline
        (negative: behind): the due /diagnostics (once a diagnostics period, behind or not:
        an overloaded sim must report), then a due garbage collection in what is left."""
        due = self._diag_due
        if due is not None:
            self._diag_due = None
            t_ns = time.monotonic_ns()
            with self._lock:
                self._publish_diagnostics(*due)
            slack_ns -= time.monotonic_ns() - t_ns
        if self.gc.active and slack_ns > 0:
            self.gc.collect(slack_ns)     # (behind: none, as before; see SlackCollector)

    def _publish_sample(self, sample, flags: int, stamp) -> None:
        hand = self._on_sample
        if hand is not None:
            hand(dataclasses.replace(sample, flags=sample.flags | flags) if flags else sample, stamp)
        if hand is None or self.sample_pub.get_subscription_count():  # (volatile: no reader, no copy)
            msg = self._sample_out
            msg.header.stamp = stamp
            msg.header.frame_id = self.values["frame_id"]
            self.sample_pub.publish(fill_raw_sample(msg, sample, flags))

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
            if ((self._on_sample is not None or self.sample_pub.get_subscription_count() > 0)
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
        rig in :meth:`_on_command`) or at once when the awaited sample was lost (no one can
        answer it), and the sim/reset requests."""
        self._wait_for_peers()
        with self._wake:
            self._ls_anchor = (time.monotonic(), self.rig.seq)
            self._publish(*self._snapshot())
            self._lockstep_running = True
        while not self._stop.is_set():
            with self._wake:
                if self._handle_reset_request():
                    continue
                if self._sample_lost:
                    self._publish(*self._advance(None))   # lost sample: hold over its period
                    continue
                seq0 = self._awaiting
                deadline = time.monotonic() + float(self.values["command_timeout"])
                while (self._awaiting == seq0 and not self._stop.is_set()
                       and self._reset_request is None and not self._sample_lost):
                    left = deadline - time.monotonic()
                    if left <= 0.0:
                        break
                    self._wake.wait(left)
                if self._stop.is_set():
                    break
                if (self._reset_request is None and self._awaiting == seq0
                        and not self._sample_lost):
                    self._publish(*self._advance(None))   # time-out: hold, count a miss

    def _run_realtime(self) -> None:
        if self.values["gc_in_slack"]:
            self.gc.start()
        try:
            self._tick_realtime()
        finally:
            self.gc.stop()

    def _tick_realtime(self) -> None:
        period_ns = int(round(self.dt * 1e9))
        with self._lock:
            snap = self._snapshot()
        self._publish(*snap, stamp=_wall_stamp())
        ready = None      # the next tick's snapshot, stepped as soon as this tick's answer came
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
            # the wall-clock stamp (CLOCK_REALTIME: the node's clock in real time, without
            # rclpy's Clock.now() on the sample -> command path)
            stamp = _wall_stamp()
            woke = time.monotonic_ns()
            with self._lock:
                self.wake_hist[_bin(woke - deadline)] += 1
                if self._handle_reset_request():
                    t0, k, ready = time.monotonic_ns(), 0, None
                    continue
                snap = ready if ready is not None else self._advance(self._take_answer())
                ready = None
                self._tick_ns, self._tick_seq = deadline, self._awaiting
            self._publish(*snap, stamp=stamp)
            # the answer is in (the control path ran in this thread, or was quick): step the
            # rig now, off the next tick's sample -> command path; the physics is the same
            # (the answer to sample k is applied over [t_k, t_k+1] either way)
            with self._lock:
                if self._answered and self._reset_request is None:
                    ready = self._advance(self._take_answer())
            now = time.monotonic_ns()
            self.work_hist[_bin(now - woke)] += 1
            behind = now - (deadline + period_ns)
            if behind > 0:
                # the next deadline is past: no catch-up (a tick at each past deadline would
                # publish samples back to back that no answer can meet, and a late period
                # would make the next ones late too); the schedule goes on from the next
                # period boundary, the deadlines in between are skipped (the rig's time then
                # lags the wall clock by them; the sample already stepped is published next)
                self.overruns += 1
                skip = behind // period_ns + 1
                k += skip
                self.skipped_ticks += skip
            # a due /diagnostics and a due collection: in the rest of the period
            self._slack_work(t0 + (k + 1) * period_ns - now)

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
        """The simulator's status: ERROR while the command watchdog holds the safe output or the
        ball sticks to the pole face; WARN for late/missing commands and overruns since the last
        status, injected link faults and sensor faults (every applicable text, joined by '; ')."""
        rig, link = self.rig, self.link
        lc, cfg = link.counters, link.config
        faults = rig.faults()
        # ticks without a command in time (held, or at the safe output once tripped)
        missing = lc.missed_periods
        severity, texts = 0, []               # 0 OK, 1 WARN, 2 ERROR
        if link.state == TRIPPED:
            severity = 2
            texts.append(f"{link.describe()} (safe output from sample {self._tripped_seq} on)")
        # WARN about what changed since the last status (as the driver's): the totals stay in
        # the values, and a real-time sim that had a slow start is not WARN for good
        counts = (missing, rig.missing_commands, self.late_commands + lc.late_injected, self.overruns)
        new = tuple(a - b if a >= b else a for a, b in zip(counts, self._diag_counts))  # (a reset)
        self._diag_counts = counts
        if any(new):
            severity = max(severity, 1)
            texts.append(f"late or missing commands since the last status: {new[0]} periods without "
                         f"a command, {new[1]} held, {new[2]} late, {new[3]} overruns (in all "
                         f"{counts[0]}, {counts[1]}, {counts[2]}, {counts[3]})")
        injected = []
        if cfg.sample_loss_fraction > 0.0 or lc.lost_samples:
            injected.append(f"sample loss {100.0 * cfg.sample_loss_fraction:g} % "
                            f"({lc.lost_samples} samples not published)")
        if cfg.late_command_fraction > 0.0 or lc.late_injected:
            injected.append(f"late commands {100.0 * cfg.late_command_fraction:g} % "
                            f"({lc.late_injected} delayed, {lc.late_applied} latched one period late, "
                            f"{lc.superseded} superseded)")
        if injected:
            severity = max(severity, 1)
            texts.append("fault injection: " + ", ".join(injected))
        if faults:
            severity = max(severity, 1)
            texts.extend(faults)
        if rig.engine.pole_contact:
            severity = 2
        level = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)[severity]
        message = "; ".join(texts) if texts else "running"
        wall = time.monotonic() - self._wall0
        values = [
            ("mode", self.mode), ("seq", str(rig.seq)), ("sim_time", f"{t:.6f}"),
            ("missing_commands", str(missing)), ("late_commands", str(self.late_commands)),
            ("stray_commands", str(self.stray_commands)), ("invalid_commands", str(rig.invalid_commands)),
            ("overruns", str(self.overruns)), ("skipped_ticks", str(self.skipped_ticks)),
            ("real_time_factor", f"{t / wall:.3f}" if wall > 0 else "0"),
            ("gc_collections", ",".join(str(n) for n in self.gc.stats.collections)),
            ("gc_max_us", f"{self.gc.stats.max_us:.0f}"), ("gc_deferred", str(self.gc.stats.deferred)),
            *((k, f"{v:.0f}") for k, v in self.latency_percentiles().items()),
            ("faults", "; ".join(faults)), ("binding", rig.engine.binding),
            ("watchdog_state", link.state), ("command_watchdog_periods", str(cfg.command_watchdog_periods)),
            ("periods_without_command_in_a_row", str(link.missed_in_a_row)),
            ("held_commands", str(rig.missing_commands)),
            ("watchdog_trips", str(lc.trips)), ("watchdog_reenables", str(lc.reenables)),
            ("safe_output_periods", str(lc.safe_periods)),
            ("sample_loss_fraction", f"{cfg.sample_loss_fraction:g}"),
            ("lost_samples", str(lc.lost_samples)),
            ("late_command_fraction", f"{cfg.late_command_fraction:g}"),
            ("injected_late_commands", str(lc.late_injected)),
            ("late_commands_applied", str(lc.late_applied)),
            ("late_commands_superseded", str(lc.superseded)),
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
        self._log.close()


def main(argv=None) -> int:
    """``sim`` console entry point."""
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        print_help("sim", SUMMARY, all_param_rows(), TOPICS)
        return 0
    return spin_node(SimNode, argv)


if __name__ == "__main__":
    sys.exit(main())
