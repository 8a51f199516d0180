"""Parameters of the ``sim`` node, as plain data (pure: no rclpy).

The node declares two groups of ROS parameters, both with description, unit
and range (``maglev_ros.params.ParamSpec``):

- :data:`NODE_PARAMS`: the node's own (clock mode, period, seed, time-outs, ...);
- every field of :class:`maglev_sim.options.SimOptions` under its own name.

``config/sim.yaml`` mirrors both (``/**: ros__parameters:``); a test checks
that the file and these definitions agree, names and defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from .options import SimOptions

__all__ = ["CLOCK_MODES", "NodeParam", "NODE_PARAMS", "all_param_rows", "node_defaults"]

CLOCK_MODES = ("lockstep", "realtime")


@dataclass(frozen=True)
class NodeParam:
    """One ROS parameter: name, default, description, unit, range/choices, read-only."""

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False


NODE_PARAMS: tuple[NodeParam, ...] = (
    NodeParam("plant_file", "", "plant parameter file; '' = the installed share/maglev_model/config/"
              "plant.yaml", read_only=True),
    NodeParam("mode", "lockstep", "lockstep: advance one period when the command answering the "
              "last sample has arrived (or after command_timeout), publish /clock; realtime: a timing "
              "thread paces the periods on the wall clock", choices=CLOCK_MODES, read_only=True),
    NodeParam("period", 1.0e-3, "sampling and control period dt (docs/architecture.md)", "s",
              1.0e-4, 0.1, read_only=True),
    NodeParam("seed", 0, "seed of the measurement noise; used at start and at every sim/reset",
              "", 0, 2**31 - 1),
    NodeParam("initial", "support", "initial condition at start and at sim/reset: 'support' (ball "
              "resting on the support, coil off) or 'levitating' (equilibrium, e = E1 latched)",
              choices=("support", "levitating")),
    NodeParam("command_timeout", 0.5, "lockstep: wall-clock wait for the command answering a sample; "
              "after it the last command is held and a missing command counted", "s", 1.0e-3, 60.0),
    NodeParam("startup_timeout", 10.0, "lockstep: wait at most this long for a raw_sample subscriber "
              "and an actuator_command publisher before sample 0 (0 = do not wait)", "s", 0.0, 600.0),
    NodeParam("spin_margin", 2.0e-4, "realtime: sleep until this long before each deadline, then "
              "spin to it", "s", 0.0, 0.01),
    NodeParam("truth_decimation", 1, "publish ground_truth every n-th sample", "", 1, 100000),
    NodeParam("diagnostics_period", 1.0, "period of /diagnostics in sim time", "s", 0.01, 60.0),
    NodeParam("frame_id", "magnet", "frame_id of the sample headers", read_only=True),
)


def node_defaults() -> dict[str, Any]:
    """Default of every node-only parameter by name."""
    return {p.name: p.default for p in NODE_PARAMS}


def all_param_rows() -> list[NodeParam]:
    """Node parameters followed by the simulator options, as :class:`NodeParam` rows."""
    rows = list(NODE_PARAMS)
    defaults = SimOptions()
    for f in fields(SimOptions):
        meta = f.metadata
        value = getattr(defaults, f.name)
        if isinstance(value, tuple):
            value = list(value)
        rows.append(NodeParam(f.name, value, meta["description"], meta["unit"], meta["low"],
                              meta["high"], meta["choices"]))
    return rows
