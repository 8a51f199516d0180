"""One row of a node's parameter table: name, default, description, unit, rule (pure, no rclpy).

Every node describes each of its ROS parameters once as a :class:`ParamSpec`;
the same row serves the node (``maglev_ros.params.declare_parameters``
declares it with a ``ParameterDescriptor`` and rejects a bad update with
:meth:`ParamSpec.reason_to_reject`), its ``--help``, the pure configuration
code that builds a node's settings from a name->value mapping
(:meth:`ParamSpec.checked`: ``maglev_driver.config``,
``maglev_sim.options``), and the tests that hold ``config/*.yaml`` against the
declared parameters. The rule of a value is that of
:mod:`maglev_model.validation`, so a bad value is named the same way wherever
it enters: ``"<name> = <value>: expected <rule>"``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .validation import (
    ParameterError,
    ParameterTypeError,
    check_bool,
    check_choice,
    check_int,
    check_range,
    check_shape,
    check_string,
    format_value,
)

__all__ = ["ParamSpec"]


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter.

    Parameters
    ----------
    name : str
        Parameter name (dots allowed for namespacing, e.g. ``conveyor.settle_time``).
    default : bool, int, float, str or list
        Default value; its type fixes the parameter type (a list: that of its elements).
    description : str
        One line: what the parameter does.
    unit : str
        SI unit ("" for dimensionless).
    low, high : float, optional
        Inclusive range for numbers (applied element-wise to numeric lists).
    choices : sequence of str, optional
        Allowed values of a string parameter.
    read_only : bool
        True when a change needs a restart (e.g. loop period, topic layout).
    check : callable, optional
        Extra rule ``check(value) -> str | None`` returning a reason to reject.
    size : int, optional
        Length of a list parameter (None: any length).
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: Sequence[str] | None = None
    read_only: bool = False
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)
    size: int | None = None

    def checked(self, value: Any) -> Any:
        """``value`` checked against this row and converted to its canonical type.

        Bools, strings, ints, floats (ints accepted) and lists of them, as the
        default's type says; numbers within ``[low, high]`` and finite, strings
        among ``choices``, then the extra ``check``.

        Raises
        ------
        ParameterError
            Naming the parameter, the value and the rule it breaks.
        """
        d = self.default
        if isinstance(d, (list, tuple)):
            result = self._checked_list(value)
        else:
            result = self._checked_scalar(value, d)
        if self.check is not None:
            reason = self.check(result)
            if reason:
                raise ParameterError(reason)
        return result

    def reason_to_reject(self, value: Any) -> str | None:
        """Why ``value`` breaks this parameter's rule (:meth:`checked`), or None when it is fine."""
        try:
            self.checked(value)
        except ParameterError as exc:
            return str(exc)
        return None

    def _checked_scalar(self, value: Any, kind: Any) -> Any:
        if isinstance(kind, bool):
            return check_bool(self.name, value)
        if isinstance(kind, str):
            if self.choices is not None:
                return check_choice(self.name, value, self.choices)
            return check_string(self.name, value)
        if isinstance(kind, int):
            return check_int(self.name, value, self.low, self.high)
        return check_range(self.name, value, self.low, self.high, self.unit)

    def _checked_list(self, value: Any) -> list[Any]:
        if not isinstance(value, (list, tuple, np.ndarray)):
            raise ParameterTypeError(f"{self.name} = {format_value(value)}: expected a list")
        if self.size is not None and len(value) != self.size:
            raise ParameterError(f"{self.name} = {format_value(value)}: expected a list of {self.size} values")
        value, d = list(value), self.default
        names = [f"{self.name}[{i}]" for i in range(len(value))]
        if d and isinstance(d[0], str):
            return [check_string(n, v) for n, v in zip(names, value)]
        if d and isinstance(d[0], bool):
            return [check_bool(n, v) for n, v in zip(names, value)]
        array = check_shape(self.name, value, (len(value),), self.unit)
        if d and isinstance(d[0], int):
            return [check_int(n, v, self.low, self.high) for n, v in zip(names, value)]
        return [check_range(n, float(v), self.low, self.high, self.unit) for n, v in zip(names, array)]
