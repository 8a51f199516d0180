"""Pure, reusable performance metrics of levitation and conveyance runs.

One implementation shared by ``./maglev analyze`` (bags) and the offline
``./maglev simulate`` runner, so both report the same numbers for the same
signal. No ROS, no plotting: numpy arrays in, floats (or small dicts) out.

Conventions
-----------
- ``t`` is a 1-D array of sample times (s), increasing; ``signal`` has the
  same length along its first axis. 2-D signals (N, k) are handled column by
  column where stated, and the result is then an array of k values.
- Windows are closed intervals ``t_start <= t <= t_end``; ``None`` means the
  start/end of the record.
- A metric that cannot be computed (empty window, never settles) returns
  ``nan`` (JSON writers turn it into ``null``).
- Deviation signals (x, y, z, ball position relative to the magnet,
  tracking error) are compared against 0 unless a baseline or reference is
  given.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "deadline_stats",
    "final_error",
    "latency_stats",
    "max_abs",
    "overshoot",
    "peak",
    "residual_swing",
    "ring_down_time",
    "rms_error",
    "sequence_gaps",
    "settling_time",
    "window",
]


def _as_arrays(signal: Any, t: Any | None) -> tuple[np.ndarray, np.ndarray | None]:
    s = np.asarray(signal, dtype=float)
    if t is None:
        return s, None
    tt = np.asarray(t, dtype=float).reshape(-1)
    if s.shape[0] != tt.shape[0]:
        raise ValueError(f"signal has {s.shape[0]} samples but t has {tt.shape[0]}: expected equal lengths")
    return s, tt


def window(t: Any, signal: Any, t_start: float | None = None,
           t_end: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(t_w, signal_w)``: the samples with ``t_start <= t <= t_end``."""
    s, tt = _as_arrays(signal, t)
    mask = np.ones(tt.shape[0], dtype=bool)
    if t_start is not None:
        mask &= tt >= t_start
    if t_end is not None:
        mask &= tt <= t_end
    return tt[mask], s[mask]


_window_fn = window  # residual_swing's argument `window` shadows the function


def _cut(signal: Any, t: Any | None, t_start: float | None, t_end: float | None):
    if t is None:
        if t_start is not None or t_end is not None:
            raise ValueError("t_start/t_end given without t: expected the time axis t")
        s = np.asarray(signal, dtype=float)
        return None, s
    return window(t, signal, t_start, t_end)


def max_abs(signal: Any, t: Any | None = None, t_start: float | None = None,
            t_end: float | None = None, baseline: float = 0.0) -> float | np.ndarray:
    """Largest ``|signal - baseline|`` in the window (per column for 2-D signals)."""
    _, s = _cut(signal, t, t_start, t_end)
    if s.shape[0] == 0:
        return math.nan if s.ndim == 1 else np.full(s.shape[1:], math.nan)
    out = np.max(np.abs(s - baseline), axis=0)
    return float(out) if np.ndim(out) == 0 else out


def peak(signal: Any, t: Any, t_start: float | None = None, t_end: float | None = None,
         baseline: float = 0.0) -> tuple[float, float]:
    """``(time, value)`` of the largest ``|signal - baseline|`` of a 1-D signal."""
    tw, s = _cut(signal, t, t_start, t_end)
    if s.shape[0] == 0:
        return math.nan, math.nan
    k = int(np.argmax(np.abs(s - baseline)))
    return float(tw[k]), float(s[k])


def settling_time(signal: Any, t: Any, tolerance: float, final: float | None = None,
                  t_start: float | None = None, t_end: float | None = None) -> float:
    """Time after ``t_start`` from which ``|signal - final| <= tolerance`` holds to the end.

    ``final`` defaults to the mean of the last 10 % of the window. Returns 0
    when the signal never leaves the band and ``nan`` when it is still
    outside at the last sample (not settled within the record).
    """
    if tolerance <= 0:
        raise ValueError(f"tolerance = {tolerance!r}: expected > 0")
    tw, s = _cut(signal, t, t_start, t_end)
    if s.shape[0] == 0:
        return math.nan
    t0 = float(tw[0]) if t_start is None else float(t_start)
    if final is None:
        n = max(1, s.shape[0] // 10)
        final = float(np.mean(s[-n:]))
    outside = np.nonzero(np.abs(s - final) > tolerance)[0]
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == s.shape[0] - 1:
        return math.nan
    return float(tw[last + 1]) - t0


def ring_down_time(signal: Any, t: Any, fraction: float = 0.1, t_start: float | None = None,
                   t_end: float | None = None, baseline: float = 0.0) -> float:
    """Time from ``t_start`` until ``|signal - baseline|`` stays below ``fraction`` of its peak.

    The peak is the largest ``|signal - baseline|`` in the window
    ``[t_start, t_end]`` (``t_start`` defaults to the first sample: pass the
    time of the disturbance). Returns the time of the first sample after
    the last one at or above ``fraction * peak``, minus ``t_start``; ``nan``
    when the swing is still above the level at the end of the window or the
    window is empty/flat. This is "brings the swing to 10 % in 0.9 s"
    (SPEC section 7) for ``fraction=0.1``.
    """
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"fraction = {fraction!r}: expected 0 < fraction < 1")
    tw, s = _cut(signal, t, t_start, t_end)
    if s.ndim != 1:
        raise ValueError("ring_down_time: expected a 1-D signal")
    if s.shape[0] == 0:
        return math.nan
    t0 = float(tw[0]) if t_start is None else float(t_start)
    dev = np.abs(s - baseline)
    top = float(np.max(dev))
    if top <= 0.0:
        return math.nan
    above = np.nonzero(dev >= fraction * top)[0]
    last = int(above[-1])
    if last == s.shape[0] - 1:
        return math.nan
    return float(tw[last + 1]) - t0


def residual_swing(t: Any, ball_rel: Any, t_end: float,
                   window: Sequence[float] = (0.5, 2.5)) -> float | np.ndarray:
    """Residual swing after a move: largest displacement about the mean in a window.

    ``ball_rel`` is the ball position relative to the magnet (m), 1-D (one
    axis) or (N, 2) for [y, z]; ``t_end`` is the planned end of the move (s);
    the window is ``[t_end + window[0], t_end + window[1]]`` (default 0.5 s
    to 2.5 s after the end). Returns ``max |ball_rel - mean(ball_rel)|``
    over the window, per column for 2-D input (m); ``nan`` when the window
    holds no sample.
    """
    if len(window) != 2 or window[1] <= window[0]:
        raise ValueError(f"window = {tuple(window)!r}: expected (start, end) with end > start")
    _, s = _window_fn(t, ball_rel, t_end + window[0], t_end + window[1])
    if s.shape[0] == 0:
        return math.nan if s.ndim == 1 else np.full(s.shape[1:], math.nan)
    out = np.max(np.abs(s - np.mean(s, axis=0)), axis=0)
    return float(out) if np.ndim(out) == 0 else out


def rms_error(signal: Any, reference: Any | float = 0.0, t: Any | None = None,
              t_start: float | None = None, t_end: float | None = None) -> float | np.ndarray:
    """Root mean square of ``signal - reference`` in the window (per column for 2-D)."""
    s = np.asarray(signal, dtype=float)
    ref = np.broadcast_to(np.asarray(reference, dtype=float), s.shape)
    _, err = _cut(s - ref, t, t_start, t_end)
    if err.shape[0] == 0:
        return math.nan if err.ndim == 1 else np.full(err.shape[1:], math.nan)
    out = np.sqrt(np.mean(err**2, axis=0))
    return float(out) if np.ndim(out) == 0 else out


def final_error(signal: Any, reference: Any | float = 0.0, t: Any | None = None,
                duration: float = 0.5) -> float | np.ndarray:
    """Mean of ``signal - reference`` over the last ``duration`` seconds (signed).

    Without ``t`` the last sample alone is used.
    """
    s = np.asarray(signal, dtype=float)
    ref = np.broadcast_to(np.asarray(reference, dtype=float), s.shape)
    err = s - ref
    if err.shape[0] == 0:
        return math.nan if err.ndim == 1 else np.full(err.shape[1:], math.nan)
    if t is None:
        out = err[-1]
    else:
        tt = np.asarray(t, dtype=float)
        out = np.mean(err[tt >= tt[-1] - duration], axis=0)
    return float(out) if np.ndim(out) == 0 else np.asarray(out)


def overshoot(signal: Any, target: float, start: float, t: Any | None = None,
              t_start: float | None = None, t_end: float | None = None) -> float:
    """Overshoot beyond ``target`` as a fraction of the step ``target - start`` (>= 0)."""
    _, s = _cut(signal, t, t_start, t_end)
    step = target - start
    if s.shape[0] == 0 or step == 0:
        return math.nan
    beyond = (s - target) / step
    return float(max(0.0, np.max(beyond)))


# ----------------------------------------------------------------------------
# deadlines


def sequence_gaps(seq: Any) -> dict[str, int]:
    """Count missing, duplicated and out-of-order sequence numbers of one stream.

    ``seq`` in arrival order. ``missing`` counts the indices absent between
    the first and the largest seq received.
    """
    q = np.asarray(seq, dtype=np.int64).reshape(-1)
    if q.size == 0:
        return {"received": 0, "first": -1, "last": -1, "missing": 0,
                "duplicates": 0, "out_of_order": 0}
    unique = np.unique(q)
    span = int(unique[-1] - unique[0] + 1)
    return {
        "received": int(q.size),
        "first": int(unique[0]),
        "last": int(unique[-1]),
        "missing": span - int(unique.size),
        "duplicates": int(q.size - unique.size),
        "out_of_order": int(np.count_nonzero(np.diff(q) < 0)),
    }


def latency_stats(latency: Any, deadline: float | None = None) -> dict[str, float]:
    """Summary of latencies (s): mean, median, p99, max and, with a deadline, misses.

    ``deadline_misses`` counts latencies above ``deadline``.
    """
    d = np.asarray(latency, dtype=float).reshape(-1)
    d = d[np.isfinite(d)]
    if d.size == 0:
        out = {"count": 0, "mean": math.nan, "median": math.nan, "p99": math.nan, "max": math.nan}
        if deadline is not None:
            out["deadline"] = float(deadline)
            out["deadline_misses"] = 0
        return out
    out = {
        "count": int(d.size),
        "mean": float(np.mean(d)),
        "median": float(np.median(d)),
        "p99": float(np.percentile(d, 99)),
        "max": float(np.max(d)),
    }
    if deadline is not None:
        out["deadline"] = float(deadline)
        out["deadline_misses"] = int(np.count_nonzero(d > deadline))
    return out


def deadline_stats(sample_seq: Any, sample_stamp: Any, command_seq: Any, command_receive: Any,
                   period: float) -> dict[str, Any]:
    """Deadline statistics of the control loop from one run.

    ``sample_seq``/``sample_stamp`` (s): the RawSample stream (header stamps);
    ``command_seq``/``command_receive`` (s): the ActuatorCommand stream and
    the time each was received (bag receive time, same clock as the stamps).
    The latency of a command is its receive time minus the stamp of the
    sample it answers; the deadline is one ``period`` (the command must be
    there for the next tick). Commands that answer no recorded sample are
    ignored; samples with no command count as ``unanswered``.
    """
    sq = np.asarray(sample_seq, dtype=np.int64)
    st = np.asarray(sample_stamp, dtype=float)
    cq = np.asarray(command_seq, dtype=np.int64)
    cr = np.asarray(command_receive, dtype=float)
    stamp_of = dict(zip(sq.tolist(), st.tolist()))
    lat = [r - stamp_of[q] for q, r in zip(cq.tolist(), cr.tolist()) if q in stamp_of]
    answered = set(cq.tolist())
    return {
        "samples": sequence_gaps(sq),
        "commands": sequence_gaps(cq),
        "unanswered": int(sum(1 for q in set(sq.tolist()) if q not in answered)),
        "latency": latency_stats(lat, deadline=period),
    }
