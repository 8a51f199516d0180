"""Executors and their stopping, for the composed process and the benchmarks' node processes.

``make_executor`` (from :mod:`maglev_ros.run`): an rclpy executor by name; ``spin_until``: spin it until a
flag is set (``executor.spin()`` in a worker thread, or a ``spin_once`` loop),
then stop it in the way each executor needs; ``install_stop_handlers``:
SIGINT/SIGTERM set that flag.
"""

from __future__ import annotations

import signal
import threading

from maglev_ros.run import EXECUTORS, make_executor  # noqa: F401  (re-exported for the benchmarks)


def spin_until(executor, stop: threading.Event, spin: str = "spin",
               done=lambda: False, poll: float = 0.05) -> None:
    """Spin ``executor`` until ``stop`` is set or ``done()``.

    ``spin``: ``executor.spin()`` runs in a worker thread; the main thread
    only waits on the flag (signal handlers run there) and then calls
    ``executor.shutdown()``, which wakes the executor's wait set. ``once``:
    the main thread loops ``spin_once(timeout_sec=poll)``.
    """
    if spin == "once":
        while not stop.is_set() and not done():
            executor.spin_once(timeout_sec=poll)
        return
    worker = threading.Thread(target=_spin_quietly, args=(executor,), daemon=True)
    worker.start()
    while not stop.is_set() and not done() and worker.is_alive():
        stop.wait(poll)
    _stop_executor(executor)
    worker.join(2.0)


def _stop_executor(executor) -> None:
    """Make ``executor.spin()`` (in another thread) return.

    ``Executor.shutdown()`` wakes the wait set of the rclpy executors. The
    experimental ``EventsExecutor`` (C++) does not return from ``spin()`` on
    ``shutdown()`` (measured: hangs at ~45 % CPU, and ignores SIGTERM when
    spun in the main thread); it only wakes when its context shuts down
    (``context.on_shutdown(ex.wake)``), so for it the context is shut down.
    """
    if type(executor).__name__ == "EventsExecutor":
        import rclpy

        rclpy.try_shutdown()
        return
    try:
        executor.shutdown(timeout_sec=2.0)
    except Exception:  # noqa: BLE001 - shutting down anyway
        pass


def _spin_quietly(executor) -> None:
    try:
        executor.spin()
    except Exception:  # noqa: BLE001 - ExternalShutdownException etc. at teardown
        pass


def install_stop_handlers() -> threading.Event:
    stop = threading.Event()

    def _on_signal(_signum, _frame):
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    return stop
