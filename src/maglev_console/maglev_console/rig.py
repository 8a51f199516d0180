"""The console's rclpy side: an ordinary client of one rig's topics and services.

:class:`ConsoleClient` is a :class:`maglev_bringup.graph.RigClient` (its own
context, node, executor and spinning thread, at normal priority, in the
console's own process; its service calls) that keeps
only what the page shows, bounded: the plotted samples in
:class:`~maglev_console.frames.Series` (handed to the web server's frame loop,
which decimates them) and the latest controller status, move progress and
``/diagnostics`` of each node of the rig. It adds nothing to the control path:
the 1 kHz topics are read best-effort (the writers keep no history and send no
repair for it), and nothing is published.

Two executors, two threads: the RigClient's (controller status, move progress,
``/diagnostics``, the service answers: what a click waits for) and one of a
second node for the three 1 kHz readers, so that the first never queues behind
samples (docs/performance.md, "The operator's console").

Time base: the samples' header stamps (s): the sim's clock in lockstep, the
wall clock (epoch) in real time and on the real rig.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Any

from maglev_bringup.graph import RigClient, on_time_fraction
from maglev_ros.stamps import stamp_seconds

from .frames import Series

__all__ = ["ConsoleClient", "ACTIONS", "MODE_NAMES", "ActionError"]

#: ControllerStatus.MODE_* by value
MODE_NAMES = ("IDLE", "LIFTOFF", "LEVITATE", "LANDING", "ESTOP", "FAULT")

#: the page's actions -> the service each one calls (RigClient.clients key)
ACTIONS = {"liftoff": "set_mode", "land": "set_mode", "estop": "set_mode", "reset": "set_mode",
           "move": "move", "cancel": "cancel_move", "calibrate": "calibrate",
           "impulse": "inject_disturbance"}

#: s, a rig whose topics were silent this long is shown as "waiting for the rig"
CONNECTED_AGE = 1.0
#: s, wait for a service's answer (a loaded machine can take seconds; the page says so if none)
SERVICE_TIMEOUT = 10.0
#: s, a node's /diagnostics status older than this is shown as STALE
STALE_AGE = 5.0
#: s, window of the on-time fraction computed from the sim's counters
DEADLINE_WINDOW = 10.0
#: queue depth of each 1 kHz reader (best effort, keep last): a sample the console takes
#: waited at most this many periods in its queue (10 ms: half of a 20 ms frame)
SAMPLE_DEPTH = 10


class ActionError(RuntimeError):
    """A service of the rig is not there or did not answer (the page shows the text)."""


class ConsoleClient(RigClient):
    """The console's node on rig ``namespace`` (see the module docstring).

    Parameters
    ----------
    namespace : str
        The rig's namespace (``""``: none), as ``sim_rig --ns`` / ``rig --ns``.
    window : float
        s, plot history kept by each series.
    on_change : callable or None
        Called with no argument, from the ROS thread, when what the page shows of the
        controller changes (its mode, a move starting or ending, its faults, a move's
        state): the server then sends a frame at once, not at its next period. It must
        not block (the server hands the call to its event loop:
        :func:`maglev_console.server.wake_on_change`).
    """

    def __init__(self, namespace: str = "", window: float = 10.0, on_change=None):
        #: plotted series: m, A, V on the samples' stamps
        self.series = {
            "estimate": Series(("x", "y", "z"), window),
            "truth": Series(("x", "y", "z"), window),
            "coil": Series(("current", "voltage"), window),
            "slider": Series(("ys", "zs"), window),
            "reference": Series(("ys_ref", "zs_ref"), window),
        }
        self._state_lock = threading.Lock()
        self._seen = -math.inf                 # monotonic time of the last rig message
        self._controller: dict[str, Any] | None = None
        self._mode_changed: dict[str, float] | None = None
        self._move: dict[str, Any] | None = None
        self._truth: dict[str, Any] | None = None
        self._levels: dict[str, tuple[int, str, float]] = {}  # level, message, when
        self._counters: collections.deque = collections.deque()
        self._on_change = on_change
        super().__init__(namespace, use_sim_time=False, name="maglev_console", estimates=False,
                         truth=False)
        import rclpy
        from maglev_msgs.msg import GroundTruth, RawSample, StateEstimate
        from maglev_msgs.srv import Calibrate
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        # The 1 kHz topics on a node, executor and thread of their own: the RigClient's
        # executor (controller status, move progress, /diagnostics, the service answers) then
        # never waits behind samples (on one executor the status queued behind 3 kHz of them,
        # 0.4-0.56 s: docs/performance.md). Best-effort keep-last SAMPLE_DEPTH: a console that
        # falls behind takes the newest samples and drops the rest (the writers keep no history
        # and send no repair for it), so no sample waits in its queue longer than that depth.
        light = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SAMPLE_DEPTH,
                           reliability=ReliabilityPolicy.BEST_EFFORT)
        self.sample_node = rclpy.create_node(f"{self.node.get_name()}_samples",
                                             namespace=self.node.get_namespace(), context=self.context)
        self.sample_node.create_subscription(GroundTruth, "ground_truth", self._on_truth, light)
        self.sample_node.create_subscription(RawSample, "raw_sample", self._on_sample, light)
        self.sample_node.create_subscription(StateEstimate, "state_estimate", self._on_state_estimate, light)
        # the EventsExecutor, as the control path: a sample costs it less of the console's
        # CPU than the SingleThreadedExecutor's wait set (docs/performance.md)
        self._sample_executor = EventsExecutor(context=self.context)
        self._sample_executor.add_node(self.sample_node)
        self._sample_stop = threading.Event()
        self._sample_thread = threading.Thread(target=self._spin_samples, name="console-samples",
                                               daemon=True)
        self._sample_thread.start()
        self.types["Calibrate"] = Calibrate
        self.clients["calibrate"] = self.node.create_client(Calibrate, "estimator/calibrate")

    # -- the samples' thread ------------------------------------------------------
    def _spin_samples(self) -> None:
        while not self._sample_stop.is_set() and self.context.ok():
            try:
                self._sample_executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                if self._sample_stop.is_set() or not self.context.ok():
                    break
                raise

    def close(self) -> None:
        """Stop the samples' thread and node, then the RigClient's (idempotent)."""
        if not getattr(self, "_closed", True) and not self._sample_stop.is_set():
            self._sample_stop.set()
            self._sample_thread.join(timeout=5.0)
            try:
                self._sample_executor.remove_node(self.sample_node)
                self._sample_executor.shutdown(timeout_sec=1.0)
            except Exception:  # noqa: BLE001
                pass
            self.sample_node.destroy_node()
        super().close()

    # -- callbacks (ROS threads: samples on their own, the rest on RigClient's) ----
    def _on_sample(self, msg) -> None:
        self._seen = time.monotonic()
        t = stamp_seconds(msg.header.stamp)
        self.series["coil"].add(t, msg.current, msg.coil_voltage)
        self.series["slider"].add(t, msg.slider_position[0], msg.slider_position[1])

    def _on_state_estimate(self, msg) -> None:
        self._seen = time.monotonic()
        s = msg.state
        self.series["estimate"].add(stamp_seconds(msg.header.stamp), s[0], s[2], s[4])

    def _on_truth(self, msg) -> None:  # nothing kept beyond the window
        s = msg.state
        self.series["truth"].add(stamp_seconds(msg.header.stamp), s[0], s[2], s[4])
        self._truth = {"pole_contact": bool(msg.pole_contact), "on_support": bool(msg.on_support)}

    def _on_status(self, msg) -> None:
        self._seen = time.monotonic()
        self.last_status = msg
        ref = msg.slider_reference
        self.series["reference"].add(stamp_seconds(msg.header.stamp), ref[0], ref[1])
        mode = int(msg.mode)
        before = self._controller
        if before is None or before["mode"] != mode:
            # the status that changed the mode: its stamp (the controller's publication on a
            # mode request) and its arrival here, wall clock (console --measure times the
            # hops of a click with them)
            self._mode_changed = {"stamp": stamp_seconds(msg.header.stamp), "received": time.time()}
        status = {"mode": mode, "mode_changed": self._mode_changed,
                  "mode_name": MODE_NAMES[mode] if mode < len(MODE_NAMES) else msg.mode_name,
                  "levitation_law": msg.levitation_law, "servo_law": msg.servo_law,
                  "move_active": bool(msg.move_active), "move_id": int(msg.move_id),
                  "faults": list(msg.faults), "late_estimates": int(msg.late_estimates),
                  "voltage_saturated": bool(msg.voltage_saturated),
                  "current_limited": bool(msg.current_limited)}
        with self._state_lock:
            self._controller = status
        if self._on_change is not None and (before is None or any(
                before[k] != status[k] for k in ("mode", "move_active", "move_id", "faults"))):
            self._on_change()

    def _on_progress(self, msg) -> None:
        self.last_progress = msg
        move = {"move_id": int(msg.move_id), "state": int(msg.state),
                "state_name": ("RUNNING", "DONE", "CANCELLED", "ABORTED")[msg.state]
                if msg.state < 4 else str(msg.state),
                "fraction": float(msg.fraction), "time_left": float(msg.time_left),
                "position_error": [float(v) for v in msg.position_error],
                "residual_swing": [float(v) for v in msg.residual_swing], "message": msg.message}
        with self._state_lock:
            before, self._move = self._move, move
        if self._on_change is not None and (before is None or before["move_id"] != move["move_id"]
                                            or before["state"] != move["state"]):
            self._on_change()

    def _on_diagnostics(self, msg) -> None:
        super()._on_diagnostics(msg)          # keeps this rig's statuses in self.diagnostics
        now = time.monotonic()
        levels = {st.name: (st.level[0] if isinstance(st.level, bytes) else int(st.level), st.message, now)
                  for st in msg.status if st.name in self.diagnostics}
        counters = self.sim_counters()
        with self._state_lock:
            self._levels.update(levels)
            if counters is not None and self._counters and counters["seq"] < self._counters[-1][1]["seq"]:
                self._counters.clear()        # the rig restarted: its counters did too
            if counters is not None and (not self._counters or self._counters[-1][1] != counters):
                self._counters.append((time.monotonic(), counters))
                while self._counters[0][0] < self._counters[-1][0] - DEADLINE_WINDOW:
                    self._counters.popleft()

    # -- what the page shows -------------------------------------------------------
    def connected(self) -> bool:
        """The rig's topics were heard within :data:`CONNECTED_AGE`."""
        return time.monotonic() - self._seen < CONNECTED_AGE

    def deadline(self) -> dict[str, Any] | None:
        """The loop's deadline figures: the sim's counters (its latest ``/diagnostics``) and
        the fraction of commands on time over the last :data:`DEADLINE_WINDOW` s
        (:func:`maglev_bringup.graph.on_time_fraction`); None without a sim."""
        with self._state_lock:
            readings = list(self._counters)
        if not readings:
            return None
        end = readings[-1][1]
        out = dict(end)
        if len(readings) > 1:
            frac = on_time_fraction(readings[0][1], end)
            out["on_time_fraction"] = None if math.isnan(frac) else frac
            out["window_s"] = readings[-1][0] - readings[0][0]
        return out

    def snapshot(self) -> dict[str, Any]:
        """Everything but the plots, JSON-ready: connection, controller status, move progress,
        the ball's contact flags, the services that answer, ``/diagnostics`` by status name
        (``level`` 0 OK, 1 WARN, 2 ERROR, 3 STALE; ``message``; key/values) and the deadline
        figures."""
        with self._state_lock:
            status, move, truth = self._controller, self._move, self._truth
            levels = dict(self._levels)
        diagnostics = {}
        now = time.monotonic()
        for name, values in list(self.diagnostics.items()):
            level, message, when = levels.get(name, (3, "", now))
            if now - when > STALE_AGE:
                level, message = 3, f"stale: no report for {now - when:.0f} s (was: {message})"
            diagnostics[name] = {"level": level, "message": message,
                                 "values": {k: v for k, v in values.items() if not k.startswith("_")}}
        return {"namespace": "/" + self.namespace, "connected": self.connected(),
                "status": status, "move": move, "truth": truth,
                "services": {name: self.clients[service].service_is_ready()
                             for name, service in ACTIONS.items()},
                "diagnostics": diagnostics, "deadline": self.deadline()}

    # -- actions (blocking: the server runs them in a worker thread) ---------------
    def act(self, action: str, params: dict[str, Any]) -> dict[str, Any]:
        """Do one page action through its service (:data:`ACTIONS`); ``params`` already
        checked by :func:`maglev_console.server.parse_action`. Returns ``ok`` and the
        service's own ``reason`` (with the answer's other fields); raises
        :class:`ActionError` when the service is not there or does not answer."""
        service = ACTIONS[action]
        if not self.clients[service].service_is_ready():
            raise ActionError(f"{self.clients[service].srv_name} is not available "
                              f"(is the rig running in namespace /{self.namespace}?)")
        if service == "set_mode":
            request = {"liftoff": "levitate"}.get(action, action)
            r = self.set_mode(request, params.get("law", ""), timeout=SERVICE_TIMEOUT)
            answer = None if r is None else {"ok": r.success, "reason": r.reason,
                                             "mode": MODE_NAMES[r.mode] if r.mode < 6 else r.mode}
        elif action == "move":
            r = self.move(params["distance_y"], params["distance_z"], params["max_speed"], timeout=SERVICE_TIMEOUT)
            answer = None if r is None else {
                "ok": r.accepted, "reason": r.reason, "move_id": r.move_id, "duration": r.duration,
                "max_speed": r.max_speed, "cruise_time": r.cruise_time, "accel_time": r.accel_time}
        elif action == "cancel":
            r = self.call("cancel_move", self.types["Trigger"].Request(), SERVICE_TIMEOUT)
            answer = None if r is None else {"ok": r.success, "reason": r.message}
        elif action == "calibrate":
            req = self.types["Calibrate"].Request(duration=params["duration"], write=params["write"])
            r = self.call("calibrate", req, 3.0 * params["duration"] + 5.0)
            answer = None if r is None else {
                "ok": r.success, "reason": r.reason, "hall_mean": list(r.hall_mean),
                "hall_std": list(r.hall_std), "written_file": r.written_file,
                "backup_file": r.backup_file}
        else:  # impulse, now
            force = [params["force_x"], params["force_y"], params["force_z"]]
            r = self.inject(force, -1.0, params["duration"], "impulse", timeout=SERVICE_TIMEOUT)
            answer = None if r is None else {"ok": r.accepted, "reason": r.reason}
        if answer is None:
            raise ActionError(f"{self.clients[service].srv_name} did not answer")
        return answer
