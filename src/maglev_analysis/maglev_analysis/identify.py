"""Parameter identification of the rig, as the source does it (SPEC section 11).

Pure functions: arrays of measurements in, a dict of parameters out (SI
units, names as in ``config/plant.yaml``). The simulated experiments that
produce such measurements live in :mod:`maglev_analysis.experiments`; the
CLI is ``./maglev identify``.

Procedures (thesis sections 2.5, 3.3, 6.1)

- :func:`fit_liftoff`: k and X0 from the lift-off current at each stage
  position, least squares on (2.40) ``i = sqrt(m g / k) (x + X)``, X = X0 + X1.
- :func:`fit_lr_step` + :func:`fit_inductance`: the coil's LR time constant
  ``tau = L / R`` from a voltage step at a fixed ball position (plates), then
  Q and L0 by least squares on (2.19) ``L = Q / (X + x) + L0``.
- :func:`fit_hall`: a, b from h vs i at the centre (3.17) under the source's
  normalisation ``p/X1 + s = 1``; p, s from h/(a I1 + b) vs x (3.18); q from
  h/(a I1 + b) vs y (3.19) and r vs z (3.20), each sensor with its sign of
  (3.16). (The scale between (a, b) and (p, q, r, s) is not identifiable
  from Hall voltages: only the normalisation fixes it.)
- :func:`fit_hall_per_sensor`: the per-sensor linear model (6.1): tangent
  slopes at the steady position of an inverse-proportional fit in x and of
  quadratic fits in y and z, a line in i, and H_1n from the x fit.
- :func:`fit_free_vibration`: k_y and c_y from a free horizontal vibration
  (amplitude within +-3 mm): damped sinusoid fitted with
  ``scipy.optimize.curve_fit`` (initial guess from the logarithmic
  decrement, :func:`log_decrement`).
- :func:`fit_slider_time_constant`: T of ``ys_dot / uy = 1 / (T s + 1)``
  (2.23) from a stepped-sine frequency response; the response is measured
  from the applied (zero-order-held) command to the sampled slider position
  and fitted with the exact discretisation of ``1 / (s (T s + 1))``, so the
  sampling and the one-sample hold do not bias T.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import curve_fit, least_squares

__all__ = [
    "SIGN_Y",
    "SIGN_Z",
    "damped_sinusoid",
    "fit_free_vibration",
    "fit_hall",
    "fit_hall_current",
    "fit_hall_gap",
    "fit_hall_lateral",
    "fit_hall_per_sensor",
    "fit_envelope",
    "fit_inductance",
    "fit_inductance_steps",
    "fit_liftoff",
    "fit_lr_step",
    "fit_slider_time_constant",
    "line_fit",
    "log_decrement",
    "relative_errors",
    "sine_response",
    "slider_position_response",
    "split_steps",
    "windowed_vibration",
]

#: Sign of y and z in (3.16) for sensors h1..h4.
SIGN_Y = np.array([-1.0, -1.0, 1.0, 1.0])
SIGN_Z = np.array([1.0, -1.0, 1.0, -1.0])


def line_fit(x: Any, y: Any) -> tuple[float, float, float]:
    """Least-squares line ``y = slope x + intercept``; returns (slope, intercept, rms residual)."""
    x = np.asarray(x, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float).reshape(-1)
    if x.size < 2 or np.ptp(x) == 0:
        raise ValueError(f"line fit needs at least two distinct abscissae, got {x.size} points")
    A = np.column_stack([x, np.ones_like(x)])
    (slope, intercept), *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - (slope * x + intercept)
    return float(slope), float(intercept), float(np.sqrt(np.mean(res**2)))


# ----------------------------------------------------------------------------
# magnetic force (2.40)


def fit_liftoff(x: Any, i: Any, m: float, g: float, X1: float) -> dict[str, float]:
    """k and X0 from lift-off currents ``i`` (A) at stage positions ``x`` (m), (2.40).

    ``x`` is the ball displacement from the nominal levitation point
    (positive down, gap ``X1 + x``). Least squares on ``i = A x + B`` with
    ``A = sqrt(m g / k)`` and ``B = A X``: ``k = m g / A^2``, ``X = B / A``,
    ``X0 = X - X1``; ``I1`` is the x = 0 current ``B``.
    """
    slope, intercept, rms = line_fit(x, i)
    if slope <= 0:
        raise ValueError(f"lift-off current slope = {slope:.4g} A/m: expected > 0 (current rises with the gap)")
    k = m * g / slope**2
    X = intercept / slope
    return {"k": k, "X0": X - X1, "X": X, "I1": intercept, "slope": slope, "residual_rms": rms,
            "points": int(np.size(x))}


# ----------------------------------------------------------------------------
# inductance (2.19)


def fit_lr_step(t: Any, i: Any, t_step: float = 0.0, e_before: float | None = None,
                e_after: float | None = None, R: float | None = None) -> dict[str, float]:
    """Time constant of a current step response of the coil (ball held still).

    Fits ``i(t) = i_inf + (i_0 - i_inf) exp(-(t - t_step)/tau)`` to the
    samples with ``t >= t_step`` (non-linear least squares). With the
    voltages before/after the step the resistance is ``R = de / di`` and
    the inductance ``L = R tau``; a known ``R`` may be given instead.
    """
    t = np.asarray(t, dtype=float)
    i = np.asarray(i, dtype=float)
    mask = t >= t_step
    tt, ii = t[mask] - t_step, i[mask]
    if tt.size < 5:
        raise ValueError("LR step fit: expected at least 5 samples after the step")
    i0 = float(np.mean(ii[:3]))
    n_tail = max(3, tt.size // 10)
    i_inf = float(np.mean(ii[-n_tail:]))
    target = i_inf + (i0 - i_inf) / math.e
    cross = np.nonzero((ii - target) * np.sign(i_inf - i0) >= 0)[0]
    tau0 = float(tt[cross[0]]) if cross.size else float(tt[-1]) / 5.0
    tau0 = max(tau0, float(tt[1] - tt[0]))

    def model(p: np.ndarray) -> np.ndarray:
        a_inf, a_0, log_tau = p
        return a_inf + (a_0 - a_inf) * np.exp(-tt / math.exp(log_tau)) - ii

    sol = least_squares(model, x0=[i_inf, i0, math.log(tau0)], method="lm")
    a_inf, a_0, log_tau = sol.x
    tau = math.exp(log_tau)
    out = {"tau": tau, "i_final": float(a_inf), "i_initial": float(a_0),
           "residual_rms": float(np.sqrt(np.mean(sol.fun**2)))}
    if R is None and e_before is not None and e_after is not None and a_inf != a_0:
        R = (e_after - e_before) / (a_inf - a_0)
    if R is not None:
        out["R"] = float(R)
        out["L"] = float(R) * tau
    return out


def split_steps(t: Any, e: Any, i: Any, min_step: float | None = None,
                pre: float = 0.005) -> list[dict[str, Any]]:
    """Cut a record of voltage steps into step responses.

    A step is a change of the applied voltage ``e`` larger than
    ``min_step`` (default a quarter of its range). Each response holds the
    samples from the step to the next one (``t`` relative to the step),
    the mean voltage over ``pre`` s before it and the voltage after it.
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float)
    i = np.asarray(i, dtype=float)
    if min_step is None:
        min_step = 0.25 * float(np.ptp(e))
    if min_step <= 0:
        return []
    jumps = np.nonzero(np.abs(np.diff(e)) > min_step)[0] + 1
    out = []
    for n, k in enumerate(jumps):
        end = jumps[n + 1] if n + 1 < len(jumps) else len(t)
        before = (t >= t[k] - pre) & (t < t[k])
        if not np.any(before) or end - k < 10:
            continue
        # the sample at the step is still the pre-step current: keep it as t = 0
        out.append({"t": t[k:end] - t[k], "i": i[k:end], "e_before": float(np.mean(e[before])),
                    "e_after": float(np.mean(e[k:end])), "t_step": float(t[k])})
    return out


def fit_inductance_steps(x: Any, t: Any, e: Any, i: Any, X: float, R: float | None = None) -> dict[str, Any]:
    """Q and L0 from voltage-step records at several ball positions (Sec. 2.5).

    Per position (equal ``x``): the record is cut into step responses
    (:func:`split_steps`), each fitted with :func:`fit_lr_step` (time
    constant tau and the current change); the coil resistance is the pooled
    ``sum |de| / sum |di|`` over every step (one coil, one resistance)
    unless ``R`` is given; ``L = R tau`` averaged per position; then
    :func:`fit_inductance`.
    """
    x = np.asarray(x, dtype=float)
    t, e, i = (np.asarray(v, dtype=float) for v in (t, e, i))
    positions = np.unique(x)
    taus: dict[float, list[float]] = {}
    de_sum = di_sum = 0.0
    for pos in positions:
        m = x == pos
        for step in split_steps(t[m], e[m], i[m]):
            fit = fit_lr_step(step["t"], step["i"], 0.0)
            taus.setdefault(float(pos), []).append(fit["tau"])
            de_sum += abs(step["e_after"] - step["e_before"])
            di_sum += abs(fit["i_final"] - fit["i_initial"])
    if len(taus) < 2:
        raise ValueError("inductance data: expected voltage steps at two or more positions")
    R_used = float(R) if R is not None else de_sum / di_sum
    xs = np.array(sorted(taus))
    L = np.array([R_used * float(np.mean(taus[p])) for p in xs])
    out = fit_inductance(xs, L, X)
    out.update({"R": R_used, "positions": xs.tolist(), "L": L.tolist(),
                "steps": int(sum(len(v) for v in taus.values()))})
    return out


def fit_inductance(x: Any, L: Any, X: float) -> dict[str, float]:
    """Q and L0 from inductances ``L`` (H) at ball positions ``x`` (m), (2.19).

    Linear least squares on ``L = Q u + L0`` with ``u = 1 / (X + x)``, using
    the total gap constant ``X = X0 + X1`` (from :func:`fit_liftoff` or the
    parameter file). ``L1 = Q / X + L0`` is the x = 0 inductance.
    """
    u = 1.0 / (float(X) + np.asarray(x, dtype=float))
    Q, L0, rms = line_fit(u, L)
    return {"Q": Q, "L0": L0, "L1": Q / X + L0, "residual_rms": rms, "points": int(np.size(x))}


# ----------------------------------------------------------------------------
# Hall sensors (3.16)-(3.20)


def _as_sensors(h: Any) -> np.ndarray:
    h = np.asarray(h, dtype=float)
    return h.reshape(-1, 1) if h.ndim == 1 else h


def fit_hall_current(i: Any, h: Any) -> dict[str, Any]:
    """a, b of (3.17) from Hall voltages ``h`` (N, n_sensors) vs current ``i`` at x = y = z = 0.

    With the source's normalisation ``p/X1 + s = 1`` (3.17) reads
    ``h = a i + b``; one line through all sensors' points (the sensors
    share a, b in (3.16)); per-sensor lines are returned too.
    """
    h = _as_sensors(h)
    i = np.asarray(i, dtype=float).reshape(-1)
    n = h.shape[1]
    a, b, rms = line_fit(np.repeat(i, n), h.reshape(-1))
    per = [line_fit(i, h[:, j])[:2] for j in range(n)]
    return {"a": a, "b": b, "residual_rms": rms, "per_sensor_a": [p[0] for p in per],
            "per_sensor_b": [p[1] for p in per]}


def fit_hall_gap(x: Any, h: Any, gain: float, X1: float) -> dict[str, Any]:
    """p, s of (3.18) from ``h / (a I1 + b) = p / (X1 + x) + s`` at y = z = 0, i = I1."""
    h = _as_sensors(h) / gain
    u = 1.0 / (X1 + np.asarray(x, dtype=float).reshape(-1))
    n = h.shape[1]
    p, s, rms = line_fit(np.repeat(u, n), h.reshape(-1))
    return {"p": p, "s": s, "residual_rms": rms}


def fit_hall_lateral(d: Any, h: Any, gain: float, signs: Sequence[float],
                     intercept: float | None = 1.0) -> dict[str, Any]:
    """Sensitivity q (or r) of (3.19)/(3.20): ``h_n / (a I1 + b) = sign_n q d + c``.

    ``d`` is y (or z) in m with the other coordinates at 0 and i = I1;
    ``signs`` the per-sensor signs of (3.16). ``intercept=1.0`` is the
    source's normalisation (``p/X1 + s = 1``); ``None`` fits ``c`` per sensor
    (more robust when the normalisation is only approximate).
    """
    h = _as_sensors(h) / gain
    d = np.asarray(d, dtype=float).reshape(-1)
    signs = np.asarray(signs, dtype=float)
    if intercept is None:
        # unknowns: q, c_1..c_n
        n = h.shape[1]
        A = np.zeros((d.size * n, 1 + n))
        A[:, 0] = (d[:, None] * signs[None, :]).reshape(-1)
        for j in range(n):
            A[j::n, 1 + j] = 1.0
        sol, *_ = np.linalg.lstsq(A, h.reshape(-1), rcond=None)
        q = float(sol[0])
        res = h.reshape(-1) - A @ sol
    else:
        z = (h - intercept) / signs[None, :]
        dd = np.repeat(d, h.shape[1])
        q = float(np.dot(dd, z.reshape(-1)) / np.dot(dd, dd))
        res = (h - intercept - q * d[:, None] * signs[None, :]).reshape(-1)
    return {"q": q, "residual_rms": float(np.sqrt(np.mean(res**2)))}


def _classify_hall_points(x, y, z, i, tol_pos=1e-7, tol_i=0.01):
    """Sort the Hall points into the sweeps of Sec. 3.3.

    Current sweep: every point at the centre (any current). The steady
    current I1 is the median measured current of the off-centre points; the
    x, y and z sweeps are the points within ``tol_i`` (A) of it with the
    other two coordinates at 0.
    """
    x, y, z, i = (np.asarray(v, dtype=float).reshape(-1) for v in (x, y, z, i))
    centre = (np.abs(x) < tol_pos) & (np.abs(y) < tol_pos) & (np.abs(z) < tol_pos)
    if not np.any(~centre):
        raise ValueError("Hall data: expected position sweeps (x, y or z != 0) besides the current sweep")
    I1 = float(np.median(i[~centre]))
    at_I1 = np.abs(i - I1) < tol_i
    gap = at_I1 & (np.abs(y) < tol_pos) & (np.abs(z) < tol_pos)
    ysw = at_I1 & (np.abs(x) < tol_pos) & (np.abs(z) < tol_pos)
    zsw = at_I1 & (np.abs(x) < tol_pos) & (np.abs(y) < tol_pos)
    return I1, centre, gap, ysw, zsw


def fit_hall(x: Any, y: Any, z: Any, i: Any, h: Any, X1: float,
             normalised_intercept: bool = True) -> dict[str, Any]:
    """Hall parameters a, b, p, s, q, r of (3.16) by the procedure (3.17)-(3.20).

    Inputs are the measurement points of the three experiments of Sec. 3.3
    (plates fix the ball): a current sweep at x = y = z = 0, a gap sweep at
    y = z = 0, i = I1, and lateral sweeps in y and z at x = 0, i = I1; ``h``
    is (N, 4). Points are sorted into the sweeps by which coordinate varies.
    ``normalised_intercept`` uses ``h/(a I1 + b) = +-q y + 1`` as (3.19)
    does; False fits the intercept per sensor.
    """
    h = _as_sensors(h)
    if h.shape[1] != 4:
        raise ValueError(f"Hall data has {h.shape[1]} sensors: expected 4 (h1..h4)")
    I1, cur, gap, ysw, zsw = _classify_hall_points(x, y, z, i)
    x, y, z, i = (np.asarray(v, dtype=float).reshape(-1) for v in (x, y, z, i))
    if np.count_nonzero(cur) < 2:
        raise ValueError("Hall data: expected a current sweep at x = y = z = 0 (>= 2 currents)")
    ab = fit_hall_current(i[cur], h[cur])
    gain = ab["a"] * I1 + ab["b"]
    ps = fit_hall_gap(x[gap], h[gap], gain, X1)
    icpt = 1.0 if normalised_intercept else None
    out = {"a": ab["a"], "b": ab["b"], "p": ps["p"], "s": ps["s"], "I1": I1,
           "normalisation": ps["p"] / X1 + ps["s"]}
    ymask = ysw & (np.abs(y) > 0)
    zmask = zsw & (np.abs(z) > 0)
    if np.count_nonzero(ymask) >= 1:
        out["q"] = fit_hall_lateral(y[ysw], h[ysw], gain, SIGN_Y, icpt)["q"]
    if np.count_nonzero(zmask) >= 1:
        out["r"] = fit_hall_lateral(z[zsw], h[zsw], gain, SIGN_Z, icpt)["q"]
    out["residual_rms"] = {"current": ab["residual_rms"], "gap": ps["residual_rms"]}
    return out


def fit_hall_per_sensor(x: Any, y: Any, z: Any, i: Any, h: Any, X1: float) -> dict[str, Any]:
    """Per-sensor linear model (6.1) ``h_n = H_1n + k_1n dx + k_2n dy + k_3n dz + k_4n di``.

    As Sec. 6.1: for each sensor an inverse-proportional fit
    ``h = c / (X1 + x) + d`` of the gap sweep (slope at x = 0:
    ``-c / X1^2``, and ``H_1n = c / X1 + d``), quadratic fits of the y and z
    sweeps (slope at 0 = linear coefficient), and a line in i of the
    current sweep (slope ``k_4n``). Returns ``k`` as a 4x4 list laid out
    like Table 6.1 (rows: x, y, z, i coefficients; columns: h1..h4) and
    ``H1`` (4).
    """
    h = _as_sensors(h)
    I1, cur, gap, ysw, zsw = _classify_hall_points(x, y, z, i)
    x, y, z, i = (np.asarray(v, dtype=float).reshape(-1) for v in (x, y, z, i))
    k = np.zeros((4, h.shape[1]))
    H = np.zeros(h.shape[1])
    for n in range(h.shape[1]):
        c, d, _ = line_fit(1.0 / (X1 + x[gap]), h[gap, n])
        k[0, n] = -c / X1**2
        H[n] = c / X1 + d
        for row, coord, mask in ((1, y, ysw), (2, z, zsw)):
            if np.count_nonzero(mask) >= 3:
                coeffs = np.polyfit(coord[mask], h[mask, n], 2)
                k[row, n] = coeffs[1]
        k[3, n] = line_fit(i[cur], h[cur, n])[0]
    return {"k": k.tolist(), "H1": H.tolist(), "I1": I1}


# ----------------------------------------------------------------------------
# horizontal free vibration (2.15)


def damped_sinusoid(t: Any, amplitude: float, decay: float, omega_d: float, phase: float,
                    offset: float) -> np.ndarray:
    """``A exp(-decay t) cos(omega_d t + phase) + offset``."""
    t = np.asarray(t, dtype=float)
    return amplitude * np.exp(-decay * t) * np.cos(omega_d * t + phase) + offset


def log_decrement(t: Any, y: Any) -> dict[str, float]:
    """Damping ratio and natural frequency from successive peaks (logarithmic decrement).

    Uses the positive peaks of ``y - mean(y)``; ``delta = ln(y_0 / y_n) / n``,
    ``zeta = delta / sqrt(4 pi^2 + delta^2)``, ``w_d = 2 pi / period``.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    y = y - np.mean(y)
    # zero crossings upward give the period robustly against noise
    sign = np.sign(y)
    up = np.nonzero((sign[:-1] < 0) & (sign[1:] >= 0))[0]
    if up.size < 3:
        raise ValueError("free vibration: expected at least 3 oscillation periods")
    tc = t[up] - y[up] * (t[up + 1] - t[up]) / (y[up + 1] - y[up])
    # merge crossings closer than a third of the median spacing (noise)
    keep = [tc[0]]
    med = np.median(np.diff(tc))
    for c in tc[1:]:
        if c - keep[-1] > med / 3:
            keep.append(c)
    tc = np.asarray(keep)
    period = float(np.mean(np.diff(tc)))
    peaks_t, peaks_v = [], []
    for a, b in zip(tc[:-1], tc[1:]):
        m = (t >= a) & (t < b)
        if np.any(m):
            k = np.argmax(y[m])
            peaks_t.append(t[m][k])
            peaks_v.append(y[m][k])
    peaks_v = np.asarray(peaks_v)
    n = len(peaks_v) - 1
    if n < 1 or peaks_v[-1] <= 0:
        raise ValueError("free vibration: could not find decaying peaks")
    slope, _, _ = line_fit(np.arange(n + 1), np.log(np.maximum(peaks_v, 1e-300)))
    delta = -slope
    zeta = delta / math.sqrt(4 * math.pi**2 + delta**2)
    w_d = 2 * math.pi / period
    return {"zeta": zeta, "omega_d": w_d, "omega_n": w_d / math.sqrt(1 - zeta**2), "period": period,
            "peaks": int(n + 1)}


def _global_damped_fit(tt: np.ndarray, y: np.ndarray, guess: dict) -> np.ndarray:
    yc = y - np.mean(y)
    w = guess["omega_d"]
    first = tt < 2 * guess["period"]
    A = np.column_stack([np.cos(w * tt[first]), np.sin(w * tt[first])])
    (ca, sa), *_ = np.linalg.lstsq(A, yc[first], rcond=None)
    p0 = [math.hypot(ca, sa), max(guess["zeta"] * guess["omega_n"], 1e-6), w,
          math.atan2(-sa, ca), float(np.mean(y))]
    popt, _ = curve_fit(damped_sinusoid, tt, y, p0=p0, maxfev=20000)
    return popt


def windowed_vibration(t: Any, y: Any, omega: float, periods: float = 4.0,
                       decay: float = 0.0) -> dict[str, np.ndarray]:
    """Amplitude and frequency of a slowly decaying oscillation, window by window.

    Non-overlapping windows of ``periods`` periods; in each,
    ``exp(-decay (t - tc)) (A cos(w (t - tc)) + B sin(w (t - tc))) + c``
    with its own ``w`` is fitted (``curve_fit``; ``decay`` a prior estimate,
    e.g. of a global fit). Returns arrays ``t`` (window centres tc),
    ``amplitude`` (at tc), ``omega``.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    width = periods * 2 * math.pi / omega
    centres, amps, omegas = [], [], []
    start = t[0]
    while start + width <= t[-1] + 1e-12:
        m = (t >= start) & (t < start + width)
        tc = start + width / 2
        tw, yw = t[m] - tc, y[m]
        env = np.exp(-decay * tw)
        A = np.column_stack([env * np.cos(omega * tw), env * np.sin(omega * tw), np.ones_like(tw)])
        (ca, sa, c0), *_ = np.linalg.lstsq(A, yw, rcond=None)

        def f(tt, a, b, w, c):
            e = np.exp(-decay * tt)
            return e * (a * np.cos(w * tt) + b * np.sin(w * tt)) + c

        try:
            (a, b, w, _c), _ = curve_fit(f, tw, yw, p0=[ca, sa, omega, c0], maxfev=5000)
        except RuntimeError:
            a, b, w = ca, sa, omega
        centres.append(tc)
        amps.append(math.hypot(a, b))
        omegas.append(abs(w))
        start += width
    return {"t": np.asarray(centres), "amplitude": np.asarray(amps), "omega": np.asarray(omegas)}


def fit_envelope(t: Any, amplitude: Any) -> dict[str, float]:
    """Decay of an oscillation's amplitude with amplitude-dependent damping.

    Fits ``dA/dt = -sigma A - beta A^3`` (linear damping ``sigma`` plus the
    lowest-order amplitude dependence), whose solution is
    ``A(t) = 1 / sqrt((A0^-2 + beta/sigma) exp(2 sigma t) - beta/sigma)``,
    to amplitudes ``A`` at times ``t`` (least squares on A). ``sigma`` is the
    small-amplitude decay rate; ``beta = 0`` is the plain exponential.
    """
    t = np.asarray(t, dtype=float)
    A = np.asarray(amplitude, dtype=float)
    slope, icpt = np.polyfit(t, np.log(A), 1)
    s0 = max(-slope, 1e-9)

    def model(q: np.ndarray) -> np.ndarray:
        a0, sig, beta = q
        if abs(sig) < 1e-12:
            sig = 1e-12
        u = (a0**-2 + beta / sig) * np.exp(2 * sig * t) - beta / sig
        return 1.0 / np.sqrt(np.maximum(u, 1e-30))

    sol = least_squares(lambda q: model(q) - A, x0=[math.exp(icpt), s0, 0.0],
                        x_scale=[A[0], s0, s0 / A[0] ** 2])
    a0, sig, beta = sol.x
    return {"decay": float(sig), "beta": float(beta), "A0": float(a0),
            "exponential_decay": float(-slope),
            "residual_rms": float(np.sqrt(np.mean(sol.fun**2)))}


def fit_free_vibration(t: Any, y: Any, m: float, method: str = "windowed",
                       periods: float = 4.0) -> dict[str, float]:
    """k_y and c_y from a free horizontal vibration ``y(t)`` (m) of the levitated ball.

    From (2.15) with the slider at rest, ``m y'' + c_y y' + k_y y = 0``:
    ``c_y = 2 m sigma`` (sigma: decay rate of the amplitude) and
    ``k_y = m (omega_d^2 + sigma^2)``.

    ``method="global"``: one damped sinusoid over the whole record
    (``curve_fit``, initial guess from :func:`log_decrement`), as the source
    fits its +-3 mm record. ``method="windowed"`` (default): the record is
    cut into windows of ``periods`` periods (:func:`windowed_vibration`);
    sigma is the small-amplitude decay rate of the window amplitudes
    (:func:`fit_envelope`, ``dA/dt = -sigma A - beta A^3``), and
    ``omega_d^2`` is extrapolated to zero amplitude (a line in
    amplitude^2). Both remove amplitude-dependent effects that the source
    avoids by staying within +-3 mm: the softening of the restoring force
    and, with the vertical/horizontal coupling, the pumping of the swing by
    the levitation loop's response to the 2-omega vertical pull (a single
    exponential then under-estimates c_y by 5 % at 1.5 mm, 18 % at 2.5 mm).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    tt = t - t[0]
    guess = log_decrement(tt, y)
    popt = _global_damped_fit(tt, y, guess)
    amp, decay_g, w_d_g, _phase, offset = popt
    res = y - damped_sinusoid(tt, *popt)
    out = {
        "global_k_y": m * (w_d_g**2 + decay_g**2),
        "global_c_y": 2.0 * m * decay_g,
        "log_decrement_zeta": guess["zeta"],
        "amplitude": abs(float(amp)),
        "offset": float(offset),
        "global_residual_rms": float(np.sqrt(np.mean(res**2))),
    }
    if method == "global":
        decay, w_d2 = decay_g, w_d_g**2
    elif method == "windowed":
        win = windowed_vibration(tt, y, abs(w_d_g), periods, decay=max(float(decay_g), 0.0))
        if win["t"].size < 3:
            raise ValueError("free vibration: record too short for the windowed fit (>= 3 windows)")
        wts = win["amplitude"]
        env = fit_envelope(win["t"], win["amplitude"])
        decay = env["decay"]
        coeffs = np.polyfit(win["amplitude"] ** 2, win["omega"] ** 2, 1, w=wts)
        w_d2 = float(coeffs[1])
        out["damping_amplitude_coefficient"] = env["beta"]
        out["stiffness_amplitude_slope"] = float(coeffs[0]) * m  # N/m per m^2 of amplitude
        out["windows"] = int(win["t"].size)
    else:
        raise ValueError(f"method = {method!r}: expected 'windowed' or 'global'")
    w_n2 = w_d2 + decay**2
    out.update({
        "k_y": m * w_n2,
        "c_y": 2.0 * m * decay,
        "omega_n": math.sqrt(w_n2),
        "zeta": decay / math.sqrt(w_n2),
        "method": method,
    })
    return out


# ----------------------------------------------------------------------------
# slider time constant (2.23)


def sine_response(t: Any, signal: Any, omega: float, trend: bool = False) -> complex:
    """Complex amplitude ``c`` of ``Re(c exp(j omega t))`` in ``signal`` (least squares).

    ``trend=True`` also removes a line (a position under a sine velocity
    drifts with any velocity offset).
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(signal, dtype=float)
    cols = [np.cos(omega * t), np.sin(omega * t), np.ones_like(t)]
    if trend:
        cols.append(t - t.mean())
    A = np.column_stack(cols)
    sol, *_ = np.linalg.lstsq(A, s, rcond=None)
    return complex(sol[0], -sol[1])


def slider_position_response(T: float, omega: Any, dt: float) -> np.ndarray:
    """Exact discrete response from the held command to the sampled position.

    Zero-order-hold discretisation (period ``dt``) of ``1 / (s (T s + 1))``
    (velocity loop (2.23) integrated to position): with ``a = exp(-dt/T)``,
    ``v+ = a v + (1-a) u``, ``p+ = p + T (1-a) v + (dt - T (1-a)) u``.
    Returned at ``z = exp(j omega dt)``.
    """
    z = np.exp(1j * np.asarray(omega, dtype=float) * dt)
    a = math.exp(-dt / T)
    b = T * (1 - a)
    return ((b * (1 - a)) / (z - a) + (dt - b)) / (z - 1)


def fit_slider_time_constant(omega: Any, response: Any, dt: float | None = None,
                             T0: float = 1e-3, part: str = "auto") -> dict[str, float]:
    """T of (2.23) from a measured frequency response.

    ``response`` at angular frequencies ``omega`` (rad/s) is either, with
    ``dt`` given, the discrete response from the applied command samples to
    the sampled slider *position* (:func:`slider_position_response`, exact),
    or, with ``dt=None``, a continuous velocity response ``ys_dot / uy``
    (e.g. a table of gain and phase) fitted with ``1 / (T s + 1)``.

    ``part``: ``"both"`` fits the complex ratio (log gain and phase),
    ``"phase"`` the phase only. ``"auto"`` (default) uses the phase only for
    encoder data (``dt`` given): at high frequency the position moves a few
    encoder counts and the quantiser's describing function biases the gain
    by several per cent, but a memoryless quantiser adds no phase, so the
    phase stays exact (0.01 deg in the simulated sweep). T on a log scale,
    least squares.
    """
    w = np.asarray(omega, dtype=float)
    H = np.asarray(response, dtype=complex)
    keep = np.isfinite(H) & (np.abs(H) > 0)
    w, H = w[keep], H[keep]
    if w.size < 2:
        raise ValueError("slider response: expected at least two frequencies with a measurable response")
    if part == "auto":
        part = "phase" if dt is not None else "both"
    if part not in ("both", "phase"):
        raise ValueError(f"part = {part!r}: expected 'both', 'phase' or 'auto'")

    def model(T: float) -> np.ndarray:
        if dt is None:
            return 1.0 / (1j * w * T + 1.0)
        return slider_position_response(T, w, dt)

    def residual(p: np.ndarray) -> np.ndarray:
        ratio = model(math.exp(p[0])) / H
        phase = np.angle(ratio)
        if part == "phase":
            return phase
        return np.concatenate([np.log(np.abs(ratio)), phase])

    sol = least_squares(residual, x0=[math.log(T0)], method="lm")
    T = math.exp(sol.x[0])
    ratio = model(T) / H
    return {"T": T, "cutoff": 1.0 / T, "part": part,
            "phase_residual_rms_deg": float(np.degrees(np.sqrt(np.mean(np.angle(ratio) ** 2)))),
            "gain_residual_rms": float(np.sqrt(np.mean(np.log(np.abs(ratio)) ** 2))),
            "points": int(w.size)}


# ----------------------------------------------------------------------------


def relative_errors(identified: dict[str, Any], truth: dict[str, Any]) -> dict[str, float]:
    """``|identified - truth| / |truth|`` for every scalar key present in both."""
    out = {}
    for key, true in truth.items():
        if key in identified and isinstance(true, (int, float)) and true != 0:
            out[key] = abs(float(identified[key]) - float(true)) / abs(float(true))
    return out
