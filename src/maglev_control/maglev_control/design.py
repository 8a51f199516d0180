"""LQR design of the levitation / vibration controller (pure, no rclpy).

Continuous design (4.7)-(4.9) on (A_p, B_p) of (2.39) with the weights of
(4.22) / Table 4.1 (``config/controller.yaml``: ``lqr.q_diag``,
``lqr.r_diag``), and the discrete design that actually runs at the loop
period ``dt`` with the one-sample command delay of docs/architecture.md:

    xi_k = [x_k; c_{k-1}],   xi_{k+1} = Aa xi_k + Ba c_k,
    Aa = [[Ad, Bd], [0, 0]],  Ba = [0; I]        (maglev_model.linear.augment_input_delay)
    c_k = -K xi_k = -Kx x_k - Ku c_{k-1}

``(Ad, Bd)`` is the zero-order-hold sampling of (A_p, B_p). The discrete
weights are the exact sampling of the continuous cost
``int (x'Q_f x + u'R_f u) dt``: ``Qa`` = Van Loan integral of ``x'Q_f x`` over
one period with the delayed command held (it depends on ``xi_k`` only), and
``R_f dt`` for the new command (``maglev_model.synthesis.sampled_state_cost``).
``cost="euler"`` uses ``blkdiag(Q_f, 0) dt`` instead.

:func:`design_report` builds the JSON-friendly report of ``./maglev design``
(it also runs the estimator design of :mod:`maglev_estimator.design`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from maglev_model import synthesis
from maglev_model.linear import (
    augment_input_delay,
    discretize,
    linear_model,
    pbh_controllable,
    pbh_observable,
)
from maglev_model.params import ModelParams, cross_check
from maglev_model.signals import N_INPUTS, N_STATES, STATE_NAMES
from maglev_model.validation import check_choice, check_int, check_positive
from maglev_model.weights import DiagonalWeights

__all__ = [
    "TABLE_4_1_LQR_POLES",
    "ControllerWeights",
    "DiscreteLqrDesign",
    "LqrDesign",
    "controller_weights_from_dict",
    "design_discrete_lqr",
    "design_lqr",
    "design_report",
    "format_report",
    "load_controller_weights",
]

#: Closed-loop LQR poles printed in Table 4.1 (rad/s).
TABLE_4_1_LQR_POLES = (
    -1.50e3, -1.50e3, -62.9 + 16.5j, -62.9 - 16.5j, -41.2,
    -2.58 + 15.0j, -2.58 - 15.0j, -2.58 + 15.0j, -2.58 - 15.0j,
)


@dataclass(frozen=True)
class ControllerWeights(DiagonalWeights):
    """LQR weights and loop period (``config/controller.yaml``).

    ``q_diag``: diagonal of Q_f on xp (9), SI units of xp^-2; ``r_diag``:
    diagonal of R_f on up (3), (V^-2, (m/s)^-2); ``loop_period``: control
    period dt (s); ``plant_file``: plant.yaml path ("" = installed/repo
    default). Checked and read by :class:`maglev_model.weights.DiagonalWeights`.
    """

    PREFIX: ClassVar[str] = "lqr"
    R_SIZE: ClassVar[int] = N_INPUTS
    CONFIG_FILE: ClassVar[str] = "controller.yaml"
    FILE_PARAMETER: ClassVar[str] = "controller_file"


#: Weights from flat ROS parameter names (``lqr.q_diag`` ...); other keys ignored.
controller_weights_from_dict = ControllerWeights.from_dict

#: Read ``controller.yaml`` (``None`` = installed/repo ``config/controller.yaml``).
load_controller_weights = ControllerWeights.load


@dataclass(frozen=True)
class LqrDesign:
    """Continuous LQR: ``up = -K xp``; poles of ``A_p - B_p K`` (rad/s)."""

    K: np.ndarray  #: (3, 9)
    P: np.ndarray  #: Riccati solution (4.9)
    poles: np.ndarray  #: (9,) complex
    Q: np.ndarray
    R: np.ndarray


def design_lqr(params: ModelParams, weights: ControllerWeights) -> LqrDesign:
    """Continuous LQR (4.7)-(4.9) on (A_p, B_p) with ``weights``."""
    model = linear_model(params)
    K, P, poles = synthesis.lqr_continuous(model.A, model.B, weights.Q, weights.R)
    return LqrDesign(K=K, P=P, poles=poles, Q=weights.Q, R=weights.R)


@dataclass(frozen=True)
class DiscreteLqrDesign:
    """Discrete LQR at period ``dt`` with a ``delay``-sample command delay.

    ``c_k = -Kx x_k - Ku [c_{k-delay}; ...; c_{k-1}]``, ``K = [Kx, Ku]``.
    """

    dt: float  #: s
    delay: int  #: samples
    K: np.ndarray  #: (3, 9 + 3 delay)
    Kx: np.ndarray  #: (3, 9)
    Ku: np.ndarray  #: (3, 3 delay)
    P: np.ndarray  #: discrete Riccati solution
    poles: np.ndarray  #: z-plane, eig(Aa - Ba K)
    Ad: np.ndarray  #: ZOH plant (9 x 9)
    Bd: np.ndarray  #: (9 x 3)
    Aa: np.ndarray  #: augmented (9 + 3 delay)
    Ba: np.ndarray
    Qa: np.ndarray  #: augmented state weight used
    Ra: np.ndarray  #: input weight used
    cost: str

    @property
    def poles_s(self) -> np.ndarray:
        """Equivalent continuous poles ``log(z)/dt`` (rad/s) of the non-zero z poles."""
        z = self.poles[np.abs(self.poles) > 1e-12]
        return np.log(z.astype(complex)) / self.dt


def design_discrete_lqr(
    params: ModelParams,
    weights: ControllerWeights,
    dt: float | None = None,
    delay: int = 1,
    cost: str = "sampled",
) -> DiscreteLqrDesign:
    """Discrete LQR at ``dt`` (default ``weights.loop_period``) including the delay.

    Parameters
    ----------
    delay : command delay in samples (architecture: 1).
    cost : ``"sampled"`` (exact sampling of the continuous cost, default) or
        ``"euler"`` (``blkdiag(Q_f, 0) dt``, ``R_f dt``).
    """
    dt = check_positive("period", weights.loop_period if dt is None else dt, "s")
    delay = check_int("delay", delay, low=0)
    check_choice("cost", cost, ("sampled", "euler"))
    model = linear_model(params)
    disc = discretize(model, dt)
    Aa, Ba = augment_input_delay(disc.Ad, disc.Bd, delay)
    if cost == "sampled":
        Qa = synthesis.sampled_state_cost(model.A, model.B, weights.Q, dt, delay)
    else:
        Qa = np.zeros_like(Aa)
        Qa[:N_STATES, :N_STATES] = weights.Q * dt
    Ra = weights.R * dt
    K, P, poles = synthesis.lqr_discrete(Aa, Ba, Qa, Ra)
    return DiscreteLqrDesign(
        dt=dt, delay=delay, K=K, Kx=K[:, :N_STATES], Ku=K[:, N_STATES:], P=P, poles=poles,
        Ad=np.asarray(disc.Ad), Bd=np.asarray(disc.Bd), Aa=Aa, Ba=Ba, Qa=Qa, Ra=Ra, cost=cost,
    )


# ----------------------------------------------------------------------------
# report


def _matrix(a: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(a)]


def _worst(matches: list[tuple[complex, complex, float]]) -> float:
    return max(rel for _, _, rel in matches)


def design_report(
    params: ModelParams,
    controller: ControllerWeights,
    estimator: Any,
    period: float | None = None,
) -> dict[str, Any]:
    """Everything ``./maglev design`` prints, as a JSON-friendly dict.

    Parameters
    ----------
    params : plant model.
    controller : LQR weights (:class:`ControllerWeights`).
    estimator : Kalman weights (``maglev_estimator.design.EstimatorWeights``).
    period : discrete period (s); default ``controller.loop_period``.
    """
    from maglev_estimator import design as est  # the report spans both designs

    dt = check_positive("period", controller.loop_period if period is None else period, "s")
    p = params.plant
    model = linear_model(params, estimator.hall_model)
    open_loop = np.linalg.eigvals(model.A)

    lqr = design_lqr(params, controller)
    obs = est.design_observer(params, estimator)
    dlqr = design_discrete_lqr(params, controller, dt, delay=1)
    dkf = est.design_discrete_kalman(params, estimator, dt)

    ok_c, pbh_c = pbh_controllable(model.A, model.B)
    ok_o, pbh_o = pbh_observable(model.A, model.C)
    lqr_match = synthesis.match_poles(lqr.poles, TABLE_4_1_LQR_POLES)
    obs_match = synthesis.match_poles(obs.poles, est.TABLE_4_1_OBSERVER_POLES)
    sigma = dkf.sigma_post
    sigma_prior = dkf.sigma_prior

    report = {
        "derived": {
            "X": p.X,
            "L1": p.L1,
            "I_eq": p.I_eq,
            "I1_table": p.I1,
            "E1": p.E1,
            "k_x": p.k_x,
            "k_i": p.k_i,
            "k_v": p.k_v,
            "w_n": p.w_n,
            "period": p.natural_period,
            "zeta": p.zeta,
            "sqrt_kx_over_m": math.sqrt(p.k_x / p.m),
            "open_loop_poles": synthesis.poles_to_pairs(open_loop),
            "unstable_pole": float(max(open_loop.real)),
            "cross_check": [
                {"name": n, "printed": a, "derived": b, "relative_difference": r}
                for n, a, b, r in cross_check(params)
            ],
        },
        "pbh": {
            "controllable": bool(ok_c),
            "observable": bool(ok_o),
            "controllability": pbh_c.as_dict(),
            "observability": pbh_o.as_dict(),
        },
        "continuous": {
            "lqr_poles": synthesis.poles_to_pairs(lqr.poles),
            "lqr_gain": _matrix(lqr.K),
            "observer_poles": synthesis.poles_to_pairs(obs.poles),
            "observer_gain": _matrix(obs.K),
            "hall_model": estimator.hall_model,
            "table_4_1": {
                "lqr_worst_relative_error": _worst(lqr_match),
                "observer_worst_relative_error": _worst(obs_match),
            },
        },
        "discrete": {
            "period": dt,
            "delay_samples": dlqr.delay,
            "lqr_cost": dlqr.cost,
            "lqr_poles_z": synthesis.poles_to_pairs(dlqr.poles),
            "lqr_poles_s": synthesis.poles_to_pairs(dlqr.poles_s),
            "lqr_max_abs_pole": float(np.max(np.abs(dlqr.poles))),
            "lqr_gain": _matrix(dlqr.K),
            "lqr_gain_state": _matrix(dlqr.Kx),
            "lqr_gain_delayed_input": _matrix(dlqr.Ku),
            "q_discretisation": dkf.q_discretisation,
            "kalman_filter_gain": _matrix(dkf.M),
            "kalman_predictor_gain": _matrix(dkf.L),
            "kalman_poles_z": synthesis.poles_to_pairs(dkf.poles),
            "predicted_sigma": {n: float(v) for n, v in zip(STATE_NAMES, sigma)},
            "predicted_sigma_prior": {n: float(v) for n, v in zip(STATE_NAMES, sigma_prior)},
        },
    }
    from . import margins  # loop margins at the plant input, side by side (maglev_control.margins)

    report["margins"] = margins.margin_table(params, controller, estimator, dt)
    return report


def _poles_text(pairs: list[list[float]]) -> str:
    parts = []
    for re, im in pairs:
        if im < 0:
            continue  # print each conjugate pair once
        parts.append(f"{re:.4g}" if im == 0 else f"{re:.4g}±{im:.4g}j")
    return ", ".join(parts)


def format_report(report: Mapping[str, Any]) -> str:
    """Human-readable text of :func:`design_report`."""
    d, c, z, pbh = report["derived"], report["continuous"], report["discrete"], report["pbh"]
    lines = ["Derived plant constants (Table 2.1, (2.31)-(2.34))"]
    rows = [
        ("I_eq = X sqrt(m g/k)", d["I_eq"], "A"),
        ("I1 (Table 2.1)", d["I1_table"], "A"),
        ("E1 = R I_eq", d["E1"], "V"),
        ("L1 = Q/X + L0", d["L1"], "H"),
        ("k_x", d["k_x"], "N/m"),
        ("k_i", d["k_i"], "N/A"),
        ("k_v", d["k_v"], "N s/m"),
        ("sqrt(k_x/m)", d["sqrt_kx_over_m"], "rad/s"),
        ("w_n = sqrt(k_y/m)", d["w_n"], "rad/s"),
        ("natural period", d["period"], "s"),
        ("zeta", d["zeta"], "-"),
    ]
    lines += [f"  {n:<24}{v:>14.6g}  {u}" for n, v, u in rows]
    lines.append(f"  open-loop poles: {_poles_text(d['open_loop_poles'])}")
    lines.append("  cross-check (printed vs derived):")
    for row in d["cross_check"]:
        lines.append(
            f"    {row['name']:<8}{row['printed']:>12.6g}{row['derived']:>14.6g}"
            f"   {100 * row['relative_difference']:.2f} %"
        )
    cc, oo = pbh["controllability"], pbh["observability"]
    lines.append(
        f"PBH: controllable={pbh['controllable']} (rank {cc['rank']}/{cc['n']}, Kalman rank "
        f"{cc['kalman_rank']}), observable={pbh['observable']} (rank {oo['rank']}/{oo['n']}, "
        f"Kalman rank {oo['kalman_rank']})"
    )
    lines.append("Continuous design (Table 4.1)")
    lines.append(f"  LQR poles:      {_poles_text(c['lqr_poles'])}")
    lines.append(f"  observer poles: {_poles_text(c['observer_poles'])}  (Hall rows: {c['hall_model']})")
    t = c["table_4_1"]
    lines.append(
        f"  worst relative error vs Table 4.1: LQR {100 * t['lqr_worst_relative_error']:.2f} %, "
        f"observer {100 * t['observer_worst_relative_error']:.2f} %"
    )
    lines.append(f"Discrete design, period {z['period']:g} s, {z['delay_samples']}-sample command delay")
    lines.append(f"  LQR poles (s-equivalent): {_poles_text(z['lqr_poles_s'])}")
    lines.append(f"  LQR max |z|: {z['lqr_max_abs_pole']:.6f}")
    lines.append(f"  Kalman filter (Q_d: {z['q_discretisation']}) predicted 1-sigma error (a posteriori):")
    units = {"x": ("um", 1e6), "y": ("um", 1e6), "z": ("um", 1e6), "i": ("mA", 1e3)}
    for name, value in z["predicted_sigma"].items():
        unit, scale = units.get(name, ("mm/s", 1e3))
        lines.append(f"    {name:<8}{value * scale:>12.4g} {unit}")
    return "\n".join(lines)
