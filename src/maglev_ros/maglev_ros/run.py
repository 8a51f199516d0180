"""Node entry-point helpers: explicit shutdown and a ``--help`` without a graph.

rclpy processes have been seen to ignore SIGTERM and keep spinning; every
node here handles SIGINT and SIGTERM itself: the handler only sets a flag,
the spin loop checks it and the process tears the node down and exits.

Executor: the node's own choice (``executor=``), unless the environment
variable ``MAGLEV_EXECUTOR`` is ``single``, ``multi`` or ``events`` (rclpy's
experimental C++ ``EventsExecutor``); used by ``./maglev bench`` to measure
the choice (docs/performance.md). The spin loop is a ``spin_once(timeout)``
loop in the main thread for every executor: it is the only way the
``EventsExecutor`` stops on a signal (spun in a worker thread it can be
neither woken nor shut down; ``spin()`` in the main thread never returns to
Python, so SIGTERM is never seen), and for the rclpy executors it costs the
same as ``spin()`` (which is the same loop; repeated ``spin_once`` calls with
the same timeout reuse one wait generator).
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Callable, Iterable, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor

from .cpu_latency import hold_cpus_awake
from .params import ParamSpec, describe


def print_help(prog: str, summary: str, specs: Iterable[ParamSpec],
               topics: Sequence[str] = ()) -> None:
    """Print a node's usage, its topics and its declared parameters."""
    print(f"usage: {prog} [--ros-args --params-file FILE -p name:=value ...]\n")
    print(summary.strip() + "\n")
    if topics:
        print("topics and services:")
        for t in topics:
            print(f"  {t}")
        print()
    print("parameters:")
    print(describe(specs))


def wants_help(argv: Sequence[str]) -> bool:
    """True when ``--help``/``-h`` appears before ``--ros-args``."""
    args = list(argv[1:])
    if "--ros-args" in args:
        args = args[:args.index("--ros-args")]
    return "-h" in args or "--help" in args


EXECUTORS = ("single", "multi", "events")
#: environment variable: the executor a node process spins (one of EXECUTORS; the
#: graph sets it from its ``--executor``)
EXECUTOR_ENV = "MAGLEV_EXECUTOR"
#: environment variable: SCHED_FIFO priority a node process takes once it is built
RT_PRIORITY_ENV = "MAGLEV_RT_PRIORITY"
#: s: Python's GIL switch interval in a real-time process (default 5 ms)
REALTIME_SWITCH_INTERVAL = 2.0e-4


def freeze_heap() -> None:
    """Move every object alive after start-up (numpy, scipy, python-control, rclpy, the
    designs) to the collector's permanent generation: a full collection then scans only
    what the loop allocates, instead of pausing the loop for tens of milliseconds."""
    import gc

    gc.collect()
    gc.freeze()


def promote_self(priority: int | None = None) -> tuple[int, str]:
    """SCHED_FIFO ``priority`` (default: ``$MAGLEV_RT_PRIORITY``, none when unset or 0)
    for every thread of this process (DDS threads included; threads started later inherit it),
    and, once it has it, the CPUs held out of idle states slow to wake for the rest of the
    process's life (:func:`maglev_ros.cpu_latency.hold_cpus_awake`).

    Called once the node is built, right before spinning: the designs and numba
    compilation of start-up must not run at real-time priority (they would hold
    the cores). Returns ``(threads changed, message)``; never raises: without
    the permission (no root, RLIMIT_RTPRIO 0) the process stays at normal priority
    and the message says so.
    """
    if priority is None:
        text = os.environ.get(RT_PRIORITY_ENV, "").strip()
        try:
            priority = int(text) if text else 0
        except ValueError:
            return 0, f"{RT_PRIORITY_ENV} = {text!r}: expected an integer 1..99; normal scheduling"
    if priority <= 0:
        return 0, ""
    if priority > 99:
        return 0, f"{RT_PRIORITY_ENV} = {priority}: expected 1..99; normal scheduling"
    changed, error = 0, ""
    for tid in os.listdir("/proc/self/task"):
        failed = _set_fifo(int(tid), priority)
        if failed:
            error = failed
        else:
            changed += 1
    if error and not changed:
        return 0, f"SCHED_FIFO {priority} refused ({error}): normal scheduling"
    # a thread waiting for the GIL asks its holder to let go after the switch interval
    # (5 ms by default): at real-time priority the control path must not wait that long
    sys.setswitchinterval(REALTIME_SWITCH_INTERVAL)
    return changed, (f"SCHED_FIFO {priority} on {changed} threads, GIL switch interval "
                     f"{REALTIME_SWITCH_INTERVAL * 1e6:.0f} us, {hold_cpus_awake()}")


def _set_fifo(tid: int, priority: int) -> str:
    """SCHED_FIFO ``priority`` for thread ``tid`` (0: the calling one); "" or the refusal."""
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return exc.strerror or str(exc)
    return ""


def make_executor(kind: str):
    """An executor by name: ``single``, ``multi`` (2 threads) or ``events``."""
    if kind == "single":
        return SingleThreadedExecutor()
    if kind == "multi":
        from rclpy.executors import MultiThreadedExecutor
        return MultiThreadedExecutor(num_threads=2)
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    raise ValueError(f"executor = {kind!r}: expected one of {list(EXECUTORS)}")


def spin_node(make_node: Callable[[], "rclpy.node.Node"], argv: Sequence[str] | None = None,
              executor=None) -> int:
    """Create the node, spin until SIGINT/SIGTERM, then shut down cleanly.

    Returns the process exit code (0 on a requested stop, 1 when the node
    failed to start, e.g. a parameter broke its rule).
    """
    argv = list(sys.argv if argv is None else argv)
    try:
        rclpy.init(args=argv, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - RCLError: e.g. a --params-file that is not YAML
        print(f"error: {exc}".split(", at /")[0], file=sys.stderr)
        return 1
    kind = os.environ.get(EXECUTOR_ENV, "").strip()
    if kind:      # checked before the node exists: a refused switch leaves nothing behind
        try:
            executor = make_executor(kind)
        except ValueError as exc:
            print(f"error: {EXECUTOR_ENV}: {exc}", file=sys.stderr)
            rclpy.try_shutdown()
            return 1
    stop = threading.Event()

    def _on_signal(signum, _frame):
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    node = None
    code = 0
    try:
        try:
            node = make_node()
        except (ValueError, TypeError, ParameterException) as exc:
            # ParameterException: rclpy's own descriptor range check of a declared parameter
            print(f"error: {exc}", file=sys.stderr)
            return 1
        executor = executor or SingleThreadedExecutor()
        executor.add_node(node)
        _, note = promote_self()
        if note:
            node.get_logger().info(note)
        freeze_heap()
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            if getattr(node, "finished", False):
                break
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
