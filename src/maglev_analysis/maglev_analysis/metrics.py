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

:func:`run_summary` is the summary of one whole run (max |x|, pole contact,
settling, ring-down per impulse, residual swing, estimation error, final
error) from its histories and events: the one definition behind
``./maglev simulate`` (``maglev_bringup.offline.compute_metrics``),
``./maglev demo`` and ``./maglev analyze`` (``maglev_analysis.report``).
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
    "run_summary",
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


def moving_average(signal: Any, t: Any, window: float) -> np.ndarray:
    """Trailing mean of ``signal`` over ``window`` seconds (uniform sampling: ``t``'s median
    step), same length; the first ``window`` s average what there is so far."""
    s = np.asarray(signal, dtype=float)
    t = np.asarray(t, dtype=float)
    if s.size < 2:
        return s.copy()
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(window / dt))) if dt > 0 else 1
    c = np.concatenate(([0.0], np.cumsum(s)))
    k = np.arange(1, s.size + 1)
    lo = np.maximum(k - n, 0)
    return (c[k] - c[lo]) / (k - lo)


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
# the summary of a run

#: maglev_msgs/ControllerStatus MODE_LEVITATE
_MODE_LEVITATE = 2
#: maglev_msgs/RawSample FLAG_POLE_CONTACT
_FLAG_POLE_CONTACT = 2
# indices in the 11-state [x, x_dot, y, y_dot, z, z_dot, i, ys, ys_dot, zs, zs_dot]
# and in the 9-state estimate [x, x_dot, y, y_dot, z, z_dot, i, ys_dot, zs_dot]
_SX, _SY, _SZ, _SYS, _SZS = 0, 2, 4, 7, 9
_EX, _EY, _EZ = 0, 2, 4


def steady_estimation_error(t: Any, state: Any, estimate: Any | None, t_start: float,
                            t_end: float) -> dict[str, float | None]:
    """Mean estimation error per axis over ``[t_start, t_end]`` (the estimate's bias).

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times (s).
    state : array_like, shape (N, 11)
        True state, simulator layout (see :func:`run_summary`).
    estimate : array_like, shape (N, 9), or None
        ``x_k|k``, estimator layout; ``nan`` rows have no estimate.
    t_start, t_end : float
        The window (s).

    Returns
    -------
    dict
        ``{x, y, z}``: mean of estimate minus state (m) over the window's
        samples with a finite estimate; None for an axis without one (or
        without ``estimate``).
    """
    out: dict[str, float | None] = {"x": None, "y": None, "z": None}
    if estimate is None:
        return out
    t = np.asarray(t, dtype=float)
    state, estimate = np.asarray(state, dtype=float), np.asarray(estimate, dtype=float)
    sel = (t >= t_start - 1e-9) & (t <= t_end + 1e-9)
    for name, si, ei in (("x", _SX, _EX), ("y", _SY, _EY), ("z", _SZ, _EZ)):
        err = estimate[sel, ei] - state[sel, si]
        ok = np.isfinite(err)
        if ok.any():
            out[name] = float(np.mean(err[ok]))
    return out


def _by_axis(value: Any, names: str) -> dict[str, float]:
    v = np.atleast_1d(np.asarray(value, dtype=float))
    return {n: float(v[k]) for k, n in enumerate(names)}


def run_summary(t: Any, state: Any, estimate: Any | None, mode: Any, flags: Any | None,
                events: Sequence[Any], moves: Sequence[dict], requests: Sequence[Sequence[Any]], *,
                pole_contacts: int = 0, settling_tolerance: float = 5.0e-5,
                ring_fraction: float = 0.1, ring_window: float = 3.5,
                swing_window: Sequence[float] = (0.5, 2.5),
                impulse_swing_window: Sequence[float] = (2.0, 3.0),
                final_window: float = 0.5, steady_window: float = 60.0) -> dict[str, Any]:
    """Summary metrics of one levitation/conveyance run (pure).

    The one definition of the run summary: the offline runner
    (``maglev_bringup.offline.compute_metrics``, ``./maglev simulate``), the
    demo (from the ground truth it records) and the bag report
    (``maglev_analysis.report.summary_metrics``, ``./maglev analyze``) all
    call it, so they report the same numbers for the same run.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times (s), increasing.
    state : array_like, shape (N, 11)
        The state the metrics are taken from, in the simulator's layout
        ``[x, x_dot, y, y_dot, z, z_dot, i, ys, ys_dot, zs, zs_dot]`` (m, m/s,
        A): the ground truth, or on the real rig the estimate mapped to that
        layout.
    estimate : array_like, shape (N, 9), or None
        The estimator's ``x_k|k`` (deviations, ``[x, x_dot, y, y_dot, z,
        z_dot, i, ys_dot, zs_dot]``), compared with ``state`` for the
        estimation error; ``nan`` rows are samples without an estimate.
        None: no estimate to compare (or no truth to compare it with).
    mode : array_like of int, shape (N,)
        Controller mode after each sample (``maglev_msgs/ControllerStatus``
        ``MODE_*``; 2 = LEVITATE).
    flags : array_like of int, shape (N,), or None
        ``maglev_msgs/RawSample`` flags of each sample (bit 2 = pole
        contact). None: pole contact unknown.
    events : sequence
        The run's events, each with ``.t`` (s), ``.action`` (``levitate``,
        ``land``, ``force``, ``move``, ``sensor_fault``, ...) and ``.args``
        (a mapping; ``force`` events: ``kind`` (impulse/step/clear, default
        impulse) and ``force`` [3] (N)).
    moves : sequence of dict
        One dict per move request: ``accepted`` (bool), ``t`` (s, request
        time), ``planned_end`` (s), ``distance`` ``[y, z]`` (m; may be absent
        when unknown).
    requests : sequence of tuple
        Mode requests ``(t, request, accepted, reason)``.
    pole_contacts : int, optional
        Pole-face contacts counted by the simulator's engine (between
        samples too); any counts as a touch.
    settling_tolerance : float, optional
        Band of the settling time (m). Default 5e-5 (0.05 mm).
    ring_fraction : float, optional
        Ring-down level as a fraction of the swing's peak, in (0, 1).
        Default 0.1.
    ring_window : float, optional
        Longest ring-down window after an impulse (s). Default 3.5.
    swing_window : (float, float), optional
        Residual-swing window after the planned end of the last move (s);
        its end also bounds the final-error window. Default (0.5, 2.5).
    impulse_swing_window : (float, float), optional
        Residual-swing window after the last impulse, without a move (s).
        Default (2.0, 3.0).
    final_window : float, optional
        Averaging window of the final error (s). Default 0.5.
    steady_window : float, optional
        Window of the steady estimation error at the end of levitation (s).
        Default 60 (the last minute, long drift runs).

    Returns
    -------
    dict
        Levitating means from the first LEVITATE sample to the first accepted
        ``land``/``estop`` request after it (or the end of the record). An
        event boundary is any event but ``sensor_fault``, or a landing.
        ``nan`` marks a metric that cannot be computed (nothing levitating,
        empty window, never settled), None one that does not apply (JSON
        writers write both as null). Keys, in order:

        ``levitating_from_s``, ``levitating_until_s`` : float
            The levitating window (s).
        ``max_abs_x_m`` : float
            Largest ``|x|`` while levitating (m); likewise ``max_abs_y_m``,
            ``max_abs_z_m`` (m).
        ``max_abs_x_mean_1s_m`` : float
            Largest ``|x|`` of the 1 s trailing moving average while levitating,
            from 1 s after the start (m): the gap's drift (Figs 6.9, 6.10).
        ``touched_pole_face`` : bool or None
            Some sample carries the pole-contact flag, or the engine counted
            a contact; None when ``flags`` is None.
        ``settling_time_s`` : float
            Vertical settling after the first accepted levitate request
            (lift-off) or, without one, after the first impulse: time (s)
            from it until ``|x - final| <= settling_tolerance`` holds up to
            the next event boundary (or the end of levitation), ``final``
            being the mean of that window's last 10 %. ``nan`` when still
            outside the band at the window's end.
        ``settling_tolerance_m`` : float
            ``settling_tolerance`` (m).
        ``ring_down`` : list of dict
            Per impulse (``force`` event of kind impulse): ``t`` (s),
            ``window_end`` (s: the next event boundary, ``t +
            ring_window`` or the end of levitation, whichever is first),
            and per horizontal axis with a force component ``y``/``z``: the
            time (s) from the impulse until ``|y - baseline|`` stays below
            ``ring_fraction`` of its peak in the window (``nan``: still
            ringing at the window's end; None: no force on that axis), with
            the peak ``peak_y_m``/``peak_z_m`` (m). ``baseline``: the mean
            over the 0.2 s before the impulse.
        ``ring_down_time_s`` : dict
            ``{y, z}``: the largest ring-down time over the impulses (s);
            ``nan`` when some impulse is still ringing, None when no impulse
            pushed that axis.
        ``ring_down_fraction`` : float
            ``ring_fraction``.
        ``residual_swing_after`` : str or None
            ``"move"``, ``"impulse"`` or None: what the residual swing is
            measured after.
        ``residual_swing_m`` : dict
            ``{y, z}``: largest ``|y - mean(y)|`` (m) over ``swing_window``
            after the planned end of the last accepted move or, without a
            move, over ``impulse_swing_window`` after the last impulse
            (``nan`` without either).
        ``rms_estimation_error_m`` : dict
            ``{x, y, z}``: root mean square of estimate minus ``state`` (m)
            over the levitating samples whose estimate of that axis is
            finite; None for an axis without such a sample (or without
            ``estimate``).
        ``steady_estimation_error_m`` : dict
            ``{x, y, z}``: mean of estimate minus ``state`` (m, signed: the
            estimate's bias) over the last ``steady_window`` of levitation
            (all of it when shorter), samples with a finite estimate; None
            as for ``rms_estimation_error_m``.
        ``final_position_error_axes_m`` : dict
            After a move ``{y, z}``: ``|slider travel - requested
            distance|`` (m), travel measured from the sample of the move
            request, mean over the last ``final_window`` of the move's settle
            window (up to ``swing_window[1]`` after its planned end, before
            the levitation controller takes the slider back, and not past the
            end of levitation). Without a move ``{x}``: ``|x|`` (m), mean over
            the last ``final_window`` while levitating. Absent when it cannot
            be computed.
        ``final_position_error_m`` : float
            The norm over the axes of ``final_position_error_axes_m`` (m);
            ``nan`` when it cannot be computed (no levitation; a move whose
            distance is unknown).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    state = np.asarray(state, dtype=float)
    mode = np.asarray(mode)
    n = t.size
    if state.shape != (n, 11):
        raise ValueError(f"state shape = {state.shape}: expected ({n}, 11), one row per sample of t")
    if mode.shape != (n,):
        raise ValueError(f"mode shape = {mode.shape}: expected ({n},), one per sample of t")
    if estimate is not None:
        estimate = np.asarray(estimate, dtype=float)
        if estimate.shape != (n, 9):
            raise ValueError(f"estimate shape = {estimate.shape}: expected ({n}, 9) or None")
    if flags is not None:
        flags = np.asarray(flags)
        if flags.shape != (n,):
            raise ValueError(f"flags shape = {flags.shape}: expected ({n},) or None")

    x, y, z = state[:, _SX], state[:, _SY], state[:, _SZ]
    end = float(t[-1]) if n else 0.0
    lev = np.nonzero(mode == _MODE_LEVITATE)[0]
    land_t = [r[0] for r in requests if r[1] in ("land", "estop") and r[2]]
    has_lev = lev.size > 0
    if has_lev:
        lev_start = float(t[lev[0]])
        lev_end = min([end] + [lt for lt in land_t if lt >= lev_start])
    else:
        lev_start = lev_end = math.nan
    out: dict[str, Any] = {"levitating_from_s": lev_start, "levitating_until_s": lev_end}
    out["max_abs_x_m"] = max_abs(x, t, lev_start, lev_end) if has_lev else math.nan
    if flags is None:
        out["touched_pole_face"] = None
    else:
        out["touched_pole_face"] = bool(np.any(flags & _FLAG_POLE_CONTACT) or pole_contacts > 0)
    out["max_abs_x_mean_1s_m"] = (max_abs(moving_average(x, t, 1.0), t, lev_start + 1.0, lev_end)
                                  if has_lev and lev_end - lev_start >= 1.0 else math.nan)
    out["max_abs_y_m"] = max_abs(y, t, lev_start, lev_end) if has_lev else math.nan
    out["max_abs_z_m"] = max_abs(z, t, lev_start, lev_end) if has_lev else math.nan

    impulses = [e for e in events if e.action == "force" and e.args.get("kind", "impulse") == "impulse"]
    boundaries = sorted({e.t for e in events if e.action != "sensor_fault"} | set(land_t))

    def next_boundary(after: float) -> float:
        later = [b for b in boundaries if b > after + 1e-9]
        return min(later) if later else end

    # settling: after the levitate request (lift-off), else after the first impulse
    lev_req = [r[0] for r in requests if r[1] == "levitate" and r[2]]
    settle_from = lev_req[0] if lev_req else (impulses[0].t if impulses else math.nan)
    if math.isfinite(settle_from) and has_lev:
        until = min(next_boundary(settle_from), lev_end)
        out["settling_time_s"] = settling_time(x, t, settling_tolerance, t_start=settle_from, t_end=until)
    else:
        out["settling_time_s"] = math.nan
    out["settling_tolerance_m"] = settling_tolerance

    # ring-down after each impulse, per horizontal axis with a force component
    rings = []
    for e in impulses:
        f = np.asarray(e.args.get("force", (0, 0, 0)), dtype=float)
        stop = min(next_boundary(e.t), e.t + ring_window, lev_end if has_lev else end)
        entry: dict[str, Any] = {"t": e.t, "window_end": stop}
        for name, sig, comp in (("y", y, f[1]), ("z", z, f[2])):
            if comp == 0.0:
                entry[name] = None
                continue
            _, before = window(t, sig, e.t - 0.2, e.t - 1e-9)
            base = float(np.mean(before)) if before.size else 0.0
            entry[name] = ring_down_time(sig, t, ring_fraction, t_start=e.t, t_end=stop, baseline=base)
            entry[f"peak_{name}_m"] = max_abs(sig, t, e.t, stop, baseline=base)
        rings.append(entry)
    out["ring_down"] = rings

    def worst(name: str) -> float | None:
        vals = [r[name] for r in rings if r.get(name) is not None]
        if not vals:
            return None
        if any(not math.isfinite(v) for v in vals):
            return math.nan  # still ringing after some impulse
        return max(vals)

    out["ring_down_time_s"] = {"y": worst("y"), "z": worst("z")}
    out["ring_down_fraction"] = ring_fraction

    # residual swing: after the last move, else after the last impulse
    accepted = [m for m in moves if m.get("accepted") and "planned_end" in m]
    if accepted:
        ref_end, win = accepted[-1]["planned_end"], swing_window
        out["residual_swing_after"] = "move"
    elif impulses:
        ref_end, win = impulses[-1].t, impulse_swing_window
        out["residual_swing_after"] = "impulse"
    else:
        ref_end, win = None, swing_window
        out["residual_swing_after"] = None
    if ref_end is not None:
        out["residual_swing_m"] = _by_axis(residual_swing(t, state[:, [_SY, _SZ]], ref_end, win), "yz")
    else:
        out["residual_swing_m"] = {"y": math.nan, "z": math.nan}

    # estimation error while levitating, over the samples that have an estimate
    errs: dict[str, float | None] = {"x": None, "y": None, "z": None}
    if has_lev and estimate is not None:
        sel = (t >= lev_start) & (t <= lev_end)
        for name, si, ei in (("x", _SX, _EX), ("y", _SY, _EY), ("z", _SZ, _EZ)):
            est = estimate[sel, ei]
            ok = np.isfinite(est)
            if ok.any():
                errs[name] = rms_error(est[ok], state[sel, si][ok])
    out["rms_estimation_error_m"] = errs
    out["steady_estimation_error_m"] = steady_estimation_error(
        t, state, estimate, lev_end - steady_window, lev_end) if has_lev else dict.fromkeys("xyz")

    # final position error
    tf = lev_end if has_lev else end
    sel = t <= tf + 1e-12
    if accepted and sel.any() and "distance" in accepted[-1]:
        m = accepted[-1]
        i0 = min(int(np.searchsorted(t, m["t"] - 1e-9)), n - 1)
        travel = state[:, [_SYS, _SZS]] - state[i0, [_SYS, _SZS]]
        # at the end of the move's settle window, before the levitation loop takes the slider back
        sel = t <= min(tf, m["planned_end"] + swing_window[1]) + 1e-12
        fe = final_error(travel[sel], np.asarray(m["distance"], dtype=float), t[sel], final_window)
        out["final_position_error_axes_m"] = _by_axis(np.abs(fe), "yz")
        out["final_position_error_m"] = float(np.hypot(*fe))
    elif accepted:
        out["final_position_error_m"] = math.nan  # the move's distance is unknown
    elif has_lev and sel.any():
        fe = final_error(x[sel], 0.0, t[sel], final_window)
        out["final_position_error_axes_m"] = {"x": abs(fe)}
        out["final_position_error_m"] = abs(fe)
    else:
        out["final_position_error_m"] = math.nan
    return out


# ----------------------------------------------------------------------------
# deadlines


def sequence_gaps(seq: Any) -> dict[str, int]:
    """Count missing, duplicated and out-of-order sequence numbers of one stream.

    ``seq`` in arrival order. ``stride``: the stream's step, the greatest common
    divisor of the steps between received seqs (1 for every sample; 10 for a
    ground truth published every 10th sample: losses only make multiples of it).
    ``missing`` counts the seqs of that stride absent between the first and the
    largest seq received.
    """
    q = np.asarray(seq, dtype=np.int64).reshape(-1)
    if q.size == 0:
        return {"received": 0, "first": -1, "last": -1, "missing": 0,
                "duplicates": 0, "out_of_order": 0, "stride": 1}
    unique = np.unique(q)
    stride = int(np.gcd.reduce(np.diff(unique))) if unique.size > 1 else 1
    span = int((unique[-1] - unique[0]) // stride + 1)
    return {
        "received": int(q.size),
        "first": int(unique[0]),
        "last": int(unique[-1]),
        "missing": span - int(unique.size),
        "duplicates": int(q.size - unique.size),
        "out_of_order": int(np.count_nonzero(np.diff(q) < 0)),
        "stride": stride,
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
