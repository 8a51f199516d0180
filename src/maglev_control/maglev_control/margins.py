"""Loop margins at the plant input: LQR, LQG, LQG/LTR and LQI side by side (pure).

Every loop is discrete at the loop period ``dt`` and includes the one-sample
command delay of docs/architecture.md. For input channel ``j`` (``e``,
``uy``, ``uz``) the loop is broken at the plant input with the two other
loops closed::

    plant       a_{k+1} = v_k  (latched command),  x_{k+1} = Ad x_k + Bd a_k,  y_k = C x_k
    controller  c_k = K(z) y_k, its own command memory fed by c (not by v)
    break       v_j = external input, v_i = c_i (i != j)
    L_j(z)      = -c_j / v_j,            S_j = 1 / (1 + L_j)

Controllers (their recursions are exactly what :mod:`maglev_control.levitation`
and :class:`maglev_estimator.observer.Observer` run):

- ``lqr``: state feedback ``c_k = -Kx x_k - Ku c_{k-1}`` (the LTR target);
- ``lqg*``/``ltr``: filter ``x_k|k = (I - M C)(Ad x_k-1|k-1 + Bd c_{k-2}) + M y_k``,
  ``c_k = -Kx x_k|k - Ku c_{k-1}``, M from the estimator's discrete design with
  Q_k = diag(q_x, q_v, 1e-3, 1, 1e-3, 1, q_i, 100, 100) (Sec. 4.3);
- ``lqi``: the LQG filter plus ``w_{k+1} = w_k - dt (i_k - I_eq)`` on the
  measured current, ``c_k = -Kx x_k|k - Kw w_k - Ku c_{k-1}``
  (:mod:`maglev_control.lqi`);
- ``gap_integral``: the LQG filter plus ``w_{k+1} = w_k - dt x_k|k[x]`` on the
  filtered gap estimate, ``c_k = -Kx x_k|k - Kw w_k - Ku c_{k-1}`` (the default law).

The observer is fed the controller's own command (the board reports the
command it latched, so an actuator gain error sits after the break; feeding
it the post-break signal would reproduce the LQR loop exactly and hide the
observer), as in :mod:`maglev_estimator.ltr`.

Margins come from ``control.stability_margins`` on the dense frequency
response (FRD form: the polynomial form of a 25-state discrete loop is
numerically useless); the sensitivity peak ``max |S_j|`` is taken on the same
grid (log-spaced to 0.999 of Nyquist). ISO 14839-3 zone A: peak < 3 (9.5 dB).

``gain_margin_db``: the smallest gain *increase* to instability (dB, > 0;
``inf`` when none); ``gain_margin_low_db``: the gain *decrease* to instability
of the open-loop unstable vertical loop (dB, < 0; ``-inf`` when none);
``phase_margin_deg``: the smallest phase distance to -180 deg over all gain
crossovers (deg, ``inf`` when |L| never crosses 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from maglev_model.params import ModelParams
from maglev_model.signals import INPUT_NAMES, N_INPUTS, N_STATES, State

from .design import ControllerWeights, design_discrete_lqr
from .lqi import design_discrete_lqi

__all__ = [
    "DEFAULT_LTR_SETTINGS",
    "LoopResponse",
    "ZONE_A_PEAK",
    "controller_lqg",
    "controller_state_feedback",
    "frequency_grid",
    "loop_response",
    "loop_state_space",
    "margin_table",
    "margins_of",
    "plot_loops",
    "design_loops",
]

#: ISO 14839-3 zone A limit of the peak sensitivity (9.54 dB).
ZONE_A_PEAK = 3.0

#: (name, q_i, q_x, q_v) of the LTR study (Figs 4.5, 4.6): plain LQG, current weight
#: raised, then position weight lowered (Table 4.1).
DEFAULT_LTR_SETTINGS: tuple[tuple[str, float, float, float], ...] = (
    ("lqg", 1.0, 1.0, 1.0),
    ("lqg_qi100", 100.0, 1.0, 1.0),
    ("ltr", 100.0, 1.0e-3, 1.0),
)


def frequency_grid(dt: float, n: int = 4000, low: float = 1.0e-2) -> np.ndarray:
    """Log-spaced angular frequencies (rad/s) from ``low`` to 0.999 of Nyquist."""
    return np.logspace(math.log10(low), math.log10(0.999 * math.pi / dt), int(n))


# ----------------------------------------------------------------------------
# controllers as discrete state space (A, B, C, D): y -> c


def controller_state_feedback(Kx: Any, Ku: Any, dt: float, Kw: Any | None = None) -> tuple:
    """``c_k = -Kx x_k - Ku c_{k-1} [- Kw w_k]``, input the full state x (9).

    With ``Kw`` the integral ``w_{k+1} = w_k - dt x_k[i]`` is a controller state.
    """
    Kx, Ku = np.asarray(Kx, float), np.asarray(Ku, float)
    m = Kx.shape[0]
    nw = 0 if Kw is None else 1
    nk = nw + m
    A = np.zeros((nk, nk))
    B = np.zeros((nk, N_STATES))
    C = np.zeros((m, nk))
    D = -Kx.copy()
    C[:, nw:] = -Ku
    if nw:
        Kw = np.asarray(Kw, float).reshape(m)
        A[0, 0] = 1.0
        B[0, State.I] = -dt
        C[:, 0] = -Kw
    A[nw:] = C  # a_c+ = c
    B[nw:] = D
    return A, B, C, D


def controller_lqg(Ad: Any, Bd: Any, Cm: Any, M: Any, Kx: Any, Ku: Any, dt: float,
                   Kw: Any | None = None, current_output: int = 0, integrated_state: int | None = None) -> tuple:
    """Filter-form LQG (optionally with an integral) of the module docstring, input y (p outputs).

    State ``[x_{k-1|k-1} (n), c_{k-2} (m), c_{k-1} (m) [, w]]``.
    ``Kx`` may be wider than 9 (augmented filters): the extra states get zero gain.
    With ``Kw``: ``w_{k+1} = w_k - dt y_k[current_output]`` (LQI), or, with
    ``integrated_state``, ``w_{k+1} = w_k - dt x_k|k[integrated_state]`` (gap integral).
    """
    Ad, Bd, Cm, M = (np.asarray(a, float) for a in (Ad, Bd, Cm, M))
    Kx, Ku = np.asarray(Kx, float), np.asarray(Ku, float)
    n, m, p = Ad.shape[0], Bd.shape[1], Cm.shape[0]
    Kxx = np.zeros((m, n))
    Kxx[:, :Kx.shape[1]] = Kx
    G = np.eye(n) - M @ Cm
    nw = 0 if Kw is None else 1
    nk = n + 2 * m + nw
    A = np.zeros((nk, nk))
    B = np.zeros((nk, p))
    sx, s2, s1 = slice(0, n), slice(n, n + m), slice(n + m, n + 2 * m)
    # posterior xh = G Ad x + G Bd a2 + M y
    A[sx, sx] = G @ Ad
    A[sx, s2] = G @ Bd
    B[sx] = M
    # a2+ = a1
    A[s2, s1] = np.eye(m)
    # c = -Kxx xh - Ku a1 - Kw w
    Cc = np.zeros((m, nk))
    Cc[:, sx] = -Kxx @ G @ Ad
    Cc[:, s2] = -Kxx @ G @ Bd
    Cc[:, s1] = -Ku
    Dc = -Kxx @ M
    if nw:
        Kw = np.asarray(Kw, float).reshape(m)
        A[-1, -1] = 1.0
        if integrated_state is None:
            B[-1, current_output] = -dt
        else:  # the posterior's row: xh = G Ad x + G Bd a2 + M y
            r = int(integrated_state)
            A[-1, sx] = -dt * (G @ Ad)[r]
            A[-1, s2] = -dt * (G @ Bd)[r]
            B[-1] = -dt * M[r]
        Cc[:, -1] = -Kw
    A[s1] = Cc
    B[s1] = Dc
    return A, B, Cc, Dc


# ----------------------------------------------------------------------------
# loop


def loop_state_space(Ad: Any, Bd: Any, Cy: Any, ctrl: tuple, j: int) -> tuple:
    """State space ``(A, B, C, D)`` of ``L_j`` (negative-feedback convention), plant with delay.

    ``Cy``: plant output matrix seen by the controller (``C_p`` for LQG, I for state feedback).
    """
    Ad, Bd, Cy = (np.asarray(a, float) for a in (Ad, Bd, Cy))
    Ak, Bk, Ck, Dk = (np.asarray(a, float) for a in ctrl)
    n, m = Bd.shape
    nk = Ak.shape[0]
    # plant state [x; a], a = latched command; output y = Cy x
    Ap = np.zeros((n + m, n + m))
    Ap[:n, :n] = Ad
    Ap[:n, n:] = Bd
    Bp = np.zeros((n + m, m))
    Bp[n:] = np.eye(m)
    Cp = np.hstack([Cy, np.zeros((Cy.shape[0], m))])
    S = np.eye(m)
    S[j, j] = 0.0
    ej = np.zeros((m, 1))
    ej[j, 0] = 1.0
    A = np.block([[Ap + Bp @ S @ Dk @ Cp, Bp @ S @ Ck], [Bk @ Cp, Ak]])
    B = np.vstack([Bp @ ej, np.zeros((nk, 1))])
    C = -np.hstack([ej.T @ Dk @ Cp, ej.T @ Ck])
    return A, B, C, np.zeros((1, 1))


def loop_response(ss: tuple, w: np.ndarray, dt: float) -> np.ndarray:
    """Frequency response ``L(e^{j w dt})`` of a SISO discrete state space on the grid ``w``."""
    A, B, C, D = ss
    z = np.exp(1j * np.asarray(w) * dt)
    n = A.shape[0]
    mats = z[:, None, None] * np.eye(n)[None] - A[None]
    rhs = np.broadcast_to(B.astype(complex), (z.size, n, 1))
    x = np.linalg.solve(mats, rhs)
    return (C @ x)[:, 0, 0] + D[0, 0]


@dataclass(frozen=True)
class LoopResponse:
    """One broken loop: its design, channel, frequency response and margins."""

    design: str
    loop: str
    w: np.ndarray  #: rad/s
    L: np.ndarray  #: complex response
    margins: dict

    @property
    def S(self) -> np.ndarray:
        return 1.0 / (1.0 + self.L)


def margins_of(L: np.ndarray, w: np.ndarray, L_dc: complex | None = None) -> dict:
    """Gain/phase margins (``control.stability_margins`` on the FRD) and the peak |S|."""
    import warnings

    import control

    mag = np.abs(L)
    phase = np.degrees(np.angle(L))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, _sm, wpc, wgc, _wms = control.stability_margins((mag, phase, w), returnall=True)
    gm = np.atleast_1d(np.asarray(gm, float))
    pm = np.atleast_1d(np.asarray(pm, float))
    wpc = np.atleast_1d(np.asarray(wpc, float))
    wgc = np.atleast_1d(np.asarray(wgc, float))
    up = gm[np.isfinite(gm) & (gm > 1.0)]
    low = list(gm[np.isfinite(gm) & (gm > 0.0) & (gm < 1.0)])
    if L_dc is not None and abs(complex(L_dc).imag) < 1e-9 * max(1.0, abs(L_dc)) and L_dc.real < -1.0:
        low.append(1.0 / abs(L_dc.real))  # the unstable loop crosses -180 deg at DC
    pm_ok = pm[np.isfinite(pm)]
    S = np.abs(1.0 / (1.0 + L))
    i = int(np.argmax(S))
    out = {
        "gain_margin_db": float(20 * np.log10(up.min())) if up.size else math.inf,
        "gain_margin_low_db": float(20 * np.log10(max(low))) if low else -math.inf,
        "phase_margin_deg": float(np.min(np.abs(pm_ok))) if pm_ok.size else math.inf,
        "sensitivity_peak": float(S[i]),
        "sensitivity_peak_db": float(20 * np.log10(S[i])),
        "sensitivity_peak_frequency": float(w[i]),
        "crossover_frequencies": [float(v) for v in wgc[np.isfinite(wgc)]],
        "phase_crossover_frequencies": [float(v) for v in wpc[np.isfinite(wpc)]],
    }
    out["zone_a"] = out["sensitivity_peak"] < ZONE_A_PEAK
    return out


# ----------------------------------------------------------------------------
# the designs side by side


def _observer_base(estimator: Any):
    from maglev_estimator.observer import ObserverConfig

    if estimator is None:
        return ObserverConfig()
    if isinstance(estimator, ObserverConfig):
        return estimator
    if isinstance(estimator, Mapping):
        return ObserverConfig.from_mapping(estimator)
    # maglev_estimator.design.EstimatorWeights
    return ObserverConfig(q_diag=tuple(estimator.q_diag), r_diag=tuple(estimator.r_diag),
                          hall_model=getattr(estimator, "hall_model", "nonlinear_linearised"),
                          q_discretisation=getattr(estimator, "q_discretisation", "van_loan"))


def design_loops(params: ModelParams, weights: ControllerWeights, estimator: Any = None,
                 dt: float | None = None, *, ltr_settings: Iterable[Sequence] = DEFAULT_LTR_SETTINGS,
                 q_integral: float = 50.0, gap_q_integral: float | None = None,
                 n_grid: int = 4000) -> list[LoopResponse]:
    """Broken-loop responses of every design and input channel (module docstring).

    Parameters
    ----------
    weights : LQR weights (``config/controller.yaml`` ``lqr.*``).
    estimator : the running observer's configuration (``ObserverConfig``,
        ``EstimatorWeights`` or the flat ``estimator.yaml`` mapping); its
        weights give the ``lqg_configured`` and ``lqi`` rows, its other choices
        (Hall rows, Q discretisation) apply to the LTR rows too.
    ltr_settings : ``(name, q_i, q_x, q_v)`` rows of the LTR study.
    q_integral : LQI integral weight (``lqi.q_integral``).
    gap_q_integral : gap-integral weight (``gap_integral.q_integral``; None: the
        :class:`~maglev_control.levitation.LevitationConfig` default).
    """
    from maglev_estimator.observer import design_filter, ltr_observer

    dt = float(weights.loop_period if dt is None else dt)
    base = _observer_base(estimator)
    dlqr = design_discrete_lqr(params, weights, dt, delay=1)
    lqi = design_discrete_lqi(params, weights, q_integral, dt)
    if gap_q_integral is None:
        from .levitation import LevitationConfig

        gap_q_integral = LevitationConfig().gap_q_integral
    gap = design_discrete_lqi(params, weights, gap_q_integral, dt, integrated=State.X)
    w = frequency_grid(dt, n_grid)
    Ad, Bd = dlqr.Ad, dlqr.Bd
    rows: list[tuple[str, tuple, np.ndarray]] = [
        ("lqr", controller_state_feedback(dlqr.Kx, dlqr.Ku, dt), np.eye(N_STATES)),
    ]
    for name, q_i, q_x, q_v in ltr_settings:
        f = ltr_observer(q_i, q_x, q_v, params, dt, base)
        rows.append((str(name), controller_lqg(f.Ad, f.Bd, f.C, f.M, dlqr.Kx, dlqr.Ku, dt), f.C))
    f = design_filter(params, base, dt)
    rows.append(("lqg_configured", controller_lqg(f.Ad, f.Bd, f.C, f.M, dlqr.Kx, dlqr.Ku, dt), f.C))
    rows.append(("lqi", controller_lqg(f.Ad, f.Bd, f.C, f.M, lqi.Kx, lqi.Ku, dt, Kw=lqi.Kw), f.C))
    rows.append(("gap_integral", controller_lqg(f.Ad, f.Bd, f.C, f.M, gap.Kx, gap.Ku, dt, Kw=gap.Kw,
                                                integrated_state=State.X), f.C))
    out = []
    for name, ctrl, Cy in rows:
        # an augmented filter predicts more states than the plant has: pad the plant
        n_ctrl_plant = Cy.shape[1]
        Adp, Bdp = Ad, Bd
        if n_ctrl_plant > N_STATES:
            Cy = Cy[:, :N_STATES]
        for j in range(N_INPUTS):
            ss = loop_state_space(Adp, Bdp, Cy, ctrl, j)
            L = loop_response(ss, w, dt)
            L_dc = loop_response(ss, np.array([0.0]), dt)[0]
            out.append(LoopResponse(name, INPUT_NAMES[j], w, L, margins_of(L, w, L_dc)))
    return out


def margin_table(params: ModelParams, weights: ControllerWeights, estimator: Any = None,
                 dt: float | None = None, **kwargs: Any) -> list[dict]:
    """Entries ``{design, loop, gain_margin_db, phase_margin_deg, sensitivity_peak, ...}``.

    One per design (``lqr``, the LTR rows, ``lqg_configured``, ``lqi``, ``gap_integral``) and
    input channel (``e``, ``uy``, ``uz``); strict JSON: a margin that does not
    exist (``inf``) is ``None``. See :func:`design_loops`.
    """
    def clean(v: Any) -> Any:
        return None if isinstance(v, float) and not math.isfinite(v) else v

    return [{"design": r.design, "loop": r.loop, **{k: clean(v) for k, v in r.margins.items()}}
            for r in design_loops(params, weights, estimator, dt, **kwargs)]


def format_margin_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Text table of :func:`margin_table`."""
    lines = [f"{'design':<16}{'loop':<5}{'GM dB':>8}{'GMlow dB':>10}{'PM deg':>8}{'|S|max':>8}"
             f"{'zone A':>8}"]
    for r in rows:
        f = {k: (math.inf if r[k] is None else r[k]) for k in ("gain_margin_db", "phase_margin_deg")}
        low = -math.inf if r["gain_margin_low_db"] is None else r["gain_margin_low_db"]
        lines.append(f"{r['design']:<16}{r['loop']:<5}{f['gain_margin_db']:8.2f}"
                     f"{low:10.2f}{f['phase_margin_deg']:8.1f}"
                     f"{r['sensitivity_peak']:8.3f}{('yes' if r['zone_a'] else 'NO'):>8}")
    return "\n".join(lines)


def plot_loops(loops: Sequence[LoopResponse], directory: Any) -> list[str]:
    """Write Nyquist and Bode PNGs per input channel (Figs 4.5-4.8, 6.11); returns the paths."""
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(directory, exist_ok=True)
    paths = []
    for loop in INPUT_NAMES:
        sel = [r for r in loops if r.loop == loop]
        fig, ax = plt.subplots(figsize=(6, 6))
        for r in sel:
            ax.plot(r.L.real, r.L.imag, label=r.design)
            ax.plot(r.L.real, -r.L.imag, color=ax.lines[-1].get_color(), alpha=0.3)
        th = np.linspace(0, 2 * np.pi, 200)
        ax.plot(-1 + np.cos(th) / ZONE_A_PEAK, np.sin(th) / ZONE_A_PEAK, "k:", label="|S| = 3")
        ax.plot([-1], [0], "r+", ms=12)
        ax.set_xlim(-3, 1)
        ax.set_ylim(-2, 2)
        ax.set_aspect("equal")
        ax.grid(True)
        ax.set_xlabel("Re L")
        ax.set_ylabel("Im L")
        ax.set_title(f"Nyquist, loop broken at input {loop} (discrete, delay included)")
        ax.legend(fontsize=8)
        p = os.path.join(str(directory), f"nyquist_{loop}.png")
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
        for r in sel:
            hz = r.w / (2 * np.pi)
            a1.semilogx(hz, 20 * np.log10(np.abs(r.L)), label=r.design)
            a2.semilogx(hz, np.degrees(np.unwrap(np.angle(r.L))))
        a1.axhline(0, color="k", lw=0.5)
        a1.set_ylabel("|L| dB")
        a2.set_ylabel("phase deg")
        a2.set_xlabel("Hz")
        a1.grid(True, which="both")
        a2.grid(True, which="both")
        a1.legend(fontsize=8)
        a1.set_title(f"Bode, loop broken at input {loop}")
        p = os.path.join(str(directory), f"bode_{loop}.png")
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths
