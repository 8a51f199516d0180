"""``composed``: several node classes in one process and one executor (console script).

Each node stays its own node (own name, parameters, topics, services); only
the process and the executor are shared, which saves one process' CPU and,
with ``--direct``, one DDS hop of the control path::

    composed estimator controller --direct \\
        --params estimator=config/estimator.yaml --params controller=config/controller.yaml \\
        --ros-args -r __ns:=/rig1 -p use_sim_time:=true

Nodes: the names ``sim``, ``estimator``, ``controller``, ``recorder`` (the
graph's node classes) or ``module:factory`` (a Node subclass or a function
returning one). ``--params NAME=FILE`` gives a node its own parameter file
(node-local ``--ros-args --params-file``; the node class must take
``**kwargs`` or ``cli_args``), ``--param NAME:KEY:=VALUE`` one parameter of
one node (node-local ``-p``, after the file).
Arguments after ``--ros-args`` are global (namespace, ``use_sim_time``).

``--direct`` with ``sim`` too: the whole control path by calls
(:class:`ControlPath`): sample -> estimate -> command without DDS, in one
thread of its own.

``--relay`` (with ``--direct`` and ``sim``): a relay process
(:mod:`maglev_ros.relay`) writes the DDS copies for observers (the control
path's topics, the controller's status, the ground truth) while the sim's
``publish_by_relay`` is on: rclpy holds the GIL through a DDS write, so only
another process takes that work off the sim's tick. The relay is reaped at
exit and ends by itself if this process dies.

``--direct`` (estimator and controller both present): the controller's
``state_estimate`` callback is called straight from the estimator's
publish, in the same executor thread, before the estimate goes out on DDS to
the other subscribers; the controller's own ``state_estimate``
subscription is removed (it would see every estimate twice). This takes the
estimator -> controller DDS hop (serialize, wake-up, take) off the
sample -> command path. It needs the single-threaded executor (the default):
the controller's services must not run concurrently with its estimate
callback.

``--executor single|multi|events``: ``SingleThreadedExecutor`` (default), a
2-thread ``MultiThreadedExecutor`` or rclpy's experimental C++
``EventsExecutor`` (spun by a ``spin_once`` loop in the main thread, the only
way it stops on a signal). Note: with ``single`` the estimator's
``estimator/calibrate`` service blocks sample processing while it waits
(so it ends with a timeout answer); use ``multi`` without ``--direct`` when
calibrating.

SIGINT/SIGTERM set a flag; the main thread then shuts the executor down
(which wakes its wait set), calls each node's ``close()`` and destroys the
nodes: exit status 0 (1 when a node could not be built).
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
import threading
from typing import Callable, Sequence

from maglev_ros.stamps import stamp_seconds

from .spinning import install_stop_handlers, make_executor, spin_until

KNOWN = {
    "sim": "maglev_sim.sim_node:SimNode",
    "estimator": "maglev_estimator.estimator_node:EstimatorNode",
    "controller": "maglev_control.controller_node:_make_node_class()",
    "recorder": "maglev_analysis.recorder_node:Recorder",
}


def resolve(spec: str) -> Callable:
    """``name`` of :data:`KNOWN` or ``module:attr`` (``attr()`` = call it for the class)."""
    target = KNOWN.get(spec, spec)
    module_name, sep, attr = target.partition(":")
    if not sep:
        raise ValueError(f"node = {spec!r}: expected one of {sorted(KNOWN)} or module:factory")
    call = attr.endswith("()")
    attr = attr[:-2] if call else attr
    obj = getattr(importlib.import_module(module_name), attr)
    return obj() if call else obj


def _accepts_kwargs(factory: Callable) -> bool:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return False
    return any(p.kind is inspect.Parameter.VAR_KEYWORD or p.name == "cli_args"
               for p in sig.parameters.values())


def _topic_ends(name: str, suffix: str) -> bool:
    return name == suffix or name.endswith("/" + suffix)


def _hand_off(producer, topic: str, consumer, lock=None, what: str = "--direct", defer=None,
              relay=None):
    """Call ``consumer``'s ``topic`` callback from ``producer``'s ``topic`` publish, first,
    then publish on DDS for every other subscriber; the consumer's own subscription goes
    (it would see every message twice). ``lock``: held around the consumer's callback;
    ``defer``, ``relay``: see :func:`_wrap_publish`."""
    if not any(_topic_ends(p.topic_name, topic) for p in producer.publishers):
        raise ValueError(f"{what}: {producer.get_name()} publishes no {topic}")
    callback = _take_callback(consumer, topic, what)
    if lock is None:
        return _wrap_publish(producer, topic, callback, what, defer, relay)

    def locked(msg):
        with lock:
            callback(msg)
    return _wrap_publish(producer, topic, locked, what, defer, relay)


def connect_direct(estimator, controller, defer=None, relay=None) -> Callable:
    """Feed the estimator's ``state_estimate`` publications to the controller's callback
    directly, and the controller's ``controller_status`` to the estimator's (composed with
    the sim, a status delivered by DDS woke the executor thread inside the control path,
    every 10th period, and took the GIL from it). ``defer``, ``relay``: see
    :func:`_wrap_publish` (the status is relayed after its hand-off; its slack deferral is
    :class:`ControlPath`'s). Returns the estimate's ``copy`` (:func:`_wrap_publish`)."""
    copy = _hand_off(estimator, "state_estimate", controller, defer=defer, relay=relay)
    _hand_off(controller, "controller_status", estimator, relay=relay)
    return copy


def serialize_callbacks(node, lock) -> int:
    """Wrap every synchronous service and timer callback of ``node`` in ``lock``: with
    ``--direct`` and the ``sim``, the control-path thread runs the estimator's and the
    controller's sample and estimate callbacks, and the executor thread must not run
    their services and timers (mode changes, moves, the watchdog) at the same time.
    Subscriptions left on DDS only observe (counters, the last status) and are not
    wrapped: a lock taken at 1 kHz by two threads costs more than the whole step.
    Coroutines are left alone (they guard their own state). Returns the number wrapped."""
    import asyncio

    count = 0
    for entity in [*node.services, *node.timers]:
        callback = entity.callback
        if asyncio.iscoroutinefunction(callback):
            continue

        def locked(*args, _cb=callback):
            with lock:
                return _cb(*args)

        entity.callback = locked
        count += 1
    return count


class _LaneSample:
    """A rig sample as the observer's ``SampleLike``, timed by its stamp as the raw_sample
    message would be (the fast lane of :class:`ControlPath`)."""

    __slots__ = ("seq", "t", "current", "hall", "slider_position", "slider_velocity",
                 "coil_voltage", "slider_command", "enabled", "flags")

    def __init__(self, sample, flags: int, stamp) -> None:
        self.seq = sample.seq
        self.t = stamp_seconds(stamp)
        self.current = sample.current
        self.hall = sample.hall
        self.slider_position = sample.slider_position
        self.slider_velocity = sample.slider_velocity
        self.coil_voltage = sample.coil_voltage
        self.slider_command = sample.slider_command
        self.enabled = sample.enabled
        self.flags = sample.flags | flags


class ControlPath:
    """The whole control path of ``sim`` + estimator + controller by calls, in one thread.

    The sim's ``raw_sample`` publish puts the sample in a queue (then publishes it on
    DDS for the others); this object's thread takes it and runs the estimator's sample
    callback, which hands the estimate to the controller (:func:`connect_direct`), whose
    ``actuator_command`` publish calls the sim's command callback (then DDS). In lockstep
    the sim advances inside that callback and publishes the next sample, which is next
    in the queue: no DDS hop and no executor wake-up per step, and no recursion. In real
    time the chain runs in the sim's ticking thread itself (:meth:`_step`): the command
    is in the sim before the tick's publish returns.
    One re-entrant lock serialises the estimator's and the controller's callbacks between
    this thread and the executor thread (services, timers). In lockstep the sim's
    ``/clock`` sets the hosted nodes' clocks by a call too (:func:`_feed_clocks`).

    In real time while the sim's ``publish_in_slack`` is on (its :attr:`~SimNode.slack_queue`),
    what the control path publishes only for observers waits for the rest of the period,
    after the rig is stepped: the DDS copies of ``raw_sample``, ``state_estimate`` and
    ``actuator_command``, and ``controller_status`` and ``move_progress`` (built in the
    tick, published later: their DDS write is most of their cost), in order. Published from
    another thread (a service or the controller's watchdog timer, in the executor's thread)
    they go at once.

    In real time while the sim's ``fast_lane`` is on (:meth:`_fast`), the chain runs on the
    cores' own objects (the rig's sample, the observer's estimate, the controller's
    command), and the three messages are built only after the command is in the sim, for
    observers (a topic with a matched reader), then published as above.

    With a ``relay`` (:class:`maglev_ros.relay.Relay`, ``composed --relay``) and the sim's
    ``publish_by_relay`` on, those copies and the sim's ``ground_truth`` are written by the
    relay process instead (from any thread; after the hand-off, so the command is not
    later for it), in the order they were made; a relay that cannot take one (gone,
    closed) hands it back and it is published here as without one.
    """

    #: the controller's observer topics, published in the sim's slack (real time)
    DEFERRED = ("controller_status", "move_progress")
    #: the fast lane reads whether raw_sample, state_estimate and actuator_command have a
    #: reader every this many periods (~3 µs a read in the graph, three a period otherwise):
    #: a reader matched in real time gets its copies from at most this many periods on
    READER_REFRESH = 20

    def __init__(self, sim, estimator, controller, relay=None):
        import queue

        self.lock = threading.RLock()
        self._queue: "queue.SimpleQueue" = queue.SimpleQueue()
        self._stop = threading.Event()
        self.error: BaseException | None = None
        serialize_callbacks(estimator, self.lock)
        serialize_callbacks(controller, self.lock)
        self._on_sample = _take_callback(estimator, "raw_sample", "--direct (sim)")
        self.threaded = getattr(sim, "mode", "lockstep") == "lockstep"
        self.slack = None if self.threaded else getattr(sim, "slack_queue", None)
        self._sim = sim            # its publish_in_slack decides, call by call (settable)
        self._frame_id = str(getattr(sim, "values", {}).get("frame_id", ""))
        from std_msgs.msg import Header

        self._header = Header     # (the fast lane's; imported once, not per tick)
        self._ticker = getattr(sim, "ticking_thread_id", None)
        self.relay = relay
        if relay is not None:
            sim.relay = relay      # (its /diagnostics report the relay_* counters)
        defer = None if self.slack is None else self._copy_later
        relayed = None if relay is None else self._relayed_copy
        self._copy_raw = _wrap_publish(sim, "raw_sample", self._queue.put if self.threaded else self._step,
                                       "--direct (sim)", defer, relayed)
        self._copy_estimate = connect_direct(estimator, controller, defer, relayed)
        to_sim = _take_callback(sim, "actuator_command", "--direct (sim)")
        to_estimator = _take_callback(estimator, "actuator_command", "--direct (sim)")

        def command(msg):
            to_sim(msg)          # the plant first (in lockstep it steps here)
            to_estimator(msg)    # the estimator's command bookkeeping

        self._copy_command = _wrap_publish(controller, "actuator_command", command, "--direct (sim)",
                                           defer, relayed)
        self._est, self._ctl = estimator, controller
        self._readers = tuple(_publisher(node, topic, "--direct (sim)").get_subscription_count
                              for node, topic in ((sim, "raw_sample"), (estimator, "state_estimate"),
                                                  (controller, "actuator_command")))
        self._reader_counts = (0, 0, 0)
        self._lane_periods = 0
        if not self.threaded and all(hasattr(n, m) for n, m in (
                (sim, "sample_hook"), (sim, "answer"), (estimator, "step_sample"),
                (controller, "step_estimate"))):
            sim.sample_hook = self._fast     # (used while the sim's fast_lane is on)
        if self.slack is not None:
            for topic in self.DEFERRED:
                pub = _publisher(controller, topic, "--direct (sim)")
                pub.publish = self._later(pub.publish)
        if relay is not None:     # (controller_status: in its hand-off, by connect_direct)
            for node, topic in ((controller, "move_progress"), (sim, "ground_truth")):
                pub = _publisher(node, topic, "--relay")
                send = self._relayed_copy(pub)
                pub.publish = (lambda msg, _send=send, _publish=pub.publish:
                               _send(msg) or _publish(msg))
        self.clocks_fed = _feed_clocks(sim, (estimator, controller))
        # the controller's estimate watchdog counts the sim's samples (their stamps), not the
        # wall clock: a stall of the sim's ticking thread (this VM's vCPU stalls: 20-200 ms)
        # stops samples and estimates alike and is not an estimator that stopped
        self._last_sample_stamp = None     # (kept as the message has it; read at 100 Hz)
        if hasattr(controller, "sample_clock"):
            controller.sample_clock = self.last_sample_time
        self._thread = threading.Thread(target=self._run, name="control-path", daemon=True)
        if self.threaded:
            self._thread.start()

    def last_sample_time(self) -> float | None:
        """Stamp (s) of the latest sample the sim published, None before the first."""
        s = self._last_sample_stamp
        return None if s is None else stamp_seconds(s)

    def _deferring(self) -> Callable[[], bool]:
        """Whether a publish now goes to the sim's slack: called in the sim's ticking thread
        (the tick, the control path) while its ``publish_in_slack`` is on (and, with a relay,
        ``publish_by_relay`` off: the relay writes the copies then)."""
        ticker, sim, get_ident = self._ticker, self._sim, threading.get_ident
        relayed = self.relay is not None
        return lambda: (get_ident() == ticker and sim.publish_in_slack
                        and not (relayed and sim.publish_by_relay))

    def _later(self, publish):
        """``publish`` as called in the sim's ticking thread (the tick, the control path):
        queued for the sim's slack (run there under :attr:`lock`); called from another
        thread (the executor's: a service, a timer), or with ``publish_in_slack`` off: at once."""
        put = self.slack.put
        lock = self.lock
        deferring = self._deferring()

        def run(msg):
            with lock:
                publish(msg)

        def publish_later(msg):
            if deferring():
                put(run, msg)
            else:
                publish(msg)

        return publish_later

    def _copy_later(self, pub):
        """For :func:`_wrap_publish`: in the ticking thread, ``pub``'s DDS copy is queued for
        the sim's slack and taken over (True); elsewhere not (False). Whether a reader is
        matched is asked in the slack too (~1 µs)."""
        put = self.slack.put
        publish = pub.publish
        readers = pub.get_subscription_count
        deferring = self._deferring()

        def copy(msg):
            if readers():
                publish(msg)

        def later(msg) -> bool:
            if not deferring():
                return False
            put(copy, msg)
            return True

        return later

    def _relayed_copy(self, pub):
        """``send(msg)``: while the sim's ``publish_by_relay`` is on, ``msg`` goes to the
        relay's twin of ``pub`` (True); off, or a relay that hands it back: False."""
        send = self.relay.publisher(pub).publish
        sim = self._sim

        def relayed(msg) -> bool:
            return sim.publish_by_relay and send(msg)

        return relayed

    def _step(self, msg) -> None:
        """Real time: the chain right in the sim's ticking thread (no thread hand-off:
        measured, the wake-up of a second thread cost more deadlines than it saved)."""
        self._last_sample_stamp = msg.header.stamp
        if self.error is not None or self._stop.is_set():
            return
        try:
            with self.lock:
                self._on_sample(msg)
        except Exception as exc:  # noqa: BLE001 - as in _run
            self.error = exc
            print(f"composed: control path failed: {type(exc).__name__}: {exc}", file=sys.stderr,
                  flush=True)

    def _fast(self, sample, flags: int, stamp) -> None:
        """Real time, the sim's ``fast_lane``: the chain by calls on the cores' own objects,
        in the sim's ticking thread. The rig's sample goes to the estimator's observer as it
        is (with its stamp's time, as the message would give it), the observer's estimate to
        the controller's core, the command to the sim: no ROS message is built before the
        command is in. Then, for observers only, the three messages and their DDS copies (for
        a topic with a matched reader, as read every :attr:`READER_REFRESH` periods; slack and
        relay as for the messages' path), the controller's status and progress, and the
        estimator's bookkeeping."""
        self._last_sample_stamp = stamp
        if self.error is not None or self._stop.is_set():
            return
        try:
            with self.lock:
                view = _LaneSample(sample, flags, stamp)
                est = self._est.step_sample(view, sample.period)
                cmd = self._ctl.step_estimate(est)
                self._sim.answer(cmd, view.seq)
                self._est.note_command(view.seq)
                if self._lane_periods % self.READER_REFRESH == 0:
                    self._reader_counts = tuple(readers() for readers in self._readers)
                self._lane_periods += 1
                raw, estimate, command = self._reader_counts
                if raw:
                    self._copy_raw(self._sim.sample_message(sample, flags, stamp))
                if estimate or command:
                    header = self._header(stamp=stamp, frame_id=self._frame_id)
                    if estimate:
                        self._copy_estimate(self._est.estimate_message(header, est))
                    if command:
                        self._copy_command(self._ctl.command_message(header, view.seq, cmd))
                else:     # (a Header costs ~7 µs in the graph: made only for a message that goes out)
                    header = lambda: self._header(stamp=stamp, frame_id=self._frame_id)  # noqa: E731
                self._ctl.after_command(header)
                self._est.finish_sample(view, est)
        except Exception as exc:  # noqa: BLE001 - as in _run
            self.error = exc
            print(f"composed: control path failed: {type(exc).__name__}: {exc}", file=sys.stderr,
                  flush=True)

    def _run(self) -> None:
        import queue

        get = self._queue.get
        while not self._stop.is_set():
            try:
                msg = get(timeout=0.1)
            except queue.Empty:
                continue
            if msg is None:
                break
            self._last_sample_stamp = msg.header.stamp
            try:
                with self.lock:
                    self._on_sample(msg)
            except Exception as exc:  # noqa: BLE001 - report and stop the path (the sim's
                self.error = exc      # command watchdog then takes the coil to safe output)
                print(f"composed: control path failed: {type(exc).__name__}: {exc}", file=sys.stderr,
                      flush=True)
                break

    def stop(self, timeout: float = 2.0) -> None:
        """End the thread (before the nodes are destroyed)."""
        self._stop.set()
        self._queue.put(None)
        if self._thread.is_alive():
            self._thread.join(timeout)


def _feed_clocks(sim, nodes) -> int:
    """Lockstep: the sim's ``/clock`` publish sets the sim time of ``nodes`` by a call
    (their ``TimeSource.clock_callback``), and their own ``/clock`` subscriptions go:
    1000 wake-ups per simulated second of the executor thread that only contend with
    the control path for the GIL. Returns the number of nodes fed (0: nothing changed,
    e.g. real time, or an rclpy without the ``_time_source._clock_sub`` attributes)."""
    pub = next((p for p in sim.publishers if _topic_ends(p.topic_name, "clock")), None)
    if pub is None:
        return 0
    sources = []
    for node in nodes:
        ts = getattr(node, "_time_source", None)
        sub = getattr(ts, "_clock_sub", None)
        if ts is None or sub is None or not ts.ros_time_is_active:
            continue
        node.destroy_subscription(sub)
        ts._clock_sub = None
        sources.append(ts)
    if sources:
        callbacks = [ts.clock_callback for ts in sources]

        def feed(msg):
            for cb in callbacks:
                cb(msg)

        _wrap_publish(sim, "clock", feed, "--direct (sim clock)")
    return len(sources)


def _take_callback(consumer, topic: str, what: str):
    """Remove ``consumer``'s ``topic`` subscription; return its callback."""
    sub = next((s for s in consumer.subscriptions if _topic_ends(s.topic_name, topic)), None)
    if sub is None:
        raise ValueError(f"{what}: {consumer.get_name()} does not subscribe to {topic}")
    callback = sub.callback
    consumer.destroy_subscription(sub)
    return callback


def _publisher(producer, topic: str, what: str):
    pub = next((p for p in producer.publishers if _topic_ends(p.topic_name, topic)), None)
    if pub is None:
        raise ValueError(f"{what}: {producer.get_name()} publishes no {topic}")
    return pub


def _wrap_publish(producer, topic: str, first, what: str, defer=None, relay=None) -> Callable:
    """``producer``'s ``topic`` publish calls ``first(msg)``, then publishes on DDS if any
    reader is matched (the topics are volatile: a reader that is not matched yet would
    not get the message either; a Fast DDS write costs ~6 µs even with no reader, ~1 µs
    the count, and in the sim's ticking thread every µs counts). ``defer``: ``defer(pub)``
    makes ``later(msg)``, which may take the DDS publish over (queue it for later: True)
    before ``first`` runs, so that queued copies keep the order the topics were made in.
    ``relay``: ``relay(pub)`` makes ``send(msg)``, which may take it over after ``first``
    (another process writes it: True). Returns ``copy(msg)``: the
    same DDS copy without ``first``."""
    pub = _publisher(producer, topic, what)
    from rclpy.qos import DurabilityPolicy

    if pub.qos_profile.durability != DurabilityPolicy.VOLATILE:
        raise ValueError(f"{what}: {producer.get_name()}'s {topic} is not volatile "
                         "(late readers would miss what was not published)")
    publish = pub.publish
    readers = pub.get_subscription_count
    later = None if defer is None else defer(pub)
    send = None if relay is None else relay(pub)

    def now(msg):             # the DDS copy, here and now (unless the relay takes it)
        if not (send is not None and send(msg)) and readers():
            publish(msg)

    def publish_after(msg):
        queued = later is not None and later(msg)
        first(msg)
        if not queued:
            now(msg)

    def copy(msg):            # the same without the hand-off (the fast lane's)
        if not (later is not None and later(msg)):
            now(msg)

    pub.publish = publish_after
    return copy


def parse_args(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    argv = list(argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    p = argparse.ArgumentParser(prog="composed", description=__doc__.split("\n\n")[0])
    p.add_argument("nodes", nargs="+", metavar="NODE", help=f"{', '.join(KNOWN)} or module:factory")
    p.add_argument("--params", action="append", default=[], metavar="NAME=FILE",
                   help="parameter file of one node (repeatable)")
    p.add_argument("--param", action="append", default=[], metavar="NAME:KEY:=VALUE",
                   help="one parameter of one node (repeatable; after its --params file)")
    p.add_argument("--executor", choices=("single", "multi", "events"), default="single")
    p.add_argument("--direct", action="store_true",
                   help="estimator -> controller by a direct call (no DDS hop)")
    p.add_argument("--relay", action="store_true",
                   help="with --direct and sim: a relay process writes the observers' DDS copies")
    return p.parse_args(argv), ros_args


def main(argv: Sequence[str] | None = None) -> int:
    args, ros_args = parse_args(sys.argv[1:] if argv is None else argv)
    params = {}
    for item in args.params:
        name, sep, path = item.partition("=")
        if not sep:
            print(f"composed: error: --params {item!r}: expected NAME=FILE", file=sys.stderr)
            return 2
        params[name] = path
    overrides: dict[str, list[str]] = {}
    for item in args.param:
        name, sep, assignment = item.partition(":")
        if not sep or ":=" not in assignment or not assignment.partition(":=")[0]:
            print(f"composed: error: --param {item!r}: expected NAME:KEY:=VALUE", file=sys.stderr)
            return 2
        if name not in args.nodes:
            print(f"composed: error: --param {item!r}: node {name!r} is not one of {args.nodes}",
                  file=sys.stderr)
            return 2
        overrides.setdefault(name, []).append(assignment)
    if args.direct and not {"estimator", "controller"} <= set(args.nodes):
        print("composed: error: --direct needs both estimator and controller", file=sys.stderr)
        return 2
    if args.relay and not (args.direct and "sim" in args.nodes):
        print("composed: error: --relay needs --direct and the sim (it relays the control "
              "path's copies)", file=sys.stderr)
        return 2
    if args.direct and args.executor == "multi":
        print("composed: error: --direct needs a single-threaded executor (single or events)",
              file=sys.stderr)
        return 2
    try:
        factories = [(name, resolve(name)) for name in args.nodes]
    except (ValueError, ImportError, AttributeError) as exc:
        print(f"composed: error: {exc}", file=sys.stderr)
        return 2

    import rclpy

    global_args = list(ros_args)
    for name, factory in factories:
        if (name in params or name in overrides) and not _accepts_kwargs(factory):
            print(f"composed: error: node {name!r} takes no node-local arguments "
                  "(--params/--param)", file=sys.stderr)
            return 2
    rclpy.init(args=["composed", *global_args],
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = install_stop_handlers()
    nodes = {}
    path = None
    relay = None
    code = 0
    try:
        if args.direct and "sim" in args.nodes:
            # the sim last: its thread ticks from its construction on (in real time), and the
            # control path is wired right after it; built first, it ran ~700 periods without
            # a command while the estimator's and the controller's designs were made
            factories = [f for f in factories if f[0] != "sim"] + [f for f in factories if f[0] == "sim"]
        try:
            for name, factory in factories:
                local = (["--params-file", params[name]] if name in params else [])
                for assignment in overrides.get(name, []):
                    local += ["-p", assignment]
                if local:
                    nodes[name] = factory(cli_args=["--ros-args", *local])
                else:
                    nodes[name] = factory()
            if args.direct and "sim" in nodes:
                if args.relay:      # (before promote_self: it must not inherit SCHED_FIFO)
                    from maglev_ros.relay import Relay

                    sim = nodes["sim"]
                    relay = Relay(f"{sim.get_name()}_relay", sim.get_namespace())
                path = ControlPath(nodes["sim"], nodes["estimator"], nodes["controller"], relay)
            elif args.direct:
                connect_direct(nodes["estimator"], nodes["controller"])
        except (ValueError, TypeError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            code = 1
            return code
        executor = make_executor(args.executor)
        for node in nodes.values():
            executor.add_node(node)
        from maglev_ros.run import freeze_heap, promote_self

        _, note = promote_self()
        freeze_heap()
        print(f"composed: running {', '.join(nodes)}" + (" (direct)" if args.direct else "")
              + (f", relay pid {relay.process.pid}" if relay is not None else "")
              + (f", {note}" if note else ""), flush=True)
        # the events executor must be spun from the main thread (spin_once loop): from a
        # worker thread it cannot be stopped (see maglev_bringup.spinning._stop_executor)
        spin_until(executor, stop, "once" if args.executor == "events" else "spin",
                   done=lambda: (any(getattr(n, "finished", False) for n in nodes.values())
                                 or (path is not None and path.error is not None)))
        if path is not None and path.error is not None:
            code = 1
    finally:
        if path is not None:
            path.stop()
        if relay is not None:       # (what is still published goes out here, not lost)
            status = relay.close()
            if status:
                print(f"composed: relay exited with {status}", file=sys.stderr)
        for node in reversed(list(nodes.values())):
            close = getattr(node, "close", None)
            if callable(close):
                try:
                    close()
                except Exception as exc:  # noqa: BLE001 - tear the others down anyway
                    print(f"composed: close failed: {exc}", file=sys.stderr)
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
