"""Log lines of a control loop's thread, written to the node's log by a thread of their own.

rclpy's Python logger finds its caller with :mod:`inspect` on every enabled call: it walks
the stack, resolves each frame's file (``inspect.getframeinfo``, ``os.path.realpath``), and
the first call from a source file that :mod:`inspect` has not seen yet maps every module
imported since its last look to its file. That is a fraction of a period per call, and
up to hundreds of periods for such a first call, all of it in the calling thread
(docs/performance.md, "What ships" 14). A thread that answers the board within a
period (the rig host's receive thread, the sim's stepper) therefore never calls the logger
itself: it hands the line to a :class:`DeferredLog` (an append to a deque, no system
call), whose writer thread passes it to the logger within ``interval`` s.

The writer is an ordinary thread of the process: a real-time process promotes it with
the others (:func:`maglev_ros.run.promote_self`), so that it never holds the interpreter
lock while a normal-priority process has its CPU. While it writes, the loop's thread
waits for the lock at most one switch interval, as it does for the executor's thread.
"""
from __future__ import annotations

import collections
import threading

from maglev_model.validation import check_choice, check_positive

DEBUG, INFO, WARNING, ERROR = "debug", "info", "warning", "error"
LEVELS = (DEBUG, INFO, WARNING, ERROR)


class DeferredLog:
    """Lines for ``logger`` (an rclpy logger, or any object with ``debug``, ``info``,
    ``warning`` and ``error``), written in order by a daemon thread.

    Parameters
    ----------
    logger : where the lines go.
    interval : s, the longest a line waits before its writer passes it on.
    name : the writer thread's name.
    """

    def __init__(self, logger, interval: float = 0.05, name: str = "deferred-log"):
        self.interval = check_positive("interval", interval, "s")
        self._logger = logger
        self._lines: collections.deque = collections.deque()
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # -- the loop's side: O(1), never blocks ---------------------------------------------
    def log(self, level: str, text: str) -> None:
        """Queue ``text`` at ``level`` (one of :data:`LEVELS`; another is a ``ParameterError``
        naming it)."""
        if level not in LEVELS:
            check_choice("level", level, LEVELS)
        self._lines.append((level, text))

    def debug(self, text: str) -> None:
        self._lines.append((DEBUG, text))

    def info(self, text: str) -> None:
        self._lines.append((INFO, text))

    def warning(self, text: str) -> None:
        self._lines.append((WARNING, text))

    def error(self, text: str) -> None:
        self._lines.append((ERROR, text))

    # -- the writer -------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._closing.wait(self.interval):
            self.flush()
        self.flush()

    def flush(self) -> None:
        """Write every queued line now (the writer does it every ``interval`` s)."""
        lg = self._logger
        lines = self._lines
        while lines:
            try:
                level, text = lines.popleft()
            except IndexError:          # taken by a concurrent flush
                return
            # one call site per severity: rclpy keeps one severity per call site
            if level == ERROR:
                lg.error(text)
            elif level == WARNING:
                lg.warning(text)
            elif level == INFO:
                lg.info(text)
            else:
                lg.debug(text)

    def close(self, timeout: float = 2.0) -> None:
        """Write what is queued and stop the writer (idempotent)."""
        self._closing.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        self.flush()
