"""The console's plot data, decimated on the server (no ROS here).

A :class:`Series` collects the samples of one topic as the ROS thread receives
them (up to 1 kHz) and hands them, decimated, to the web server's frame loop
(50 Hz): each frame's bucket of samples becomes at most two points per column,
the bucket's minimum and maximum in the order they occurred, at the bucket's
first and last sample times, so a peak between two frames still shows. The
server keeps the decimated points of the last ``window`` seconds for a browser
that connects later.
"""

from __future__ import annotations

import threading
import time
from typing import Sequence

import numpy as np

__all__ = ["Series", "decimate"]


def decimate(rows: np.ndarray) -> np.ndarray:
    """Min/max decimation of one bucket of samples.

    Parameters
    ----------
    rows : ndarray, shape (n, 1 + k)
        ``[t, v_1 .. v_k]`` per sample, in arrival order (``t`` in s).

    Returns
    -------
    ndarray, shape (min(n, 2), 1 + k)
        ``n <= 2``: the rows themselves. Else two rows at ``t`` of the first and the
        last sample; in each column the bucket's minimum and maximum, the one that came
        first in the first row.
    """
    rows = np.asarray(rows, dtype=float)
    if rows.shape[0] <= 2:
        return rows
    values = rows[:, 1:]
    cols = np.arange(values.shape[1])
    i_min, i_max = np.argmin(values, axis=0), np.argmax(values, axis=0)
    lo, hi = values[i_min, cols], values[i_max, cols]
    min_first = i_min <= i_max
    out = np.empty((2, rows.shape[1]))
    out[:, 0] = rows[0, 0], rows[-1, 0]
    out[0, 1:] = np.where(min_first, lo, hi)
    out[1, 1:] = np.where(min_first, hi, lo)
    return out


class Series:
    """Samples of one topic: appended by the ROS thread, decimated by the frame loop.

    Parameters
    ----------
    names : sequence of str
        Names of the value columns (the page labels its lines with them).
    window : float
        s, how much decimated history is kept for a browser that connects later.
    """

    def __init__(self, names: Sequence[str], window: float = 10.0):
        self.names = tuple(names)
        self.window = float(window)
        self._pending: list[tuple] = []
        self._lock = threading.Lock()
        self._history = np.empty((0, 1 + len(self.names)))
        #: the time went back (the rig restarted): set by :meth:`flush`, read by the frame loop
        self.restarted = False
        #: wall clock (``time.time()``, s) when the latest sample was added: the frames carry
        #: it, so that ``console --measure`` can time the hop from a sample's stamp to here
        self.last_received = float("nan")

    def add(self, t: float, *values: float) -> None:
        """One sample at ``t`` (s) with one value per column (ROS thread; O(1))."""
        with self._lock:
            self._pending.append((t, *values))
            self.last_received = time.time()

    def flush(self) -> np.ndarray:
        """The samples since the last flush, decimated (:func:`decimate`), appended to the
        history; rows ``[t, v...]``. When their time is before the history's last point
        (a restarted rig: its clock started again) the history is cleared first and
        :attr:`restarted` is set."""
        with self._lock:
            pending, self._pending = self._pending, []
        self.restarted = False
        if not pending:
            return np.empty((0, self._history.shape[1]))
        rows = np.array(pending, dtype=float)
        if self._history.shape[0] and rows[0, 0] < self._history[-1, 0]:
            self._history = self._history[:0]
            self.restarted = True
        # a restart inside this bucket: keep its part after the jump back
        back = np.flatnonzero(np.diff(rows[:, 0]) < 0)
        if back.size:
            rows = rows[back[-1] + 1:]
            self._history = self._history[:0]
            self.restarted = True
        new = decimate(rows)
        history = np.vstack([self._history, new])
        self._history = history[history[:, 0] >= history[-1, 0] - self.window]
        return new

    def history(self) -> np.ndarray:
        """The decimated points of the last ``window`` seconds, rows ``[t, v...]``."""
        return self._history.copy()
