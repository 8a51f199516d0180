"""Compiled per-sample arithmetic of the observer and the control law (numba, optional).

In the real-time graph the estimator's and the controller's per-sample work is a
handful of small matrix-vector products (9 states, 7 outputs, 3 inputs). As numpy
calls each costs a dispatch (array checks, type resolution) and ``np.dot``'s BLAS
call releases the GIL, which lets any other Python thread of the process in before
the command is out. Here each period's products are one compiled call on
preallocated arrays, the same equations as the numpy path they replace
(``docs/performance.md``, eighth pass, for what it is worth in the graph):

- :func:`kalman_step`: prior, innovation, NIS and correction of the steady-state
  Kalman filter (4.2)-(4.5), applied with the filter gain M;
- :func:`feedback`: the state feedback of the LQG(/LTR) law (4.10) with the command
  delay, and of the LQI variant (6.2)-(6.7);
- :func:`all_finite`: the controller's check of the estimate before it acts on it.

The functions are plain Python in numba's subset: :func:`kernel` returns the
``numba.njit(cache=True)`` mirror, or ``None`` where numba is missing (the callers
then keep their numpy path). Both are checked against that path in the tests
(agreement to rounding: the summation order of a BLAS call is its own).
"""

from __future__ import annotations

import math

try:  # numba is pinned in the workspace venv; the module still imports without it
    import numba as _numba
except ImportError:  # pragma: no cover - exercised only where numba is missing
    _numba = None

__all__ = ["HAVE_NUMBA", "all_finite", "feedback", "kalman_step", "kernel"]

KERNELS = ("kalman_step", "feedback", "all_finite")

HAVE_NUMBA = _numba is not None


def kalman_step(Ad, Bd, C, M, S_inv, x, xp, u, have_u, y, nu):  # noqa: N803 - the source's symbols
    """One steady-state Kalman update on deviations, in place; returns the NIS.

    ``xp = Ad x + Bd u`` (the prior of (4.2)-(4.5); ``Bd u`` only if ``have_u``),
    ``nu = y - C xp`` (innovation), ``nis = nu^T S^-1 nu``,
    ``x = xp + M nu`` (the posterior, M the filter gain).

    Parameters
    ----------
    Ad : (n, n) array; Bd : (n, m_u); C : (p, n); M : (n, p); S_inv : (p, p)
    x : (n,) posterior of the last sample, overwritten with this one's
    xp : (n,) work array, left holding the prior
    u : (m_u,) input applied over the last period (V, m/s deviations)
    have_u : bool; y : (p,) measured deviations; nu : (p,) work array, left
        holding the innovation

    Returns
    -------
    float
        The normalised innovation squared (dimensionless).
    """
    n = x.shape[0]
    p = y.shape[0]
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += Ad[i, j] * x[j]
        if have_u:
            b = 0.0
            for j in range(u.shape[0]):
                b += Bd[i, j] * u[j]
            s += b
        xp[i] = s
    for i in range(p):
        s = 0.0
        for j in range(n):
            s += C[i, j] * xp[j]
        nu[i] = y[i] - s
    nis = 0.0
    for i in range(p):
        s = 0.0
        for j in range(p):
            s += S_inv[i, j] * nu[j]
        nis += nu[i] * s
    for i in range(n):
        s = 0.0
        for j in range(p):
            s += M[i, j] * nu[j]
        x[i] = s + xp[i]
    return nis


def feedback(Kx, Ku, kw, w, x, xr, ur, d_prev, c):  # noqa: N803 - the source's symbols
    """State feedback ``c = u_r - Kx (x - x_r) - Ku d - kw w``, in place.

    The LQG law (4.10) with the delay state ``d`` (the last command minus its
    feed-forward; ``kw`` zeros), or the LQI law (6.2)-(6.7) with the current
    integral ``w``.

    Parameters
    ----------
    Kx : (3, 9); Ku : (3, 3); kw : (3,) gains; w : float (A s)
    x, xr : (9,) estimate and reference (deviations); ur : (3,) feed-forward
    d_prev : (3,) delay state; c : (3,) out: coil voltage (V), slider velocities (m/s), deviations
    """
    n = x.shape[0]
    for i in range(c.shape[0]):
        s = 0.0
        for j in range(n):
            s += Kx[i, j] * (x[j] - xr[j])
        t = 0.0
        for j in range(d_prev.shape[0]):
            t += Ku[i, j] * d_prev[j]
        c[i] = ur[i] - s - t - kw[i] * w


def all_finite(x):
    """Whether every element of ``x`` (1-D) is finite (``np.isfinite(x).all()``)."""
    for j in range(x.shape[0]):
        if not math.isfinite(x[j]):
            return False
    return True


_COMPILED: dict = {}


def kernel(name: str):
    """The compiled mirror of ``name`` (one of :data:`KERNELS`), or ``None`` without numba.
    Compiled once per process (``cache=True``: later processes load it)."""
    if name not in KERNELS:
        raise ValueError(f"name = {name!r}: expected one of {', '.join(KERNELS)}")
    if _numba is None:  # pragma: no cover - numba is pinned
        return None
    if name not in _COMPILED:
        _COMPILED[name] = _numba.njit(cache=True)(globals()[name])
    return _COMPILED[name]
