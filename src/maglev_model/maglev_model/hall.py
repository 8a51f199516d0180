"""Hall-voltage models of the four pole-face sensors (Chapter 3, Chapter 6).

Two models of the Hall voltages h1..h4 (V):

- ``"nonlinear_linearised"``: the non-linear model (3.16),

  .. math::

      h_n = (a i + b)\\left(\\frac{p}{X_1 + x} + \\sigma^y_n q y
            + \\sigma^z_n r z + s\\right)

  with the per-sensor signs ``sigma_y = (-1, -1, +1, +1)`` and
  ``sigma_z = (+1, -1, +1, -1)`` of (3.16), and its analytic linearisation
  (3.23) at the equilibrium ``x = y = z = 0, i = I_eq``:
  ``dh_n = k1 dx + sigma^y_n k2 dy + sigma^z_n k3 dz + k4 di`` with
  ``k1 = -p (a I + b) / X1^2`` (V/m), ``k2 = q (a I + b)``,
  ``k3 = r (a I + b)`` (V/m), ``k4 = a (p / X1 + s)`` (V/A).
  (Errata, SPEC section 12: the C_p printed as (3.24) repeats the h4 row for
  h3 and labels k4 as k3; Table 3.3 prints k3 = 338.7 for 33.87. The rows here
  come from (3.23).)
- ``"per_sensor"``: the per-sensor linear model (6.1),
  ``h_n = H_1n + k_1n dx + k_2n dy + k_3n dz + k_4n di``, coefficients of
  Table 6.1 (its y/z signs mapped to this frame by
  ``HallParams.per_sensor_yz_sign``), steady voltages of Table 6.2 or 6.3.

The Hall model uses the nominal gap X1 (not X = X0 + X1), as (3.16) does.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .params import ModelParams
from .signals import N_STATES, NLState, State
from .validation import check_choice

__all__ = [
    "HALL_MODELS",
    "SIGN_Y",
    "SIGN_Z",
    "STEADY_SOURCES",
    "hall_gains",
    "hall_nonlinear",
    "hall_per_sensor",
    "hall_rows",
    "hall_steady_voltages",
    "hall_voltages",
]

#: Names accepted by :func:`hall_rows` and ``linear.linear_model``.
HALL_MODELS = ("nonlinear_linearised", "per_sensor")
#: Names accepted by :func:`hall_steady_voltages`.
STEADY_SOURCES = ("model", "table_3_3", "table_6_2", "table_6_3")

#: Sign of the y term of sensor n in (3.16)/(3.23).
SIGN_Y = np.array([-1.0, -1.0, 1.0, 1.0])
#: Sign of the z term of sensor n in (3.16)/(3.23).
SIGN_Z = np.array([1.0, -1.0, 1.0, -1.0])


def _sensor_axis(value: Any) -> Any:
    """Prepend a length-1 axis so a (…) array broadcasts against the 4 sensors."""
    return np.asarray(value, dtype=float)[np.newaxis, ...]


def hall_nonlinear(x: Any, y: Any, z: Any, i: Any, params: ModelParams) -> np.ndarray:
    """Non-linear Hall voltages (3.16).

    .. math:: h_n = (a i + b)(p/(X_1 + x) + \\sigma^y_n q y + \\sigma^z_n r z + s)

    Parameters
    ----------
    x, y, z : ball displacement (m), scalars or arrays of one shape
        (x positive downward).
    i : absolute coil current (A).
    params : model parameters (uses ``params.hall`` and ``params.plant.X1``).

    Returns
    -------
    numpy.ndarray
        Shape ``(4,) + shape(x)``: h1..h4 (V).
    """
    h = params.hall
    X1 = params.plant.X1
    sy = SIGN_Y.reshape((4,) + (1,) * np.ndim(x))
    sz = SIGN_Z.reshape((4,) + (1,) * np.ndim(x))
    gain = h.a * _sensor_axis(i) + h.b
    bracket = h.p / (X1 + _sensor_axis(x)) + sy * h.q * _sensor_axis(y) + sz * h.r * _sensor_axis(z) + h.s
    return gain * bracket


def hall_voltages(nl_state: Any, params: ModelParams) -> np.ndarray:
    """(3.16) evaluated on a non-linear state (11,) or (11, N); returns (4,) / (4, N) (V)."""
    s = np.asarray(nl_state, dtype=float)
    return hall_nonlinear(s[NLState.X], s[NLState.Y], s[NLState.Z], s[NLState.I], params)


def hall_gains(params: ModelParams, current: float | None = None) -> tuple[float, float, float, float]:
    """Linearised Hall gains (k1, k2, k3, k4) of (3.23).

    ``k1 = -p (a I + b) / X1^2`` (V/m), ``k2 = q (a I + b)`` (V/m),
    ``k3 = r (a I + b)`` (V/m), ``k4 = a (p / X1 + s)`` (V/A), at the
    operating current ``I`` (default: the equilibrium current ``I_eq``).
    """
    h = params.hall
    X1 = params.plant.X1
    current = params.plant.I_eq if current is None else float(current)
    gain = h.a * current + h.b
    return (-h.p * gain / X1**2, h.q * gain, h.r * gain, h.a * (h.p / X1 + h.s))


def hall_steady_voltages(params: ModelParams, source: str = "model") -> np.ndarray:
    """Steady Hall voltages H11..H14 (V).

    ``"model"``: (3.21), ``(a I_eq + b)(p / X1 + s)`` for all four (the
    operating point of (3.16)); ``"table_3_3"``, ``"table_6_2"``,
    ``"table_6_3"``: the measured values of those tables.
    """
    check_choice("hall steady source", source, STEADY_SOURCES)
    h = params.hall
    if source == "model":
        value = (h.a * params.plant.I_eq + h.b) * (h.p / params.plant.X1 + h.s)
        return np.full(4, value)
    table = {
        "table_3_3": h.H1,
        "table_6_2": h.per_sensor_H_table_6_2,
        "table_6_3": h.per_sensor_H_table_6_3,
    }[source]
    return np.array(table, dtype=float)


def _per_sensor_coefficients(params: ModelParams) -> np.ndarray:
    """Table 6.1 in this model's frame: rows (x, y, z, i), columns h1..h4."""
    k = params.hall.per_sensor_k_array.copy()
    k[1:3, :] *= params.hall.per_sensor_yz_sign
    return k


def hall_per_sensor(
    dx: Any, dy: Any, dz: Any, di: Any, params: ModelParams, steady: str = "table_6_3"
) -> np.ndarray:
    """Per-sensor linear Hall model (6.1).

    .. math:: h_n = H_{1n} + k_{1n}\\Delta x + k_{2n}\\Delta y + k_{3n}\\Delta z + k_{4n}\\Delta i

    Parameters
    ----------
    dx, dy, dz : displacement from the equilibrium (m); di : current deviation (A).
    steady : source of H_1n, see :func:`hall_steady_voltages` (default Table 6.3).

    Returns
    -------
    numpy.ndarray
        Shape ``(4,) + shape(dx)`` (V).
    """
    k = _per_sensor_coefficients(params)
    H = hall_steady_voltages(params, steady)
    nd = np.ndim(dx)
    col = lambda v: v.reshape((4,) + (1,) * nd)  # noqa: E731
    return (
        col(H)
        + col(k[0]) * _sensor_axis(dx)
        + col(k[1]) * _sensor_axis(dy)
        + col(k[2]) * _sensor_axis(dz)
        + col(k[3]) * _sensor_axis(di)
    )


def hall_rows(params: ModelParams, model: str = "nonlinear_linearised") -> np.ndarray:
    """The four Hall rows of C_p, shape (4, 9), for the linear state (2.39).

    ``"nonlinear_linearised"``: (3.23) at the equilibrium (the exact Jacobian
    of (3.16)); ``"per_sensor"``: (6.1) with Table 6.1.
    """
    check_choice("hall_model", model, HALL_MODELS)
    rows = np.zeros((4, N_STATES))
    if model == "nonlinear_linearised":
        k1, k2, k3, k4 = hall_gains(params)
        rows[:, State.X] = k1
        rows[:, State.Y] = SIGN_Y * k2
        rows[:, State.Z] = SIGN_Z * k3
        rows[:, State.I] = k4
    else:
        k = _per_sensor_coefficients(params)
        rows[:, State.X] = k[0]
        rows[:, State.Y] = k[1]
        rows[:, State.Z] = k[2]
        rows[:, State.I] = k[3]
    return rows
