"""``sim_rig``: the simulated rig as separate processes (console script, no launch files).

Starts ``sim``, ``estimator``, ``controller`` (``--record``/``--bag DIR``:
also ``recorder``; ``--board emulator``: the board emulator and ``driver``
on free loopback UDP ports instead of ``sim``'s direct topics), each from
``install/<pkg>/lib/<pkg>/<exe>`` with ``--ros-args --params-file
config/<node>.yaml -r __ns:=/<ns>``, in lockstep (default; ``use_sim_time``
on the sim's ``/clock``; with the emulator, whose clock is not on the graph,
the nodes keep the system clock and their wall-clock supervision is relaxed)
or real time. By default the estimator and the controller share one process
with a direct hand-off, every node runs the EventsExecutor, and in real time
the control path takes SCHED_FIFO 50 once built (``--compose``,
``--executor``, ``--rt-priority``; docs/performance.md). It keeps them running until Ctrl-C, SIGTERM or SIGHUP (or
``--duration`` wall seconds, or a node dies), then stops every one of them
(:meth:`maglev_bringup.graph.Graph.stop`: SIGINT to each child's process
group, wait, SIGTERM, SIGKILL, reap) and exits 0 (1 when a node died or
could not start, 2 on bad arguments).

Logs: one file per node in ``--log-dir`` (default
``log/sim_rig/<ns or "default">-<pid>``); ``--screen`` sends the nodes'
output to this terminal instead.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path

from .graph import (BOARDS, COMPOSE, EXECUTORS, MODES, Graph, GraphError, free_udp_ports,
                    realtime_allowed, repo_root, sim_graph, validate_namespace)

READY_LINE = "sim_rig: running"


def add_graph_arguments(parser: argparse.ArgumentParser, simulated: bool = True) -> None:
    """Options shared by ``sim_rig``, ``rig`` and ``./maglev demo``."""
    if simulated:
        parser.add_argument("--mode", choices=MODES, default="lockstep",
                            help="lockstep (deterministic, /clock from sim, use_sim_time) or realtime")
        parser.add_argument("--board", choices=("sim",) + tuple(b for b in BOARDS if b != "sim"),
                            default="sim",
                            help="sim: the sim node's topics; emulator: board emulator + driver over UDP")
    parser.add_argument("--ns", "--namespace", dest="namespace", default="", metavar="NS",
                        help="namespace of this rig's nodes and topics (several rigs side by side)")
    parser.add_argument("--config-dir", default=None, metavar="DIR",
                        help="directory of the <node>.yaml parameter files (default: config/)")
    parser.add_argument("--log-dir", default=None, metavar="DIR", help="one log file per node here")
    parser.add_argument("--screen", action="store_true", help="node output to this terminal")


#: The shipped performance choices (docs/performance.md, "What is kept"): the rig's hardware
#: node (sim or driver), the estimator and the controller in one process with the control
#: loop by calls, the EventsExecutor, and in real time SCHED_FIFO 50 for the control path
#: once the nodes are built.
DEFAULT_COMPOSE = "all"
#: ... while the recorder runs in lockstep: measured, the recorder lost 14 of 16 860 samples
#: upstream behind ``all`` even at 500 periods/s, none behind ``direct`` (docs/performance.md)
RECORDING_COMPOSE = "direct"


def compose_for(requested: str | None, mode: str, record: bool, board: str = "sim") -> str:
    """``--compose``, or the default of the run: :data:`DEFAULT_COMPOSE` (with the sim or
    with the board emulator's driver), or :data:`RECORDING_COMPOSE` when the sim's graph
    records in lockstep."""
    if requested:
        return requested
    if board == "sim" and record and mode == "lockstep":
        return RECORDING_COMPOSE
    return DEFAULT_COMPOSE


DEFAULT_EXECUTOR = "events"
REALTIME_PRIORITY = 50


def add_performance_arguments(parser: argparse.ArgumentParser, simulated: bool = True) -> None:
    """``--compose``, ``--executor``, ``--rt-priority`` (``sim_rig``, ``rig``, ``./maglev demo``)."""
    default = (f"{DEFAULT_COMPOSE}; {RECORDING_COMPOSE} when recording the sim in lockstep"
               if simulated else DEFAULT_COMPOSE)
    parser.add_argument("--compose", choices=COMPOSE, default=None if simulated else DEFAULT_COMPOSE,
                        help="separate processes, estimator+controller with a direct hand-off, or "
                             f"{'sim (or driver)' if simulated else 'driver'}+estimator+controller "
                             f"in one process with the control loop by calls (default {default})")
    parser.add_argument("--executor", choices=[e for e in EXECUTORS if e], default=DEFAULT_EXECUTOR,
                        help=f"executor of every node (default {DEFAULT_EXECUTOR})")
    parser.add_argument("--rt-priority", type=int, default=None, metavar="P",
                        help=f"SCHED_FIFO priority of the control path, 0 = none (default: "
                             f"{REALTIME_PRIORITY} in real time when permitted, else 0)")


def rt_priority_for(mode: str, requested: int | None) -> tuple[int, str]:
    """The priority to use and a note: ``requested``, or the default of ``mode``."""
    if requested is not None:
        if not 0 <= requested <= 99:
            raise ValueError(f"--rt-priority = {requested}: expected 0..99 (0 = normal scheduling)")
        if requested and not realtime_allowed():
            return 0, f"SCHED_FIFO {requested} not permitted here (no root, RLIMIT_RTPRIO 0): normal scheduling"
        return requested, ""
    if mode != "realtime":
        return 0, ""
    if not realtime_allowed():
        return 0, "SCHED_FIFO not permitted here: normal scheduling (deadlines will suffer)"
    return REALTIME_PRIORITY, ""


def default_log_dir(root: Path, prog: str, namespace: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return root / "log" / prog / f"{namespace.replace('/', '_') or 'default'}-{stamp}-{os.getpid()}"


class StopFlag:
    """SIGINT/SIGTERM/SIGHUP set a flag (handlers do nothing else)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None
        self._old = {}

    def install(self) -> "StopFlag":
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            self._old[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum, _frame) -> None:
        self.signal = signum
        self.event.set()

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


def run_graph(graph: Graph, prog: str, duration: float | None, stop: StopFlag) -> int:
    """Start ``graph``, watch it until stopped, stop it; returns the exit status."""
    try:
        graph.start()
    except (GraphError, OSError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
        graph.stop()
        return 1
    ns = f" in /{graph.namespace}" if graph.namespace else ""
    names = ", ".join(f"{c.name} ({c.pid})" for c in graph.children)
    print(f"{prog}: started {names}{ns}", flush=True)
    if graph.log_dir is not None:
        print(f"{prog}: logs in {graph.log_dir}", flush=True)
    if graph.shm_removed:
        print(f"{prog}: removed {len(graph.shm_removed)} stale Fast DDS shared-memory files", flush=True)
    print(f"{READY_LINE} (Ctrl-C to stop)", flush=True)
    code = 0
    deadline = None if duration is None else time.monotonic() + duration
    try:
        while not stop.event.is_set():
            dead = graph.check()
            if dead:
                for child in dead:
                    print(f"{prog}: {graph.describe_exit(child)}", file=sys.stderr, flush=True)
                code = 1
                break
            if deadline is not None and time.monotonic() >= deadline:
                break
            stop.event.wait(0.1)
    finally:
        why = f"signal {signal.Signals(stop.signal).name}" if stop.signal else ("a node died" if code else "done")
        print(f"{prog}: stopping ({why})", flush=True)
        codes = graph.stop()
        print(f"{prog}: stopped: " + ", ".join(f"{n} {c}" for n, c in codes.items()), flush=True)
    return code


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sim_rig", description=__doc__.split("\n\n")[0])
    add_graph_arguments(parser)
    add_performance_arguments(parser)
    parser.add_argument("--record", action="store_true", help="also start the recorder")
    parser.add_argument("--bag", default=None, metavar="DIR", help="bag directory (implies --record)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after this many wall-clock seconds")
    parser.add_argument("--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                        help="extra parameter for the sim node (repeatable)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, start nothing")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        ns = validate_namespace(args.namespace)
        extra = {}
        for item in args.sim_param:
            key, sep, value = item.partition(":=")
            if not sep or not key:
                raise ValueError(f"--sim-param {item!r}: expected NAME:=VALUE")
            extra[key] = value
        root = repo_root()
        ports = free_udp_ports(2) if args.board == "emulator" else (None, None)
        priority, note = rt_priority_for(args.mode, args.rt_priority)
        if note:
            print(f"sim_rig: {note}", file=sys.stderr)
        compose = compose_for(args.compose, args.mode, args.record or bool(args.bag), args.board)
        specs = sim_graph(args.mode, args.board, record=args.record or bool(args.bag), bag_dir=args.bag,
                          root=root, config_dir=args.config_dir, sim_parameters=extra,
                          board_port=ports[0], driver_port=ports[1], compose=compose,
                          executor=args.executor, rt_priority=priority)
    except ValueError as exc:
        print(f"sim_rig: error: {exc}", file=sys.stderr)
        return 2
    return run_entry(specs, "sim_rig", args, ns, root)


def run_entry(specs, prog: str, args: argparse.Namespace, namespace: str, root: Path) -> int:
    """The end of an entry script (``sim_rig``, ``rig``): ``--dry-run`` prints the
    commands; else the graph runs until a signal, ``--duration`` or a dead node, and
    is always stopped."""
    log_dir = None if args.screen else Path(args.log_dir or default_log_dir(root, prog, namespace))
    graph = Graph(specs, namespace=namespace, log_dir=log_dir, root=root)
    if args.dry_run:
        try:
            for cmd in graph.commands():
                print(" ".join(cmd))
        except GraphError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 1
        return 0
    stop = StopFlag().install()
    try:
        return run_graph(graph, prog, args.duration, stop)
    finally:
        graph.stop()
        stop.restore()


if __name__ == "__main__":
    sys.exit(main())
