"""``composed``: several nodes in one process and one executor, the control loop by calls.

Each node stays its own node (own name, parameters, topics, services,
``/diagnostics``); only the process and the executor are shared::

    composed sim estimator controller --direct \\
        --params estimator=config/estimator.yaml --params controller=config/controller.yaml \\
        --ros-args -r __ns:=/rig1

Nodes: the names ``sim``, ``driver``, ``estimator``, ``controller``,
``recorder`` (the graph's node classes) or ``module:Class`` (a Node subclass).
``--params NAME=FILE`` gives a node its own
parameter file (node-local ``--ros-args --params-file``; the node class must
take ``**kwargs`` or ``cli_args``), ``--param NAME:KEY:=VALUE`` one parameter
of one node (node-local ``-p``, after the file). Arguments after
``--ros-args`` are global (namespace, ``use_sim_time``).

``--direct`` (estimator and controller both present) runs the one control loop
(:class:`maglev_model.loop.ControlLoop`) by calls, in the thread that has the
sample, through the nodes' public methods: the estimator's
``step_sample``, the controller's ``step_estimate``, then the command to the
hardware, then each node publishes its own topics for observers
(``publish_estimate``, ``publish_command``). Nothing of a node is patched:

- with ``sim`` (:class:`RigHost`): the sim's ticking thread hands each sample
  in (``SimNode(on_sample=...)``), the command goes back by
  ``SimNode.answer``. In real time the loop runs in the ticking thread, the
  command is in before the tick's publish returns; in lockstep in this host's
  thread (the sim advances inside ``answer`` and hands the next sample in:
  a queue, not a recursion).
- with ``driver`` (:class:`RigHost` too): the driver's receive thread hands
  each board sample in (``DriverNode(on_sample=...)``), the loop runs there
  and the command datagram is sent from the same thread
  (``DriverNode.send_command``). The driver's supervision (link loss, stale
  samples, re-enable) and the board's command watchdog are the driver's.
- neither (:class:`EstimateHandOff`): samples come on ``raw_sample``; the
  estimator hands each estimate to the controller
  (``EstimatorNode(on_estimate=...)``).

The hosted estimator and controller are built with ``subscribe_inputs=False``;
the controller's estimate watchdog counts the rig's samples
(``sample_clock``). In lockstep the sim's ``/clock`` reaches them on DDS, as
any node.

``--executor single|multi|events``: ``SingleThreadedExecutor`` (default), a
2-thread ``MultiThreadedExecutor`` or rclpy's experimental C++
``EventsExecutor`` (spun by a ``spin_once`` loop in the main thread, the only
way it stops on a signal).

SIGINT/SIGTERM set a flag; the main thread then shuts the executor down
(which wakes its wait set), stops the host, calls each node's ``close()`` and
destroys the nodes: exit status 0 (1 when a node could not be built or the
loop failed).
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import queue
import sys
import threading
from typing import Any, Callable, Sequence

from maglev_model.loop import ControlLoop
from maglev_ros.run import make_executor
from maglev_ros.stamps import Stamped, stamp_seconds

from .spinning import install_stop_handlers, spin_until

KNOWN = {
    "sim": "maglev_sim.sim_node:SimNode",
    "driver": "maglev_driver.driver_node:DriverNode",
    "estimator": "maglev_estimator.estimator_node:EstimatorNode",
    "controller": "maglev_control.controller_node:ControllerNode",
    "recorder": "maglev_analysis.recorder_node:Recorder",
}
#: the nodes whose thread hands the samples in (the rig's hardware)
HARDWARE = ("sim", "driver")


def resolve(spec: str) -> Callable:
    """The node class of ``name`` in :data:`KNOWN`, or of ``module:Class``."""
    target = KNOWN.get(spec, spec)
    module_name, sep, attr = target.partition(":")
    if not sep:
        raise ValueError(f"node = {spec!r}: expected one of {sorted(KNOWN)} or module:Class")
    return getattr(importlib.import_module(module_name), attr)


def _accepts_kwargs(factory: Callable) -> bool:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return False
    return any(p.kind is inspect.Parameter.VAR_KEYWORD or p.name == "cli_args"
               for p in sig.parameters.values())


class _NodeEstimator:
    """The estimator node's stage (``EstimatorNode.step_sample``) as a loop stage."""

    __slots__ = ("node",)

    def __init__(self, node) -> None:
        self.node = node

    def update(self, time: float, period: float, sample):
        return self.node.step_sample(sample, period)


class _NodeController:
    """The controller node's stage (``step_estimate``) as a loop stage."""

    __slots__ = ("node",)

    def __init__(self, node) -> None:
        self.node = node

    def update(self, time: float, period: float, estimate):
        return self.node.step_estimate(estimate)


class _HandedIn:
    """A hardware interface over a node whose thread hands the samples in: :meth:`read`
    gives the sample handed in, :meth:`write` answers it by ``answer(seq, command)``."""

    __slots__ = ("sample", "answer")

    def __init__(self, answer: Callable[[int, Any], None]) -> None:
        self.sample = None
        self.answer = answer

    def read(self, time: float, period: float):
        return self.sample

    def write(self, time: float, period: float, command) -> None:
        self.answer(self.sample.seq, command)


class _Header:
    """The sample's header as the nodes' publishers read it (``stamp``, ``frame_id``): the
    messages are the nodes' own, filled in place, so no Header is built per sample."""

    __slots__ = ("stamp", "frame_id")

    def __init__(self, stamp, frame_id: str) -> None:
        self.stamp, self.frame_id = stamp, frame_id


class RigHost:
    """The rig hosted in one process: its hardware node (``sim`` or ``driver``), the
    estimator and the controller, the control loop run by calls on every sample.

    Build it first, then the nodes with :meth:`hardware_kwargs` and
    :meth:`stage_kwargs`, then :meth:`attach` them (the hardware node last: its
    thread hands samples in from its construction on), and :meth:`bind` the
    hardware node once the process is ready to run the loop: samples before
    that are not answered (the rig holds its start-up output).

    Parameters
    ----------
    kind : str
        ``sim`` or ``driver``.
    threaded : bool
        Run the loop in a thread of this host (the sim in lockstep: its
        ``answer`` advances the rig and hands the next sample in) rather than in
        the thread that hands the sample in.
    """

    def __init__(self, kind: str, threaded: bool = False) -> None:
        if kind not in HARDWARE:
            raise ValueError(f"kind = {kind!r}: expected one of {list(HARDWARE)}")
        self.kind = kind
        self.threaded = threaded
        self.error: BaseException | None = None
        self.loop: ControlLoop | None = None
        self._node = None           # the hardware node, once built (bind)
        self._hw: _HandedIn | None = None
        self._est = self._ctl = None
        self._frame_id = ""
        self._last_stamp: float | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)

    # -- construction --------------------------------------------------------------------
    def stage_kwargs(self, name: str) -> dict:
        """Constructor arguments of the hosted ``estimator`` or ``controller``."""
        if name == "controller":
            return {"subscribe_inputs": False, "sample_clock": self.last_sample_time}
        return {"subscribe_inputs": False}

    def hardware_kwargs(self) -> dict:
        """Constructor arguments of the hardware node: its samples come here."""
        return {"on_sample": self._on_sample}

    def attach(self, estimator, controller) -> None:
        """The stages (before the hardware node is built)."""
        self._est, self._ctl = estimator, controller
        self._hw = _HandedIn(self._answer)
        self.loop = ControlLoop(self._hw, _NodeEstimator(estimator), _NodeController(controller))
        if self.threaded:
            self._thread.start()

    def bind(self, hardware) -> None:
        """The hardware node: the loop answers its samples from now on."""
        self._node = hardware
        if self.kind == "sim":
            self._frame_id = str(hardware.values.get("frame_id", ""))
        else:
            self._frame_id = str(hardware.cfg.frame_id)

    def last_sample_time(self) -> float | None:
        """Stamp (s) of the latest sample handed in, None before the first."""
        return self._last_stamp

    # -- the loop --------------------------------------------------------------------------
    def _answer(self, seq: int, cmd) -> None:
        node = self._node
        if self.kind == "sim":
            node.answer(cmd, seq)
        else:
            node.send_command(seq, cmd.coil_voltage, cmd.slider_velocity, cmd.enable)

    def _on_sample(self, sample, stamp) -> None:
        """A sample from the hardware node's thread (sim: a rig Sample and a stamp; driver:
        a SampleSI and a stamp in ns)."""
        if self.kind == "driver":
            from builtin_interfaces.msg import Time

            sec, nsec = divmod(stamp, 1_000_000_000)
            stamp = Time(sec=sec, nanosec=nsec)
        t = stamp_seconds(stamp)
        self._last_stamp = t
        # (a sample from inside the hardware node's constructor, before bind: not answered,
        # the node holds its last command as for any missing answer)
        if self.error is not None or self._stop.is_set() or self.loop is None or self._node is None:
            return
        if self.threaded:
            self._queue.put((sample, stamp, t))
        else:
            self._cycle(sample, stamp, t)

    def _cycle(self, sample, stamp, t: float) -> None:
        """read -> update -> write, then each node publishes its own topics."""
        try:
            view = Stamped(sample, t)
            self._hw.sample = view
            loop = self.loop
            period = sample.period
            loop.read(t, period)
            cmd = loop.update(t, period)
            loop.write(t, period)
            est = loop.estimate
            header = _Header(stamp, self._frame_id)
            self._est.publish_estimate(header, est)
            self._ctl.publish_command(header, view.seq, cmd)
            self._est.note_command(view.seq)
            self._est.finish_sample(view, est)
        except Exception as exc:  # noqa: BLE001 - report and stop the loop (the hardware's
            self.error = exc      # command watchdog then takes the coil to its safe output)
            print(f"composed: control loop failed: {type(exc).__name__}: {exc}", file=sys.stderr,
                  flush=True)

    def _run(self) -> None:
        get = self._queue.get
        while not self._stop.is_set():
            try:
                item = get(timeout=0.1)
            except queue.Empty:
                continue
            if item is None or self.error is not None:
                break
            self._cycle(*item)

    def stop(self, timeout: float = 2.0) -> None:
        """End the loop (before the nodes are destroyed)."""
        self._stop.set()
        self._queue.put(None)
        if self._thread.is_alive():
            self._thread.join(timeout)


class EstimateHandOff:
    """Estimator and controller in one process without the rig: samples arrive on
    ``raw_sample``, each estimate goes to the controller by a call
    (``EstimatorNode(on_estimate=...)``), which publishes the command."""

    def __init__(self) -> None:
        self._ctl = None
        self.error: BaseException | None = None

    def estimator_kwargs(self) -> dict:
        return {"on_estimate": self._on_estimate}

    def attach(self, controller) -> None:
        self._ctl = controller

    def _on_estimate(self, header, est) -> None:
        ctl = self._ctl
        if ctl is None:
            return
        cmd = ctl.step_estimate(Stamped(est, stamp_seconds(header.stamp)))
        ctl.publish_command(header, est.seq, cmd)

    def stop(self, timeout: float = 2.0) -> None:
        pass


def parse_args(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    argv = list(argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    p = argparse.ArgumentParser(prog="composed", description=__doc__.split("\n\n")[0])
    p.add_argument("nodes", nargs="+", metavar="NODE", help=f"{', '.join(KNOWN)} or module:Class")
    p.add_argument("--params", action="append", default=[], metavar="NAME=FILE",
                   help="parameter file of one node (repeatable)")
    p.add_argument("--param", action="append", default=[], metavar="NAME:KEY:=VALUE",
                   help="one parameter of one node (repeatable; after its --params file)")
    p.add_argument("--executor", choices=("single", "multi", "events"), default="single")
    p.add_argument("--direct", action="store_true",
                   help="the control loop by calls (estimator, controller [, sim or driver])")
    return p.parse_args(argv), ros_args


def _node_mode(name: str, params: dict, overrides: dict) -> str:
    """The ``mode`` parameter the sim will have (file, then --param), for the host."""
    mode = "lockstep"
    path = params.get(name)
    if path:
        import yaml

        try:
            with open(path) as f:
                data = yaml.safe_load(f) or {}
            for section in data.values():
                mode = str(((section or {}).get("ros__parameters") or {}).get("mode", mode))
        except (OSError, yaml.YAMLError, AttributeError):
            pass
    for assignment in overrides.get(name, []):
        key, _, value = assignment.partition(":=")
        if key == "mode":
            mode = value
    return mode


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
    hardware = [n for n in args.nodes if n in HARDWARE]
    if len(hardware) > 1:
        print(f"composed: error: nodes {hardware}: expected at most one of {list(HARDWARE)}",
              file=sys.stderr)
        return 2
    try:
        factories = [(name, resolve(name)) for name in args.nodes]
    except (ValueError, ImportError, AttributeError) as exc:
        print(f"composed: error: {exc}", file=sys.stderr)
        return 2

    import rclpy

    for name, factory in factories:
        if (name in params or name in overrides) and not _accepts_kwargs(factory):
            print(f"composed: error: node {name!r} takes no node-local arguments "
                  "(--params/--param)", file=sys.stderr)
            return 2
    host: RigHost | EstimateHandOff | None = None
    if args.direct:
        if hardware:
            threaded = hardware[0] == "sim" and _node_mode("sim", params, overrides) == "lockstep"
            host = RigHost(hardware[0], threaded=threaded)
        else:
            host = EstimateHandOff()
        # the hardware node last: its thread hands samples in from its construction on
        factories = ([f for f in factories if f[0] not in HARDWARE]
                     + [f for f in factories if f[0] in HARDWARE])
    rclpy.init(args=["composed", *ros_args],
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = install_stop_handlers()
    nodes: dict[str, Any] = {}
    code = 0
    try:
        try:
            for name, factory in factories:
                kwargs: dict[str, Any] = {}
                if isinstance(host, RigHost):
                    if name in ("estimator", "controller"):
                        kwargs = host.stage_kwargs(name)
                    elif name in HARDWARE:
                        host.attach(nodes["estimator"], nodes["controller"])
                        kwargs = host.hardware_kwargs()
                elif isinstance(host, EstimateHandOff):
                    if name == "estimator":
                        kwargs = host.estimator_kwargs()
                    elif name == "controller":
                        kwargs = {"subscribe_inputs": False}
                local = (["--params-file", params[name]] if name in params else [])
                for assignment in overrides.get(name, []):
                    local += ["-p", assignment]
                if local:
                    kwargs["cli_args"] = ["--ros-args", *local]
                nodes[name] = factory(**kwargs)
            if isinstance(host, EstimateHandOff):
                host.attach(nodes["controller"])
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
        if isinstance(host, RigHost):
            # the loop answers from here on: not during the start-up's full collection
            # (tens of ms holding the GIL), which a board whose commands had begun would
            # count against its command watchdog (50 ms: tripped, until re-enabled); the
            # rig holds its start-up output until its first command
            host.bind(next(nodes[n] for n in nodes if n in HARDWARE))
        print(f"composed: running {', '.join(nodes)}" + (" (direct)" if args.direct else "")
              + (f", {note}" if note else ""), flush=True)
        # the events executor must be spun from the main thread (spin_once loop): from a
        # worker thread it cannot be stopped (see maglev_bringup.spinning._stop_executor)
        spin_until(executor, stop, "once" if args.executor == "events" else "spin",
                   done=lambda: (any(getattr(n, "finished", False) for n in nodes.values())
                                 or (host is not None and host.error is not None)))
        if host is not None and host.error is not None:
            code = 1
    finally:
        if host is not None:
            host.stop()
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
