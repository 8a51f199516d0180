"""LQG/LTR study of the observer weights (Sec. 4.2-4.3, Figs 4.3-4.7), pure.

The source raises the current weight q_i and lowers the position weight q_x
of Q_k so that the LQG loop transfer recovers the LQR's (q_v matters little).
:func:`ltr_observer` (in :mod:`maglev_estimator.observer`) gives the observer
variants; this module closes each with the discrete LQR *with the one-sample
command delay* and compares the loop broken at the plant input.

Loop broken at the plant input, observer fed by the controller's own command
(what the board reports is the command it latched, so an actuator gain error
sits after the break; feeding the observer the post-break signal would give
the LQR's loop exactly and hide the observer):

    plant     y = C (zI - Ad)^-1 Bd z^-1 v                 (v: the signal at the break)
    observer  xh = (I - M C)(Ad xh + Bd a) z^-1 + M y,   a = z^-1 c
    control   c = -Kx xh - Ku a
    L(z)      = (I + (Kx Xa + Ku) z^-1)^-1 Kx Xy P(z),   S = (I + L)^-1

The peak of each diagonal entry of S (input channels e, uy, uz) is the
ISO 14839-3 sensitivity (zone A: < 3); ``S_jj`` is the sensitivity of
channel j broken with the two others closed, as :mod:`maglev_control.margins`
takes it. The LQR reference is the same loop with the true state, its delay
memory fed by its own command as well (``c = -Kx x - Ku z^-1 c``):

    L_LQR(z)  = (I + Ku z^-1)^-1 Kx (zI - Ad)^-1 Bd z^-1

Both loops go through :func:`_peaks`, one definition of the loop with the
command memory inside the controller.

``maglev_control`` owns the margin report; :func:`input_sensitivity_peaks`
is the observer side's check and the numbers its report should reproduce.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np

from maglev_model.params import ModelParams
from maglev_model.signals import N_STATES

from .observer import FilterDesign, ObserverConfig, ltr_observer

__all__ = ["LtrRow", "frequency_grid", "input_sensitivity_peaks", "lqr_sensitivity_peaks",
           "ltr_study", "format_ltr_table"]


def frequency_grid(dt: float, n: int = 800, low: float = 0.1) -> np.ndarray:
    """Log-spaced angular frequencies from ``low`` rad/s to just below Nyquist."""
    return np.logspace(np.log10(low), np.log10(np.pi / dt * 0.999), n)


def _peaks(dt: float, m: int, w: Sequence[float] | None, memory, forward) -> np.ndarray:
    """Peak |S_jj| of ``L = (I + memory(z^-1) z^-1)^-1 forward(z^-1)`` over the grid.

    ``memory``: what feeds the controller's own command back into it (``Ku``,
    plus ``Kx Xa`` through the observer); ``forward``: from the signal at the
    break to the controller's command, ``Kx`` times the state (or the
    observer's estimate of it) the plant's response gives.
    """
    I3 = np.eye(m)
    peaks = np.zeros(m)
    for om in (frequency_grid(dt) if w is None else w):
        zi = np.exp(-1j * om * dt)
        L = np.linalg.solve(I3 + memory(zi) * zi, forward(zi))
        peaks = np.maximum(peaks, np.abs(np.diag(np.linalg.inv(I3 + L))))
    return peaks


def input_sensitivity_peaks(filt: FilterDesign, Kx: Any, Ku: Any, w: Sequence[float] | None = None) -> np.ndarray:
    """Peak |S_jj| per input channel (e, uy, uz) of the LQG loop (module doc).

    Parameters
    ----------
    filt : the observer's discrete design (Ad, Bd, C, M at ``filt.dt``).
    Kx, Ku : discrete LQR gains on the state (3 x 9) and on the delayed command (3 x 3).
    w : angular frequencies (rad/s); default :func:`frequency_grid`.

    Returns
    -------
    numpy.ndarray, shape (3,): the peaks for e, uy, uz.
    """
    Ad, Bd, C, M, dt = filt.Ad, filt.Bd, filt.C, filt.M, filt.dt
    n = Ad.shape[0]
    I = np.eye(n)
    IMC = I - M @ C
    Kxx = np.zeros((Bd.shape[1], n))
    Kxx[:, :N_STATES] = np.asarray(Kx)
    Ku = np.asarray(Ku)

    def G(zi):
        return I - IMC @ Ad * zi

    def memory(zi):
        return Kxx @ np.linalg.solve(G(zi), IMC @ Bd * zi) + Ku

    def forward(zi):
        P = C @ np.linalg.solve(I / zi - Ad, Bd) * zi
        return Kxx @ np.linalg.solve(G(zi), M) @ P

    return _peaks(dt, Bd.shape[1], w, memory, forward)


def lqr_sensitivity_peaks(Ad: Any, Bd: Any, Kx: Any, Ku: Any, dt: float,
                          w: Sequence[float] | None = None) -> np.ndarray:
    """Peak |S_jj| of the state-feedback loop with the delay (the LTR target).

    ``c = -Kx x - Ku z^-1 c``: the delay memory holds the controller's own
    command, as in the LQG loop and :func:`maglev_control.margins.controller_state_feedback`.

    Parameters
    ----------
    Ad, Bd : discrete plant (9 x 9, 9 x 3) at ``dt``.
    Kx, Ku : discrete LQR gains (3 x 9, 3 x 3).
    dt : loop period (s).
    w : angular frequencies (rad/s); default :func:`frequency_grid`.

    Returns
    -------
    numpy.ndarray, shape (3,): the peaks for e, uy, uz.
    """
    Ad, Bd, Kx, Ku = (np.asarray(a) for a in (Ad, Bd, Kx, Ku))
    I = np.eye(Ad.shape[0])
    return _peaks(dt, Bd.shape[1], w, lambda zi: Ku,
                  lambda zi: Kx @ np.linalg.solve(I / zi - Ad, Bd) * zi)


@dataclass(frozen=True)
class LtrRow:
    q_i: float
    q_x: float
    q_v: float
    peak_sensitivity: tuple[float, float, float]  #: e, uy, uz
    sigma_post: tuple[float, float, float]  #: predicted 1-sigma x, y, z (m)
    slowest_pole: float  #: slowest continuous-equivalent error pole (rad/s)


def ltr_study(params: ModelParams, dt: float, Kx: Any, Ku: Any,
              grid: Iterable[tuple[float, float, float]] = (
                  (1.0, 1.0, 1.0), (10.0, 1.0, 1.0), (100.0, 1.0, 1.0),
                  (100.0, 1e-1, 1.0), (100.0, 1e-2, 1.0), (100.0, 1e-3, 1.0),
                  (100.0, 1.0, 1e-3)),
              base: ObserverConfig | None = None) -> list[LtrRow]:
    """Peak input sensitivity of LQG for each (q_i, q_x, q_v) (Figs 4.5-4.7)."""
    rows = []
    for q_i, q_x, q_v in grid:
        filt = ltr_observer(q_i, q_x, q_v, params, dt, base)
        peaks = input_sensitivity_peaks(filt, Kx, Ku)
        poles = np.log(filt.kalman.poles.astype(complex)) / dt
        sig = filt.sigma_post
        rows.append(LtrRow(q_i, q_x, q_v, tuple(float(p) for p in peaks),
                           (float(sig[0]), float(sig[2]), float(sig[4])), float(np.max(poles.real))))
    return rows


def format_ltr_table(rows: Sequence[LtrRow], lqr_peaks: Sequence[float]) -> str:
    """Text table: LQG peak sensitivity per channel against the LQR's."""
    lines = [f"{'q_i':>8} {'q_x':>8} {'q_v':>8} | {'|S|e':>6} {'|S|uy':>6} {'|S|uz':>6} | "
             f"{'sig x um':>8} {'sig y um':>8} | slowest pole",
             f"{'LQR':>26} | {lqr_peaks[0]:6.2f} {lqr_peaks[1]:6.2f} {lqr_peaks[2]:6.2f} |"]
    for r in rows:
        lines.append(f"{r.q_i:8.3g} {r.q_x:8.3g} {r.q_v:8.3g} | {r.peak_sensitivity[0]:6.2f} "
                     f"{r.peak_sensitivity[1]:6.2f} {r.peak_sensitivity[2]:6.2f} | "
                     f"{r.sigma_post[0] * 1e6:8.1f} {r.sigma_post[1] * 1e6:8.1f} | {r.slowest_pole:9.1f}")
    return "\n".join(lines)
