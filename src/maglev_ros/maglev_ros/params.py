"""Declared, documented and range-checked ROS parameters.

Every node parameter is described once as a :class:`ParamSpec` (name, default,
description, unit, range).  :func:`declare_parameters` declares them with a
``ParameterDescriptor`` (so ``ros2 param describe`` shows unit and range) and
installs one ``on_set_parameters`` callback that rejects a bad update with a
reason naming the parameter, the value and the rule (ros2_controllers style).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,
                                ParameterDescriptor, SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter.

    Parameters
    ----------
    name : str
        Parameter name (dots allowed for namespacing, e.g. ``conveyor.settle_time``).
    default : bool, int, float, str or list
        Default value; its type fixes the parameter type.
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

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        if self.choices:
            text += " (one of: " + ", ".join(self.choices) + ")"
        desc = ParameterDescriptor(name=self.name, description=text,
                                   read_only=self.read_only)
        if self.low is not None and self.high is not None and not isinstance(self.default, (list, tuple)):
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                desc.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)]
            elif isinstance(self.default, float):
                desc.floating_point_range = [FloatingPointRange(from_value=float(self.low), to_value=float(self.high), step=0.0)]
        return desc

    def reason_to_reject(self, value: Any) -> str | None:
        """Return why ``value`` breaks this parameter's rule, or None when it is fine."""
        values = list(value) if isinstance(value, (list, tuple)) else [value]
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if not math.isfinite(float(v)):
                return f"{self.name} = {value!r}: expected a finite number ({self.unit or 'dimensionless'})"
            if self.low is not None and v < self.low:
                return f"{self.name} = {value!r}: expected >= {self.low} {self.unit}".rstrip()
            if self.high is not None and v > self.high:
                return f"{self.name} = {value!r}: expected <= {self.high} {self.unit}".rstrip()
        if self.choices is not None and value not in self.choices:
            return f"{self.name} = {value!r}: expected one of {list(self.choices)}"
        if self.check is not None:
            return self.check(value)
        return None


def _python_value(param: Parameter) -> Any:
    value = param.value
    if hasattr(value, "tolist"):
        value = value.tolist()
    return value


def declare_parameters(node: Node, specs: Iterable[ParamSpec],
                       on_change: Callable[[str, Any], None] | None = None) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and validate the values it starts with.

    Returns the current values by name.  Raises ``ValueError`` naming the
    parameter when a value given on the command line or in a params file
    breaks its rule, so a node never starts on a bad configuration.  Later
    updates pass through one callback that rejects bad values with a reason;
    accepted updates are reported to ``on_change(name, value)``.
    """
    specs = {s.name: s for s in specs}
    values: dict[str, Any] = {}
    for spec in specs.values():
        param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
        value = _python_value(param)
        reason = spec.reason_to_reject(value)
        if reason:
            raise ValueError(f"parameter {reason}")
        values[spec.name] = value

    def _callback(params: list[Parameter]) -> SetParametersResult:
        for p in params:
            spec = specs.get(p.name)
            if spec is None:
                continue
            if spec.read_only:
                return SetParametersResult(successful=False,
                                           reason=f"{p.name} is read-only: restart the node to change it")
            reason = spec.reason_to_reject(_python_value(p))
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        for p in params:
            if p.name in specs:
                values[p.name] = _python_value(p)
                if on_change is not None:
                    on_change(p.name, values[p.name])
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(_callback)
    return values


def describe(specs: Iterable[ParamSpec]) -> str:
    """Text table of the parameters, for ``--help`` of a node."""
    lines = []
    for s in specs:
        rng = ""
        if s.low is not None or s.high is not None:
            rng = f" range [{s.low}, {s.high}]"
        if s.choices:
            rng = f" one of {list(s.choices)}"
        unit = f" {s.unit}" if s.unit else ""
        lines.append(f"  {s.name} (default {s.default!r}{unit}{rng}): {s.description}")
    return "\n".join(lines)
