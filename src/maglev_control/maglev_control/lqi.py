"""Discrete LQI designs with the one-sample delay (pure): constant current (6.2)-(6.7), or gap integral.

The source's LQI adds the integral of the current error to the LQR state,
``w = int (r - i) dt`` with ``r = 0`` on deviations (6.3)-(6.4), and solves
the LQR of the extended system with ``Q_e = diag(50, ..., 50, 200, 200, 50)``
(the last entry weighs ``w``) and ``R_e = diag(1, 200, 200)`` (6.7).

What runs here is the discrete version at the loop period ``dt``, designed on
exactly the recursion the controller executes::

    xi_k    = [x_k; w_k; c_{k-1}]                    (9 + 1 + 3)
    x_{k+1} = Ad x_k + Bd c_{k-1}                   (command delay, docs/architecture.md)
    w_{k+1} = w_k - dt (i_k - I_eq)                 (rectangular integral of the sampled current)
    c_k     = -Kx x_k - Kw w_k - Ku c_{k-1}

Cost per period: the exact sampled cost of ``x' Q x`` with the delayed command
held (:func:`maglev_model.synthesis.sampled_state_cost`, as the LQR of
:mod:`maglev_control.design`), plus ``q_w dt w_k^2`` and ``R_e dt`` on the new
command. The integral weight ``q_w`` is ``lqi.q_integral`` of
``config/controller.yaml`` (50, (6.7)); with it the integral pole is about
-0.84 rad/s, slow enough not to cost phase margin (Fig. 6.11), fast enough
for a drift whose time constant is minutes.

The same recursion on another state, ``integrated = State.X``, is the gap
integral of the ``gap_integral`` law (not in the source)::

    w_{k+1} = w_k - dt x_k|k                        (x: estimated gap deviation, m)

It holds the *estimated* gap at the reference whatever the force and
resistance constants of the plant are: the Table 4.1 observer's position
follows the Hall sensors, whose reading depends on the gap and the current
only, not on m, k or R (``docs/control.md``: measured limits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maglev_model import synthesis
from maglev_model.linear import augment_input_delay, discretize, linear_model
from maglev_model.params import ModelParams
from maglev_model.signals import N_INPUTS, N_STATES, State
from maglev_model.validation import check_nonnegative, check_positive

from .design import ControllerWeights

__all__ = ["LqiDesign", "design_discrete_lqi"]


@dataclass(frozen=True)
class LqiDesign:
    """Discrete LQI gains: ``c_k = -Kx x_k - Kw w_k - Ku c_{k-1}``."""

    dt: float
    q_integral: float
    K: np.ndarray  #: (3, 13) on [x (9), w (1), c_{k-1} (3)]
    Kx: np.ndarray  #: (3, 9)
    Kw: np.ndarray  #: (3,)
    Ku: np.ndarray  #: (3, 3)
    Aa: np.ndarray  #: (13, 13)
    Ba: np.ndarray  #: (13, 3)
    poles: np.ndarray  #: z-plane

    @property
    def poles_s(self) -> np.ndarray:
        """Continuous equivalents log(z)/dt of the non-zero poles (rad/s)."""
        z = self.poles[np.abs(self.poles) > 1e-12]
        return np.log(z.astype(complex)) / self.dt

    @property
    def integral_pole(self) -> complex:
        """The slowest continuous-equivalent pole (the integrator's)."""
        s = self.poles_s
        return complex(s[np.argmin(np.abs(s))])


def design_discrete_lqi(params: ModelParams, weights: ControllerWeights, q_integral: float = 50.0,
                        dt: float | None = None, integrated: int = State.I) -> LqiDesign:
    """Discrete LQI of the module docstring at ``dt`` (default ``weights.loop_period``).

    Parameters
    ----------
    weights : the LQR weights Q_f, R_f (the first 9 / 3 entries of Q_e, R_e).
    q_integral : weight of the integral ``w``, the 10th entry of Q_e: 50 in
        (6.7) for the current integral (A^-2 s^-2); (m s)^-2 for the gap integral.
    integrated : the state whose deviation is integrated, ``State.I`` (the
        source's LQI) or ``State.X`` (gap integral).

    Returns
    -------
    LqiDesign
        Gains on ``[x (9), w, c_{k-1} (3)]`` and the closed-loop poles.
    """
    dt = check_positive("period", weights.loop_period if dt is None else dt, "s")
    q_integral = check_nonnegative("lqi.q_integral", q_integral)
    model = linear_model(params)
    disc = discretize(model, dt)
    n, m = N_STATES, N_INPUTS
    Ad1, Ba1 = augment_input_delay(disc.Ad, disc.Bd, 1)  # [x; c_{k-1}]
    Qx = synthesis.sampled_state_cost(model.A, model.B, weights.Q, dt, 1)  # on [x; c_{k-1}]
    size = n + 1 + m
    # reorder to [x; w; c_{k-1}]
    idx_x = np.r_[0:n]
    idx_c = np.r_[n + 1:size]
    Aa = np.zeros((size, size))
    Aa[np.ix_(idx_x, idx_x)] = Ad1[:n, :n]
    Aa[np.ix_(idx_x, idx_c)] = Ad1[:n, n:]
    Aa[n, int(integrated)] = -dt
    Aa[n, n] = 1.0
    Ba = np.zeros((size, m))
    Ba[idx_c] = Ba1[n:]
    Qa = np.zeros((size, size))
    keep = np.r_[idx_x, idx_c]
    Qa[np.ix_(keep, keep)] = Qx
    Qa[n, n] = q_integral * dt
    Ra = weights.R * dt
    K, _P, poles = synthesis.lqr_discrete(Aa, Ba, Qa, Ra)
    return LqiDesign(dt=dt, q_integral=q_integral, K=K, Kx=K[:, :n], Kw=K[:, n].copy(),
                     Ku=K[:, n + 1:], Aa=Aa, Ba=Ba, poles=poles)
