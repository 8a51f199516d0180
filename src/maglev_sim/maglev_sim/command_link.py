"""The command side of the simulated board: command watchdog and link-fault injection (pure).

The ``sim`` node puts a :class:`CommandLink` between its ``actuator_command``
subscription and :meth:`maglev_sim.rig.Rig.step`. Once per control period,
at the sample tick ``t_{k+1}``, the node hands :meth:`CommandLink.step` the
command answering sample k (``None`` when none arrived in time: the peer is
dead or slow, the sample was lost, or in lockstep ``command_timeout`` of
wall time passed); the link returns what the rig latches over
``[t_{k+1}, t_{k+2})``, the extra ``RawSample`` flags of sample k+1 and
whether sample k+1 is published at all.

It behaves as the real board's command input (docs/board_protocol.md,
section 5, and :class:`maglev_sim.board_emulator.BoardCore`):

Latching
    The newest command received since the previous tick is latched. With
    none, the previous one is held (the rig counts a missing command and
    flags ``FLAG_LATE_COMMAND``).
Command watchdog
    States ``waiting`` (after start or reset, until the first command: the
    output the rig was reset with), ``run`` and ``tripped``. In ``run`` a
    held command covers at most ``command_watchdog_periods`` (N) consecutive
    periods without a command; at the next tick still without one the coil
    goes to the safe output (0 V: the current decays and the ball drops onto
    its support) and the slider speed commands to 0; the state is
    ``tripped`` (``FLAG_LINK_LOSS``, ``enabled`` false). It **stays there**
    whatever commands arrive, until a re-enable has been requested
    (:meth:`CommandLink.request_reenable`, the sim's ``sim/reenable``
    service, the board's ``C_REENABLE`` bit) and a command arrives: that
    command is applied from that tick on. A reset (``sim/reset``) also
    leaves it.
Sample loss (``sample_loss_fraction``)
    The sample taken at a tick is, with this probability, not published: no
    one can answer it, so over the next period the command is held, as a
    board does with a lost packet.
Late commands (``late_command_fraction``)
    An arriving command is, with this probability, delayed past its tick:
    the previous command is held over that period (``FLAG_LATE_COMMAND``)
    and the late one is latched at the following tick, unless a newer
    command arrived by then (the newest valid command wins, as on the board;
    the late one is then superseded).

The draws come from their own generator seeded by ``seed`` (independent of
the measurement noise). Every period draws exactly two uniforms whatever
the fractions are, so a run is a deterministic function of the seed, the
fractions and the commands, and a change of the fractions at run time does
not shift the stream.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from maglev_model.validation import ParameterError, check_int, check_range

try:
    from maglev_model.signals import Command
except ImportError:  # maglev_model without Command yet: the same fields (as maglev_sim.reference)
    class Command(NamedTuple):  # type: ignore[no-redef]
        """Actuator command: absolute coil voltage (V), slider velocities (m/s), enable."""

        coil_voltage: float
        slider_velocity: tuple
        enable: bool

# RawSample flag bits (= maglev_sim.rig FLAG_*; not imported from there so that this module
# and maglev_sim.node_config stay light: test_sim_faults checks that they agree)
FLAG_LINK_LOSS = 8
FLAG_LATE_COMMAND = 16

__all__ = [
    "WAITING",
    "RUN",
    "TRIPPED",
    "WATCHDOG_PERIODS_RANGE",
    "FRACTION_RANGE",
    "LinkConfig",
    "LinkCounters",
    "LinkStep",
    "CommandLink",
    "SAFE_COMMAND",
]

WAITING, RUN, TRIPPED = "waiting", "run", "tripped"

#: Allowed ``command_watchdog_periods`` (consecutive periods without a command before the trip).
WATCHDOG_PERIODS_RANGE = (1, 1_000_000)
#: Allowed injection fractions.
FRACTION_RANGE = (0.0, 1.0)

#: The safe output of a tripped link: coil 0 V, slider speed commands 0, power stage disabled.
SAFE_COMMAND = Command(0.0, (0.0, 0.0), False)

#: Salt of the injection stream's seed (keeps it independent of the rig's noise stream).
_STREAM_SALT = 0x6C696E6B   # "link"


@dataclass(frozen=True)
class LinkConfig:
    """Settings of the command link (validated on construction).

    Parameters
    ----------
    command_watchdog_periods : int
        Consecutive control periods without a command after which a running
        link trips to the safe output, 1 .. 1 000 000 (periods; default 20,
        20 ms at ``dt = 1 ms``). Held longer, one last command can pull the
        ball onto the pole face before the trip: from the equilibrium, a last
        command E1 + 0.3 V held 50 periods reaches it, 20 periods tolerate up
        to E1 + 1.0 V (``test_sim_faults``). The board emulator's
        ``command_timeout`` default (50 ms, docs/board_protocol.md) is longer.
    sample_loss_fraction : float
        Probability that a sample is not published, 0 .. 1 (dimensionless).
    late_command_fraction : float
        Probability that an arriving command misses its tick and is latched
        one period later, 0 .. 1 (dimensionless).

    Raises
    ------
    ParameterError
        A value outside its range, naming the value and the rule.
    """

    command_watchdog_periods: int = 20
    sample_loss_fraction: float = 0.0
    late_command_fraction: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "command_watchdog_periods",
                           check_int("command_watchdog_periods", self.command_watchdog_periods,
                                     *WATCHDOG_PERIODS_RANGE))
        for name in ("sample_loss_fraction", "late_command_fraction"):
            object.__setattr__(self, name, check_range(name, getattr(self, name), *FRACTION_RANGE))

    def replace(self, **changes: Any) -> "LinkConfig":
        """A validated copy with ``changes``."""
        return dataclasses.replace(self, **changes)


@dataclass
class LinkCounters:
    """Event counts since the last reset (all in periods / samples / commands)."""

    periods: int = 0            # ticks stepped
    missed_periods: int = 0     # ticks without any command arriving in time (held or safe output)
    lost_samples: int = 0       # samples not published (injected)
    late_injected: int = 0      # commands delayed past their tick (injected)
    late_applied: int = 0       # delayed commands latched one period late
    superseded: int = 0         # delayed commands replaced by a newer one before they were latched
    trips: int = 0              # watchdog trips to the safe output
    reenables: int = 0          # returns from tripped to run
    safe_periods: int = 0       # ticks at the safe output because tripped


class LinkStep(NamedTuple):
    """What the link decided at one tick.

    Attributes
    ----------
    command : Command or None
        What the rig latches over the next period (``None``: hold the
        previous one, the rig counts a missing command).
    flags : int
        ``RawSample`` flag bits to add to the next sample
        (``FLAG_LATE_COMMAND``, ``FLAG_LINK_LOSS``).
    publish : bool
        False when the next sample is lost (not published).
    state : str
        Watchdog state after the tick (``waiting``, ``run``, ``tripped``).
    event : str
        ``"tripped"`` or ``"reenabled"`` at the tick it happened, else ``""``.
    """

    command: Any
    flags: int
    publish: bool
    state: str
    event: str


class CommandLink:
    """Command watchdog and link-fault injection of the simulated board (module docstring).

    Parameters
    ----------
    config : LinkConfig, default ``LinkConfig()``.
    seed : int, >= 0
        Seed of the injection draws (the sim node's ``seed``).
    """

    def __init__(self, config: LinkConfig | None = None, seed: int = 0):
        self.config = LinkConfig() if config is None else config
        self.reset(seed)

    # --- configuration ----------------------------------------------------------------
    def configure(self, config: LinkConfig) -> None:
        """Change the settings at run time (state, counters and draw stream are kept).

        A smaller ``command_watchdog_periods`` applies from the next tick (a link
        already that long without a command trips then).
        """
        if not isinstance(config, LinkConfig):
            raise ParameterError(f"config = {config!r}: expected a LinkConfig")
        self.config = config

    def reset(self, seed: int | None = None) -> None:
        """Back to ``waiting`` with zero counters and the draw stream restarted.

        Parameters
        ----------
        seed : int, optional
            New seed (>= 0); default the previous one.
        """
        if seed is not None:
            self.seed = check_int("seed", seed, 0)
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, _STREAM_SALT]))
        self.state = WAITING
        self.counters = LinkCounters()
        self.missed_in_a_row = 0
        self.tripped_at = -1          # period index of the last trip (-1: never)
        self._delayed = None          # command delayed past the previous tick
        self._reenable = False

    def request_reenable(self) -> bool:
        """Ask to leave ``tripped`` at the next tick at which a command arrives.

        Returns
        -------
        bool
            True when the link is tripped (the request is armed), False otherwise
            (nothing to re-enable; no request is kept).
        """
        self._reenable = self.state == TRIPPED
        return self._reenable

    @property
    def reenable_pending(self) -> bool:
        """A re-enable is armed and waits for a command."""
        return self._reenable

    @property
    def late_pending(self) -> bool:
        """A command delayed past the last tick waits to be latched at the next one."""
        return self._delayed is not None

    # --- the tick ----------------------------------------------------------------------
    def step(self, command, dt: float) -> LinkStep:
        """Decide the latch of one sample tick.

        Parameters
        ----------
        command : Command or None
            The command answering the previous sample, as received before
            this tick (``None``: none arrived).
        dt : float
            Control period (s), > 0; the watchdog counts these periods.

        Returns
        -------
        LinkStep
            What to latch, the flags and the publication of the next sample.
        """
        if not (isinstance(dt, (int, float)) and dt > 0.0 and dt < float("inf")):
            raise ParameterError(f"dt = {dt!r}: expected a finite value > 0 (s)")
        cfg, c = self.config, self.counters
        u_late, u_loss = self._rng.random(2)
        c.periods += 1
        on_time = command
        delayed_now = None
        if on_time is not None and u_late < cfg.late_command_fraction:
            delayed_now, on_time = on_time, None           # misses this tick, arrives after it
            c.late_injected += 1
        arrived = on_time if on_time is not None else self._delayed
        if on_time is not None and self._delayed is not None:
            c.superseded += 1                              # a newer command came in the meantime
        elif on_time is None and self._delayed is not None:
            c.late_applied += 1
        self._delayed = delayed_now
        flags = 0 if on_time is not None else FLAG_LATE_COMMAND
        if arrived is None:
            self.missed_in_a_row += 1
            c.missed_periods += 1
        else:
            self.missed_in_a_row = 0

        event = ""
        if self.state == WAITING and arrived is not None:
            self.state = RUN
        if self.state == RUN and self.missed_in_a_row > cfg.command_watchdog_periods:
            self.state = TRIPPED
            self.tripped_at = c.periods
            c.trips += 1
            event = "tripped"
        elif self.state == TRIPPED and self._reenable and arrived is not None:
            self.state = RUN
            self._reenable = False
            c.reenables += 1
            event = "reenabled"

        if self.state == TRIPPED:
            latch = SAFE_COMMAND
            flags |= FLAG_LINK_LOSS
            c.safe_periods += 1
        else:
            latch = arrived                                # None: the rig holds the previous one
        publish = not (u_loss < cfg.sample_loss_fraction)
        if not publish:
            c.lost_samples += 1
        return LinkStep(latch, flags, publish, self.state, event)

    # --- reporting -----------------------------------------------------------------------
    def describe(self) -> str:
        """One line on the watchdog state (for diagnostics)."""
        n = self.config.command_watchdog_periods
        if self.state == TRIPPED:
            return (f"command watchdog tripped: no command for more than {n} periods; coil at the "
                    f"safe output (0 V), sliders stopped"
                    + ("; re-enable armed, waiting for a command" if self._reenable
                       else "; sim/reenable (or sim/reset) to resume"))
        if self.state == WAITING:
            return "command watchdog waiting for the first command"
        return f"command watchdog running ({self.missed_in_a_row} of {n} periods without a command)"
