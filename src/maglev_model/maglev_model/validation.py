"""Boundary-check helpers: the only place that decides what a valid value is.

Every check raises :class:`ParameterError` (a ``ValueError``) or
:class:`ParameterTypeError` (a ``TypeError`` that is also a
:class:`ParameterError`, so one ``except ParameterError`` at a command or node
boundary catches both) with a message of the form::

    "<name> = <actual>: expected <rule>"

for example ``"plant.m = -1.0: expected a finite value > 0 (kg)"``.

The helpers return the checked value converted to its canonical type (``float``,
``int``, ``bool``, ``str`` or a float ``numpy.ndarray``) so callers can write
``m = check_positive("plant.m", raw, "kg")``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "MISSING",
    "ParameterError",
    "ParameterTypeError",
    "check_bool",
    "check_choice",
    "check_diagonal_weights",
    "check_finite",
    "check_int",
    "check_mapping",
    "check_nonnegative",
    "check_positive",
    "check_positive_definite",
    "check_range",
    "check_shape",
    "check_string",
    "check_unknown_keys",
    "format_value",
    "require_key",
]


class ParameterError(ValueError):
    """A value at a boundary (file, parameter, argument) breaks its rule."""


class ParameterTypeError(ParameterError, TypeError):
    """A value at a boundary has the wrong type (also a :class:`ParameterError`)."""


class _Missing:
    """Sentinel printed as ``<missing>`` in messages."""

    def __repr__(self) -> str:
        return "<missing>"


#: Sentinel for an absent key.
MISSING = _Missing()


def format_value(value: Any) -> str:
    """Render ``value`` for an error message (repr, shortened if long)."""
    if isinstance(value, np.ndarray):
        text = np.array2string(value, precision=6, threshold=20)
    elif isinstance(value, float):
        text = repr(value)
    else:
        text = repr(value)
    if len(text) > 120:
        text = text[:117] + "..."
    return text


def _fail(name: str, value: Any, rule: str, unit: str = "", *, type_error: bool = False):
    suffix = f" ({unit})" if unit else ""
    message = f"{name} = {format_value(value)}: expected {rule}{suffix}"
    if type_error:
        raise ParameterTypeError(message)
    raise ParameterError(message)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_finite(name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as a finite float.

    Raises :class:`ParameterTypeError` if it is not a real number (``bool`` and
    strings are rejected, ints are accepted) and :class:`ParameterError` if it is
    NaN or infinite.
    """
    if not _is_real(value):
        _fail(name, value, "a real number", unit, type_error=True)
    result = float(value)
    if not math.isfinite(result):
        _fail(name, value, "a finite value", unit)
    return result


def check_positive(name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as a float that is finite and > 0."""
    if not _is_real(value):
        _fail(name, value, "a finite value > 0", unit, type_error=True)
    result = float(value)
    if not (math.isfinite(result) and result > 0.0):
        _fail(name, value, "a finite value > 0", unit)
    return result


def check_nonnegative(name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as a float that is finite and >= 0."""
    if not _is_real(value):
        _fail(name, value, "a finite value >= 0", unit, type_error=True)
    result = float(value)
    if not (math.isfinite(result) and result >= 0.0):
        _fail(name, value, "a finite value >= 0", unit)
    return result


def check_range(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    unit: str = "",
    *,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> float:
    """Return ``value`` as a finite float inside ``[low, high]``.

    ``None`` leaves a side open; ``low_inclusive``/``high_inclusive`` choose
    closed or open ends.
    """
    parts = []
    if low is not None:
        parts.append(f"{'>=' if low_inclusive else '>'} {low!r}")
    if high is not None:
        parts.append(f"{'<=' if high_inclusive else '<'} {high!r}")
    rule = "a finite value" + (" " + " and ".join(parts) if parts else "")
    if not _is_real(value):
        _fail(name, value, rule, unit, type_error=True)
    result = float(value)
    ok = math.isfinite(result)
    if ok and low is not None:
        ok = result >= low if low_inclusive else result > low
    if ok and high is not None:
        ok = result <= high if high_inclusive else result < high
    if not ok:
        _fail(name, value, rule, unit)
    return result


def check_int(name: str, value: Any, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int inside ``[low, high]`` (bools rejected)."""
    rule = "an integer" + (f" >= {low}" if low is not None else "") + (
        f" <= {high}" if high is not None else ""
    )
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        _fail(name, value, rule, type_error=True)
    result = int(value)
    if (low is not None and result < low) or (high is not None and result > high):
        _fail(name, value, rule)
    return result


def check_bool(name: str, value: Any) -> bool:
    """Return ``value`` if it is a bool (no truthiness of other types)."""
    if not isinstance(value, (bool, np.bool_)):
        _fail(name, value, "true or false", type_error=True)
    return bool(value)


def check_string(name: str, value: Any) -> str:
    """Return ``value`` if it is a ``str``."""
    if not isinstance(value, str):
        _fail(name, value, "a string", type_error=True)
    return value


def check_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``."""
    options = tuple(choices)
    rule = "one of " + ", ".join(repr(c) for c in options)
    if not isinstance(value, str):
        _fail(name, value, rule, type_error=True)
    if value not in options:
        _fail(name, value, rule)
    return value


def check_mapping(name: str, value: Any) -> Mapping[str, Any]:
    """Return ``value`` if it is a mapping (a YAML section)."""
    if not isinstance(value, Mapping):
        _fail(name, value, "a mapping (YAML section)", type_error=True)
    return value


def require_key(mapping: Mapping[str, Any], key: str, prefix: str = "", unit: str = "") -> Any:
    """Return ``mapping[key]``; raise naming ``prefix.key`` if it is absent."""
    name = f"{prefix}.{key}" if prefix else key
    if key not in mapping:
        _fail(name, MISSING, "a value (required key)", unit)
    return mapping[key]


def check_unknown_keys(mapping: Mapping[str, Any], allowed: Iterable[str], prefix: str = "") -> None:
    """Raise on the first key of ``mapping`` not in ``allowed`` (catches typos)."""
    known = tuple(allowed)
    for key in mapping:
        if key not in known:
            name = f"{prefix}.{key}" if prefix else str(key)
            _fail(name, mapping[key], "no such key; known keys: " + ", ".join(known))


def check_shape(
    name: str,
    value: Any,
    shape: Sequence[int | None],
    unit: str = "",
    *,
    finite: bool = True,
) -> np.ndarray:
    """Return ``value`` as a float ndarray of ``shape`` (``None`` = any size).

    Elements must be real numbers (bools and strings rejected) and, if
    ``finite``, finite.
    """
    expected = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
    rule = f"an array of shape {expected}"
    try:
        array = np.asarray(value)
    except (ValueError, TypeError):  # ragged nested lists
        _fail(name, value, rule, unit, type_error=True)
    if array.dtype == object or array.dtype.kind not in "iuf":
        _fail(name, value, f"{rule} of real numbers", unit, type_error=True)
    if array.ndim != len(shape) or any(
        s is not None and s != n for s, n in zip(shape, array.shape)
    ):
        _fail(name, value, f"{rule}, got shape {array.shape}", unit)
    array = array.astype(float)
    if finite and not np.all(np.isfinite(array)):
        _fail(name, value, f"{rule} of finite values", unit)
    return array


def check_diagonal_weights(
    name: str, value: Any, size: int, *, strictly_positive: bool = False, unit: str = ""
) -> np.ndarray:
    """Return a weight list (diagonal of a weight/covariance matrix) as an array.

    Every entry must be finite and >= 0 (> 0 if ``strictly_positive``).
    """
    array = check_shape(name, value, (size,), unit)
    if strictly_positive and not np.all(array > 0.0):
        _fail(name, value, f"{size} finite values > 0", unit)
    if not np.all(array >= 0.0):
        _fail(name, value, f"{size} finite values >= 0", unit)
    return array


def check_positive_definite(name: str, value: Any, size: int, *, semi: bool = False) -> np.ndarray:
    """Return a symmetric (semi-)definite ``size`` x ``size`` matrix as an array."""
    matrix = check_shape(name, value, (size, size))
    if not np.allclose(matrix, matrix.T, rtol=1e-10, atol=0.0):
        _fail(name, matrix, "a symmetric matrix")
    eigenvalues = np.linalg.eigvalsh(matrix)
    scale = max(float(np.max(np.abs(eigenvalues))), np.finfo(float).tiny)
    if semi:
        ok = bool(np.all(eigenvalues >= -1e-12 * scale))
        rule = "a positive semi-definite matrix"
    else:
        ok = bool(np.all(eigenvalues > 0.0))
        rule = "a positive definite matrix"
    if not ok:
        _fail(name, matrix, rule)
    return matrix
