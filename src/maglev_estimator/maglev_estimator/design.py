"""Kalman observer / filter design of the state estimator (pure, no rclpy).

Continuous observer (4.2)-(4.5) on (A_p, C_p)::

    xhat' = (A_p - K C_p) xhat + B_p u + K y,   K = P C_p^T R_k^-1
    A_p P + P A_p^T - P C_p^T R_k^-1 C_p P + G Q_k G^T = 0,   G = I

with Q_k = diag(1e-3, 1, 1e-3, 1, 1e-3, 1, 100, 100, 100) and R_k = 5e-6 I7
(Table 4.1; ``config/estimator.yaml``: ``kalman.q_diag``, ``kalman.r_diag``).
Process noise entering every state (G = I) reproduces the observer poles of
Table 4.1 (tested).

Discrete steady-state Kalman filter at the period ``dt`` (what runs)::

    x_{k+1} = Ad x_k + Bd u_k + w_k,   y_k = C x_k + v_k
    E[w w^T] = Q_d,  E[v v^T] = R_d

``(Ad, Bd)``: zero-order hold; ``u_k`` is the input *reported as applied*
over ``[t_k, t_{k+1})`` (docs/architecture.md), so the filter needs no delay
state. ``Q_d`` (``kalman.q_discretisation``): ``"van_loan"`` (default) is the
exact covariance of the continuous white noise of intensity Q_k accumulated
over one period, ``int_0^dt e^{A s} Q_k e^{A^T s} ds``; ``"euler"`` is
``Q_k dt``. At 1 kHz they differ in the y_dot, z_dot and slider entries
(1/T = 1000 rad/s is not slow against 1/dt: Van Loan's y_dot entry is 18x
Euler's), but the predicted position errors agree within 1 %. ``R_d = R_k``: the source obtained R_k
as the covariance of the measured samples (Sec. 4.3), i.e. a per-sample
covariance, and uses it unchanged as the intensity of its continuous design.

Gains (see :class:`maglev_model.synthesis.DiscreteKalman`)::

    M = P C^T (C P C^T + R_d)^-1     filter (measurement-update) gain, used here
    L = Ad M                         predictor gain = python-control dlqe's L

with ``P`` the a-priori steady-state covariance. The a-posteriori covariance
``(I - M C) P`` gives the filter's own predicted 1-sigma error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from maglev_model import synthesis
from maglev_model.hall import HALL_MODELS
from maglev_model.linear import DiscreteModel, discretize, linear_model
from maglev_model.params import ModelParams
from maglev_model.signals import N_OUTPUTS
from maglev_model.validation import check_choice, check_positive
from maglev_model.weights import DiagonalWeights

__all__ = [
    "Q_DISCRETISATIONS",
    "TABLE_4_1_OBSERVER_POLES",
    "DiscreteKalmanDesign",
    "EstimatorWeights",
    "ObserverDesign",
    "design_discrete_kalman",
    "design_observer",
    "estimator_weights_from_dict",
    "load_estimator_weights",
    "process_noise_covariance",
]

#: Observer poles printed in Table 4.1 (rad/s).
TABLE_4_1_OBSERVER_POLES = (-1.50e4, -4.58e3, -4.58e3, -1.00e3, -954.0, -954.0, -76.1, -76.1, -31.6)

#: Accepted values of ``kalman.q_discretisation``.
Q_DISCRETISATIONS = ("van_loan", "euler")


@dataclass(frozen=True)
class EstimatorWeights(DiagonalWeights):
    """Kalman weights and period (``config/estimator.yaml``).

    ``q_diag``: diagonal of Q_k (9), intensity (state unit^2/s); ``r_diag``:
    diagonal of R_k (7), (A^2, V^2, (m/s)^2); ``loop_period``: estimator
    period dt (s); ``plant_file``: plant.yaml path ("" = default). Checked and
    read by :class:`maglev_model.weights.DiagonalWeights`, with the two fields
    of the filter's own below.
    """

    PREFIX: ClassVar[str] = "kalman"
    R_SIZE: ClassVar[int] = N_OUTPUTS
    CONFIG_FILE: ClassVar[str] = "estimator.yaml"
    FILE_PARAMETER: ClassVar[str] = "estimator_file"

    hall_model: str = "nonlinear_linearised"  #: Hall rows of C_p
    #: Q_d from Q_k (see the module docstring), read from ``kalman.q_discretisation``
    q_discretisation: str = field(default="van_loan", metadata={"key": "{prefix}.q_discretisation"})

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("hall_model", self.hall_model, HALL_MODELS)
        check_choice("kalman.q_discretisation", self.q_discretisation, Q_DISCRETISATIONS)


#: Weights from flat ROS parameter names (``kalman.q_diag`` ...); other keys ignored.
estimator_weights_from_dict = EstimatorWeights.from_dict

#: Read ``estimator.yaml`` (``None`` = installed/repo ``config/estimator.yaml``).
load_estimator_weights = EstimatorWeights.load


@dataclass(frozen=True)
class ObserverDesign:
    """Continuous Kalman observer (4.2)-(4.5)."""

    K: np.ndarray  #: (9, 7) observer gain P C^T R^-1 (4.4)
    P: np.ndarray  #: error covariance (4.5)
    poles: np.ndarray  #: eig(A_p - K C_p) (rad/s)
    hall_model: str


def design_observer(params: ModelParams, weights: EstimatorWeights) -> ObserverDesign:
    """Continuous Kalman observer on (A_p, C_p) with G = I."""
    model = linear_model(params, weights.hall_model)
    K, P, poles = synthesis.kalman_continuous(model.A, model.C, weights.Q, weights.R)
    return ObserverDesign(K=K, P=P, poles=poles, hall_model=weights.hall_model)


def process_noise_covariance(A: Any, Qc: Any, dt: float, method: str = "van_loan") -> np.ndarray:
    """Per-period process covariance Q_d from the intensity Qc (see module doc)."""
    check_choice("kalman.q_discretisation", method, Q_DISCRETISATIONS)
    dt = check_positive("period", dt, "s")
    if method == "van_loan":
        return synthesis.van_loan(A, Qc, dt)
    return np.asarray(Qc, dtype=float) * dt


@dataclass(frozen=True)
class DiscreteKalmanDesign:
    """Steady-state discrete Kalman filter at period ``dt`` (filter form)."""

    dt: float  #: s
    hall_model: str
    q_discretisation: str
    model: DiscreteModel  #: ZOH model the filter predicts with
    kalman: synthesis.DiscreteKalman  #: gains and covariances

    @property
    def M(self) -> np.ndarray:
        """Filter (measurement-update) gain (9, 7)."""
        return self.kalman.M

    @property
    def L(self) -> np.ndarray:
        """Predictor gain Ad M (9, 7) (= control.dlqe's gain)."""
        return self.kalman.L

    @property
    def poles(self) -> np.ndarray:
        """Error-dynamics poles eig(Ad - L C) (z-plane)."""
        return self.kalman.poles

    @property
    def sigma_post(self) -> np.ndarray:
        """Predicted 1-sigma error after the update, per state (xp units)."""
        return self.kalman.sigma_post

    @property
    def sigma_prior(self) -> np.ndarray:
        """Predicted 1-sigma error before the update, per state."""
        return self.kalman.sigma_prior


def design_discrete_kalman(
    params: ModelParams, weights: EstimatorWeights, dt: float | None = None
) -> DiscreteKalmanDesign:
    """Steady-state discrete Kalman filter at ``dt`` (default ``weights.loop_period``)."""
    dt = check_positive("period", weights.loop_period if dt is None else dt, "s")
    model = linear_model(params, weights.hall_model)
    disc = discretize(model, dt)
    Qd = process_noise_covariance(model.A, weights.Q, dt, weights.q_discretisation)
    kalman = synthesis.kalman_discrete(disc.Ad, disc.C, Qd, weights.R)
    return DiscreteKalmanDesign(
        dt=dt,
        hall_model=weights.hall_model,
        q_discretisation=weights.q_discretisation,
        model=disc,
        kalman=kalman,
    )
