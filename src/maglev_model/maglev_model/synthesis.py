"""Generic LQR / Kalman / delay design maths (pure, arrays in, arrays out).

Thin, documented wrappers of python-control and scipy so that the controller
and estimator packages state *which* gain they use:

- :func:`lqr_continuous`: (4.7)-(4.9), ``u = -K x``, ``K = R^-1 B^T P``.
- :func:`lqr_discrete`: ``u_k = -K x_k`` minimising ``sum x'Qx + u'Ru``.
- :func:`kalman_continuous`: (4.2)-(4.5), ``K = P C^T R^-1`` with
  ``A P + P A^T - P C^T R^-1 C P + G Q G^T = 0``.
- :func:`van_loan`: exact discretisation of continuous white process noise.
- :func:`kalman_discrete`: steady-state discrete filter, both gains.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

__all__ = [
    "DiscreteKalman",
    "kalman_continuous",
    "kalman_discrete",
    "lqr_continuous",
    "lqr_discrete",
    "match_poles",
    "poles_to_pairs",
    "sampled_state_cost",
    "van_loan",
]


def _arr(value: Any) -> np.ndarray:
    return np.atleast_2d(np.asarray(value, dtype=float))


def lqr_continuous(A: Any, B: Any, Q: Any, R: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous LQR (4.7)-(4.9) via ``control.lqr``.

    Minimises ``J = int (x'Qx + u'Ru) dt`` for ``x' = A x + B u``.

    Returns
    -------
    K : (m, n) gain, ``u = -K x``, ``K = R^-1 B^T P`` (4.8).
    P : (n, n) solution of ``A^T P + P A - P B R^-1 B^T P + Q = 0`` (4.9).
    poles : (n,) eigenvalues of ``A - B K`` (rad/s).
    """
    import control

    K, P, poles = control.lqr(_arr(A), _arr(B), _arr(Q), _arr(R))
    return np.asarray(K), np.asarray(P), np.asarray(poles)


def lqr_discrete(Ad: Any, Bd: Any, Q: Any, R: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete LQR via ``control.dlqr``.

    Minimises ``sum_k (x_k'Q x_k + u_k'R u_k)`` for ``x_{k+1} = Ad x_k + Bd u_k``.

    Returns ``(K, P, poles)`` with ``u_k = -K x_k``,
    ``K = (R + Bd'P Bd)^-1 Bd'P Ad`` and ``poles`` = eig(Ad - Bd K) (z-plane).
    """
    import control

    K, P, poles = control.dlqr(_arr(Ad), _arr(Bd), _arr(Q), _arr(R))
    return np.asarray(K), np.asarray(P), np.asarray(poles)


def kalman_continuous(
    A: Any, C: Any, Q: Any, R: Any, G: Any | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous steady-state Kalman observer (4.2)-(4.5) via ``control.lqe``.

    Model ``x' = A x + B u + G w``, ``y = C x + v``, ``E[w w'] = Q delta``,
    ``E[v v'] = R delta``; ``G = I`` by default (process noise on every state).

    Returns
    -------
    K : (n, p) observer gain ``K = P C^T R^-1`` (4.4).
    P : error covariance, ``A P + P A^T - P C^T R^-1 C P + G Q G^T = 0`` (4.5).
    poles : eigenvalues of ``A - K C`` (rad/s).
    """
    import control

    A = _arr(A)
    G = np.eye(A.shape[0]) if G is None else _arr(G)
    K, P, poles = control.lqe(A, G, _arr(C), _arr(Q), _arr(R))
    return np.asarray(K), np.asarray(P), np.asarray(poles)


def van_loan(A: Any, Qc: Any, dt: float, G: Any | None = None) -> np.ndarray:
    """Discrete process-noise covariance of continuous white noise (Van Loan).

    .. math:: Q_d = \\int_0^{dt} e^{A s} G Q_c G^T e^{A^T s}\\, ds

    computed from one matrix exponential of
    ``[[-A, G Qc G^T], [0, A^T]] dt`` (C. F. Van Loan, IEEE TAC 23(3), 1978).
    ``Qc`` is a power spectral density (state unit^2 / s).
    """
    A = _arr(A)
    n = A.shape[0]
    G = np.eye(n) if G is None else _arr(G)
    Qc = G @ _arr(Qc) @ G.T
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Qc
    M[n:, n:] = A.T
    E = scipy.linalg.expm(M * dt)
    phi = E[n:, n:].T  # exp(A dt)
    Qd = phi @ E[:n, n:]
    return 0.5 * (Qd + Qd.T)


@dataclass(frozen=True)
class DiscreteKalman:
    """Steady-state discrete Kalman filter of ``x_{k+1} = Ad x_k + Bd u_k + w_k``,
    ``y_k = C x_k + v_k``, ``E[w w'] = Qd``, ``E[v v'] = Rd``.

    Filter (measurement-update) form, used by the estimator at sample k::

        x_post  = x_prior + M (y_k - C x_prior)       M = P C' (C P C' + Rd)^-1
        x_prior' = Ad x_post + Bd u_k                  (u_k applied over [t_k, t_k+1))

    The equivalent one-step *predictor* ``x_prior' = Ad x_prior + Bd u_k +
    L (y_k - C x_prior)`` has ``L = Ad M`` -- that is what
    ``control.dlqe`` returns as its gain.
    """

    M: np.ndarray  #: filter gain (n, p)
    L: np.ndarray  #: predictor gain Ad M (n, p), = control.dlqe's L
    P_prior: np.ndarray  #: a-priori covariance (before the update at k)
    P_post: np.ndarray  #: a-posteriori covariance (after the update at k)
    S: np.ndarray  #: innovation covariance C P_prior C' + Rd (p, p)
    poles: np.ndarray  #: eig(Ad - L C) = eig(Ad (I - M C)) (z-plane)
    Qd: np.ndarray
    Rd: np.ndarray

    @property
    def sigma_post(self) -> np.ndarray:
        """sqrt(diag(P_post)): the filter's own predicted 1-sigma error."""
        return np.sqrt(np.clip(np.diag(self.P_post), 0.0, None))

    @property
    def sigma_prior(self) -> np.ndarray:
        """sqrt(diag(P_prior))."""
        return np.sqrt(np.clip(np.diag(self.P_prior), 0.0, None))


def kalman_discrete(Ad: Any, C: Any, Qd: Any, Rd: Any) -> DiscreteKalman:
    """Steady-state discrete Kalman filter (see :class:`DiscreteKalman`).

    ``P_prior`` solves the filter DARE
    ``P = Ad P Ad' - Ad P C'(C P C' + Rd)^-1 C P Ad' + Qd``
    (``scipy.linalg.solve_discrete_are(Ad', C', Qd, Rd)``);
    ``P_post = (I - M C) P_prior (I - M C)' + M Rd M'`` (Joseph form).
    """
    Ad, C, Qd, Rd = _arr(Ad), _arr(C), _arr(Qd), _arr(Rd)
    P = scipy.linalg.solve_discrete_are(Ad.T, C.T, Qd, Rd)
    P = 0.5 * (P + P.T)
    S = C @ P @ C.T + Rd
    M = np.linalg.solve(S.T, (P @ C.T).T).T  # P C' S^-1 (S symmetric)
    n = Ad.shape[0]
    IMC = np.eye(n) - M @ C
    P_post = IMC @ P @ IMC.T + M @ Rd @ M.T
    P_post = 0.5 * (P_post + P_post.T)
    L = Ad @ M
    poles = np.linalg.eigvals(Ad - L @ C)
    return DiscreteKalman(M=M, L=L, P_prior=P, P_post=P_post, S=S, poles=poles, Qd=Qd, Rd=Rd)


def sampled_state_cost(A: Any, B: Any, Q: Any, dt: float, delay: int = 1) -> np.ndarray:
    """Exact per-period state cost of a sampled system with delayed held input.

    For ``x' = A x + B u`` with ``u`` held at ``c_{k-delay}`` over
    ``[t_k, t_{k+1})`` and the augmented sample state
    ``xi_k = [x_k; c_{k-delay}; ...; c_{k-1}]``:

    .. math:: \\int_{t_k}^{t_{k+1}} x^T Q x\\, dt = \\xi_k^T Q_a \\xi_k,\\quad
              Q_a = \\int_0^{dt} e^{F^T s} \\mathrm{blkdiag}(Q, 0) e^{F s} ds

    with ``F`` the intra-period generator (``[A, B]`` in the rows of x, the
    held commands constant). Computed by :func:`van_loan` on ``F^T``. The
    input cost ``int u'Ru dt`` of ``c_k`` is ``R dt`` (it is applied over one
    whole later period), so the discrete LQR with ``(Q_a, R dt)`` minimises
    the continuous cost exactly, up to a constant.
    """
    A, B = _arr(A), _arr(B)
    n, m = B.shape
    size = n + delay * m
    F = np.zeros((size, size))
    F[:n, :n] = A
    if delay > 0:
        F[:n, n : n + m] = B
    Qbig = np.zeros((size, size))
    Qbig[:n, :n] = _arr(Q)
    return van_loan(F.T, Qbig, dt)


def poles_to_pairs(poles: Any) -> list[list[float]]:
    """Poles as JSON-friendly ``[[re, im], ...]``, sorted by real part then imaginary."""
    values = sorted((complex(p) for p in np.ravel(poles)), key=lambda c: (c.real, c.imag))
    return [[float(c.real), float(c.imag)] for c in values]


def match_poles(computed: Any, reference: Any) -> list[tuple[complex, complex, float]]:
    """Pair each reference pole with a computed one (optimal assignment).

    Returns ``[(reference, computed, |computed - reference| / |reference|), ...]``
    in the order of ``reference``; uses ``scipy.optimize.linear_sum_assignment``
    on the relative distances. ``len(computed)`` must be >= ``len(reference)``.
    """
    from scipy.optimize import linear_sum_assignment

    comp = np.asarray(np.ravel(computed), dtype=complex)
    ref = np.asarray(np.ravel(reference), dtype=complex)
    cost = np.abs(comp[np.newaxis, :] - ref[:, np.newaxis]) / np.abs(ref)[:, np.newaxis]
    rows, cols = linear_sum_assignment(cost)
    chosen = dict(zip(rows, cols))
    return [(complex(ref[r]), complex(comp[chosen[r]]), float(cost[r, chosen[r]])) for r in range(len(ref))]
