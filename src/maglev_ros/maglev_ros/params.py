"""Declared, documented and range-checked ROS parameters.

Every node parameter is described once as a :class:`maglev_model.param_spec.ParamSpec`
(name, default, description, unit, range; pure, so that configuration code and
tests read it without rclpy).  :func:`declare_parameters` declares them with a
``ParameterDescriptor`` (:func:`descriptor`: ``ros2 param describe`` shows unit
and range) and installs one ``on_set_parameters`` callback that rejects a bad
update with a reason naming the parameter, the value and the rule
(ros2_controllers style).
"""
from __future__ import annotations

from typing import Any, Callable, Iterable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,
                                ParameterDescriptor, SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from maglev_model.param_spec import ParamSpec

__all__ = ["ParamSpec", "declare_parameters", "describe", "descriptor"]


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of ``spec``: description with unit and choices, range, read-only."""
    text = spec.description + (f" [{spec.unit}]" if spec.unit else "")
    if spec.choices:
        text += " (one of: " + ", ".join(spec.choices) + ")"
    desc = ParameterDescriptor(name=spec.name, description=text, read_only=spec.read_only)
    default = spec.default
    if spec.low is not None and spec.high is not None and not isinstance(default, (list, tuple, bool)):
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                            to_value=float(spec.high), step=0.0)]
    return desc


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
        param = node.declare_parameter(spec.name, spec.default, descriptor(spec))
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
