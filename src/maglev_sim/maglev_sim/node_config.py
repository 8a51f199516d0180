"""Parameters of the ``sim`` node, as plain data (pure: no rclpy).

The node declares two groups of ROS parameters, both with description, unit
and range (:class:`maglev_model.param_spec.ParamSpec` rows):

- :data:`NODE_PARAMS`: the node's own (clock mode, period, seed, time-outs, ...),
  among them :data:`LINK_PARAMS`, the fields of
  :class:`maglev_sim.command_link.LinkConfig` (command watchdog, sample loss,
  late commands);
- every field of :class:`maglev_sim.options.SimOptions` under its own name.

``config/sim.yaml`` mirrors both (``/**: ros__parameters:``); a test checks
that the file and these definitions agree, names and defaults.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from maglev_model.param_spec import ParamSpec

from .command_link import FRACTION_RANGE, WATCHDOG_PERIODS_RANGE, LinkConfig
from .options import SimOptions, option_spec

__all__ = ["CLOCK_MODES", "LINK_PARAMS", "NODE_PARAMS", "all_param_rows", "node_defaults"]

CLOCK_MODES = ("lockstep", "realtime")


NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("plant_file", "", "plant parameter file; '' = the installed share/maglev_model/config/"
              "plant.yaml", read_only=True),
    ParamSpec("mode", "lockstep", "lockstep: advance one period when the command answering the "
              "last sample has arrived (or after command_timeout), publish /clock; realtime: a timing "
              "thread paces the periods on the wall clock", choices=CLOCK_MODES, read_only=True),
    ParamSpec("period", 1.0e-3, "sampling and control period dt (docs/architecture.md)", "s",
              1.0e-4, 0.1, read_only=True),
    ParamSpec("seed", 0, "seed of the measurement noise; used at start and at every sim/reset",
              "", 0, 2**31 - 1),
    ParamSpec("initial", "support", "initial condition at start and at sim/reset: 'support' (ball "
              "resting on the support, coil off) or 'levitating' (equilibrium, e = E1 latched)",
              choices=("support", "levitating")),
    ParamSpec("command_timeout", 0.5, "lockstep: wall-clock wait for the command answering a sample; "
              "after it the last command is held and a missing command counted", "s", 1.0e-3, 60.0),
    ParamSpec("startup_timeout", 10.0, "lockstep: wait at most this long for a raw_sample subscriber "
              "and an actuator_command publisher before sample 0 (0 = do not wait)", "s", 0.0, 600.0),
    ParamSpec("spin_margin", 2.0e-4, "realtime: sleep until this long before each deadline, then "
              "spin to it", "s", 0.0, 0.01),
    ParamSpec("gc_in_slack", True, "realtime: Python's cyclic garbage collector runs only in the rest "
              "of a period whose work is done (false: automatic, at any allocation, also inside the "
              "sample -> command chain)", read_only=True),
    ParamSpec("truth_decimation", 1, "publish ground_truth every n-th sample", "", 1, 100000),
    ParamSpec("lockstep_max_rate", 0.0, "lockstep: at most this many periods per wall second "
              "(0 = as fast as the graph goes); a recorder of every sample keeps up only so fast",
              "1/s", 0.0, 1.0e6),
    ParamSpec("diagnostics_period", 1.0, "period of /diagnostics in sim time", "s", 0.01, 60.0),
    ParamSpec("frame_id", "magnet", "frame_id of the sample headers", read_only=True),
    # --- the command link (maglev_sim.command_link): the board's watchdog, link faults ---
    ParamSpec("command_watchdog_periods", LinkConfig.command_watchdog_periods,
              "command watchdog, like the board's command time-out (docs/board_protocol.md 5): a "
              "held command covers at most this many consecutive periods without a command "
              "(controller dead or late, sample lost; in lockstep each command_timeout step); at "
              "the next such tick the coil goes to the safe output (0 V: the ball drops onto the "
              "support) and the sliders stop, latched until sim/reenable or sim/reset "
              "(FLAG_LINK_LOSS, enabled false)", "periods", *WATCHDOG_PERIODS_RANGE),
    ParamSpec("sample_loss_fraction", LinkConfig.sample_loss_fraction,
              "fault injection: probability that a raw sample is not published (seeded by seed, "
              "its own stream); no one answers it, so the command is held over that period "
              "(FLAG_LATE_COMMAND on the next sample), as a board does with a lost packet",
              "", *FRACTION_RANGE),
    ParamSpec("late_command_fraction", LinkConfig.late_command_fraction,
              "fault injection: probability that an arriving command misses its tick: the "
              "previous command is held over that period (FLAG_LATE_COMMAND) and the late one is "
              "latched one period late, unless a newer one arrived (seeded by seed)",
              "", *FRACTION_RANGE),
)

#: Node parameters that configure :class:`maglev_sim.command_link.LinkConfig` (same names).
LINK_PARAMS = tuple(f.name for f in fields(LinkConfig))


def node_defaults() -> dict[str, Any]:
    """Default of every node-only parameter by name."""
    return {p.name: p.default for p in NODE_PARAMS}


def all_param_rows() -> list[ParamSpec]:
    """Node parameters followed by the simulator options, as :class:`ParamSpec` rows."""
    return list(NODE_PARAMS) + [option_spec(f) for f in fields(SimOptions)]
