"""Linear plant model (2.39), (3.24), discretisation, input delay, PBH tests.

The thesis prints B_p but not A_p. A_p is built here from the linearised
equations (2.33)-(2.38) (with the resistance term -R/L1, SPEC erratum of
(2.34)); the tests check it against the numerical Jacobian of
:func:`maglev_model.dynamics.derivative`::

    x_ddot  = (k_x/m) x + (k_i/m) i                              (2.33)
    i_dot   = (k_v/L1) x_dot - (R/L1) i + (1/L1) e               (2.34)
    y_ddot  = -(k_y/m) y - (c_y/m) y_dot + (1/T) ys_dot - (1/T) uy   (2.37)
    z_ddot  = -(k_z/m) z - (c_z/m) z_dot + (1/T) zs_dot - (1/T) uz   (2.38)
    ys_ddot = -(1/T) ys_dot + (1/T) uy                           (2.35)
    zs_ddot = -(1/T) zs_dot + (1/T) uz                           (2.36)

Output (3.24) with the Hall rows of (3.23) or (6.1)
(:func:`maglev_model.hall.hall_rows`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.signal

from .hall import HALL_MODELS, hall_rows
from .params import ModelParams
from .signals import (
    INPUT_NAMES,
    N_INPUTS,
    N_OUTPUTS,
    N_STATES,
    OUTPUT_NAMES,
    STATE_NAMES,
    Input,
    Output,
    State,
)
from .validation import check_choice, check_int, check_positive, check_shape

__all__ = [
    "DiscreteModel",
    "LinearModel",
    "PbhResult",
    "augment_input_delay",
    "augment_output_delay",
    "discretize",
    "discretize_matrices",
    "input_matrix",
    "linear_model",
    "output_matrix",
    "pbh_controllable",
    "pbh_observable",
    "state_matrix",
]


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


def state_matrix(params: ModelParams) -> np.ndarray:
    """A_p of (2.39), 9 x 9 (1/s and mixed SI units), from (2.33)-(2.38)."""
    p = params.plant
    A = np.zeros((N_STATES, N_STATES))
    S = State
    A[S.X, S.X_DOT] = 1.0
    A[S.X_DOT, S.X] = p.k_x / p.m
    A[S.X_DOT, S.I] = p.k_i / p.m
    A[S.Y, S.Y_DOT] = 1.0
    A[S.Y_DOT, S.Y] = -p.k_y / p.m
    A[S.Y_DOT, S.Y_DOT] = -p.c_y / p.m
    A[S.Y_DOT, S.YS_DOT] = 1.0 / p.T
    A[S.Z, S.Z_DOT] = 1.0
    A[S.Z_DOT, S.Z] = -p.k_z / p.m
    A[S.Z_DOT, S.Z_DOT] = -p.c_z / p.m
    A[S.Z_DOT, S.ZS_DOT] = 1.0 / p.T
    A[S.I, S.X_DOT] = p.k_v / p.L1
    A[S.I, S.I] = -p.R / p.L1
    A[S.YS_DOT, S.YS_DOT] = -1.0 / p.T
    A[S.ZS_DOT, S.ZS_DOT] = -1.0 / p.T
    return A


def input_matrix(params: ModelParams) -> np.ndarray:
    """B_p of (2.39), 9 x 3."""
    p = params.plant
    B = np.zeros((N_STATES, N_INPUTS))
    B[State.Y_DOT, Input.UY] = -1.0 / p.T
    B[State.Z_DOT, Input.UZ] = -1.0 / p.T
    B[State.I, Input.E] = 1.0 / p.L1
    B[State.YS_DOT, Input.UY] = 1.0 / p.T
    B[State.ZS_DOT, Input.UZ] = 1.0 / p.T
    return B


def output_matrix(params: ModelParams, hall_model: str = "nonlinear_linearised") -> np.ndarray:
    """C_p of (3.24), 7 x 9, Hall rows from (3.23) or (6.1)."""
    C = np.zeros((N_OUTPUTS, N_STATES))
    C[Output.I, State.I] = 1.0
    C[Output.H1 : Output.H4 + 1, :] = hall_rows(params, hall_model)
    C[Output.YS_DOT, State.YS_DOT] = 1.0
    C[Output.ZS_DOT, State.ZS_DOT] = 1.0
    return C


@dataclass(frozen=True)
class LinearModel:
    """Continuous linear model ``xp' = A xp + B up, yp = C xp + D up``.

    Deviations from the equilibrium ``i = I_eq`` (A), ``e = E1`` (V).
    Arrays are read-only.
    """

    A: np.ndarray  #: 9 x 9
    B: np.ndarray  #: 9 x 3
    C: np.ndarray  #: 7 x 9
    D: np.ndarray  #: 7 x 3 (zero)
    hall_model: str
    I_eq: float  #: operating current (A)
    E1: float  #: operating voltage (V)
    state_names: tuple[str, ...] = STATE_NAMES
    input_names: tuple[str, ...] = INPUT_NAMES
    output_names: tuple[str, ...] = OUTPUT_NAMES

    def ss(self):
        """The model as a ``control.StateSpace``."""
        import control

        return control.ss(self.A, self.B, self.C, self.D)


@dataclass(frozen=True)
class DiscreteModel:
    """Zero-order-hold model ``x_{k+1} = Ad x_k + Bd u_k, y_k = C x_k + D u_k``.

    ``u_k`` is the input held over ``[t_k, t_{k+1})``. With the one-sample
    command delay of the architecture, the command computed at k is
    ``u_{k+1}``; see :func:`augment_input_delay`.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float  #: sample period (s)
    hall_model: str
    I_eq: float
    E1: float
    state_names: tuple[str, ...] = STATE_NAMES
    input_names: tuple[str, ...] = INPUT_NAMES
    output_names: tuple[str, ...] = OUTPUT_NAMES
    method: str = field(default="zoh")


def linear_model(params: ModelParams, hall_model: str = "nonlinear_linearised") -> LinearModel:
    """Continuous linear model (2.39) + (3.24) with the chosen Hall rows.

    Parameters
    ----------
    hall_model : ``"nonlinear_linearised"`` ((3.23) at I_eq, the exact
        Jacobian of (3.16)) or ``"per_sensor"`` ((6.1), Table 6.1).
    """
    check_choice("hall_model", hall_model, HALL_MODELS)
    return LinearModel(
        A=_frozen(state_matrix(params)),
        B=_frozen(input_matrix(params)),
        C=_frozen(output_matrix(params, hall_model)),
        D=_frozen(np.zeros((N_OUTPUTS, N_INPUTS))),
        hall_model=hall_model,
        I_eq=params.plant.I_eq,
        E1=params.plant.E1,
    )


def discretize_matrices(A: Any, B: Any, dt: float, method: str = "zoh") -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``(A, B)`` at period ``dt`` (s) via ``scipy.signal.cont2discrete``.

    Zero-order hold: ``Ad = exp(A dt)``, ``Bd = int_0^dt exp(A s) ds B``.
    """
    dt = check_positive("period", dt, "s")
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.zeros((1, A.shape[0]))
    D = np.zeros((1, B.shape[1]))
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, B, C, D), dt, method=method)
    return Ad, Bd


def discretize(model: LinearModel, dt: float, method: str = "zoh") -> DiscreteModel:
    """Discretise a :class:`LinearModel` at period ``dt`` (s), zero-order hold."""
    Ad, Bd = discretize_matrices(model.A, model.B, dt, method)
    return DiscreteModel(
        Ad=_frozen(Ad),
        Bd=_frozen(Bd),
        C=model.C,
        D=model.D,
        dt=float(dt),
        hall_model=model.hall_model,
        I_eq=model.I_eq,
        E1=model.E1,
        state_names=model.state_names,
        input_names=model.input_names,
        output_names=model.output_names,
        method=method,
    )


def augment_input_delay(Ad: Any, Bd: Any, n: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Augment a discrete model with an ``n``-sample input delay.

    With the architecture's timing convention the command ``c_k`` computed
    from sample k acts over ``[t_{k+1}, t_{k+2})``, so
    ``x_{k+1} = Ad x_k + Bd c_{k-1}``. The augmented state is
    ``z_k = [x_k; c_{k-n}; ...; c_{k-1}]`` and ``z_{k+1} = Aa z_k + Ba c_k``:

    .. math::

        A_a = \\begin{bmatrix} A_d & B_d & 0 & \\cdots \\\\ 0 & 0 & I & \\\\
              & & \\ddots & I \\\\ 0 & & & 0\\end{bmatrix},\\quad
        B_a = \\begin{bmatrix} 0 \\\\ \\vdots \\\\ 0 \\\\ I \\end{bmatrix}

    ``n = 0`` returns copies of ``(Ad, Bd)``.
    """
    n = check_int("delay", n, low=0)
    Ad = np.asarray(Ad, dtype=float)
    Bd = np.asarray(Bd, dtype=float)
    nx, nu = Bd.shape
    check_shape("Ad", Ad, (nx, nx))
    if n == 0:
        return Ad.copy(), Bd.copy()
    size = nx + n * nu
    Aa = np.zeros((size, size))
    Ba = np.zeros((size, nu))
    Aa[:nx, :nx] = Ad
    Aa[:nx, nx : nx + nu] = Bd  # oldest command drives the plant
    for j in range(n - 1):  # shift register c_{k-n+j} <- c_{k-n+j+1}
        r = nx + j * nu
        Aa[r : r + nu, r + nu : r + 2 * nu] = np.eye(nu)
    Ba[size - nu :, :] = np.eye(nu)
    return Aa, Ba


def augment_output_delay(C: Any, n_inputs: int, n: int = 1) -> np.ndarray:
    """Output matrix of the delay-augmented state: ``[C, 0]`` (the delayed
    commands are not measured)."""
    C = np.asarray(C, dtype=float)
    return np.hstack([C, np.zeros((C.shape[0], n * n_inputs))])


@dataclass(frozen=True)
class PbhResult:
    """Details of a Popov-Belevitch-Hautus test."""

    rank: int  #: min over eigenvalues of rank [A - lambda I, B] (or its dual)
    n: int  #: state dimension
    eigenvalues: tuple[complex, ...]
    ranks: tuple[int, ...]  #: per eigenvalue
    min_ratio: float  #: min over eigenvalues of sigma_min / sigma_max
    rtol: float  #: singular values <= rtol * sigma_max count as zero
    kalman_rank: int  #: rank of the Krylov matrix (numerically unreliable here)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary."""
        return {
            "rank": self.rank,
            "n": self.n,
            "min_singular_ratio": self.min_ratio,
            "rtol": self.rtol,
            "kalman_rank": self.kalman_rank,
        }


def _pbh(A: np.ndarray, B: np.ndarray, rtol: float) -> tuple[bool, PbhResult]:
    import control

    n = A.shape[0]
    eigenvalues = np.linalg.eigvals(A)
    ranks = []
    ratios = []
    for lam in eigenvalues:
        sv = np.linalg.svd(np.hstack([A - lam * np.eye(n), B]), compute_uv=False)
        ranks.append(int(np.sum(sv > rtol * sv[0])))
        ratios.append(float(sv[n - 1] / sv[0]) if len(sv) >= n else 0.0)
    kalman_rank = int(np.linalg.matrix_rank(control.ctrb(A, B)))
    result = PbhResult(
        rank=min(ranks),
        n=n,
        eigenvalues=tuple(complex(v) for v in eigenvalues),
        ranks=tuple(ranks),
        min_ratio=min(ratios),
        rtol=rtol,
        kalman_rank=kalman_rank,
    )
    return result.rank == n, result


def pbh_controllable(A: Any, B: Any, rtol: float = 1e-9) -> tuple[bool, PbhResult]:
    """PBH controllability: ``rank [A - lambda I, B] = n`` for every eigenvalue.

    The rank is counted from an SVD with singular values above
    ``rtol * sigma_max``. (The Kalman rank test on (A_p, B_p) fails
    numerically: with 1/T = 1000 the powers of A span ~1e24; SPEC erratum.)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    return _pbh(A, B, float(rtol))


def pbh_observable(A: Any, C: Any, rtol: float = 1e-9) -> tuple[bool, PbhResult]:
    """PBH observability: ``rank [A - lambda I; C] = n`` (dual of controllability)."""
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    return _pbh(A.T, C.T, float(rtol))
