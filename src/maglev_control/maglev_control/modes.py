"""Mode machine and smooth gap references of the controller (pure; time is an argument).

Modes (numbers of ``maglev_msgs/ControllerStatus`` MODE_*)::

    IDLE --levitate--> LIFTOFF --(ramp done)--> LEVITATE --land--> LANDING --(done)--> IDLE
      any --estop--> ESTOP (coil off now)           ESTOP/FAULT --reset--> IDLE
      LIFTOFF/LEVITATE --fault--> LANDING --(done)--> FAULT (coil off)
      coil must be cut (non-finite estimate, pole contact) --> FAULT at once

Gap reference ``x_ref(t)`` (x positive down, 0 = nominal gap):

- LIFTOFF: a pre-charge of ``hold`` s at the support: the coil current is
  brought up along a minimum-jerk ramp to ``precharge_level`` of the lift-off
  current (the pull stays below the weight, the ball still rests) under a
  current loop only, because the state estimate of a ball lying on the
  support with the coil off is meaningless (the linear observer sees a
  "falling" ball); the observer converges meanwhile. Then a minimum-jerk ramp
  ``support_x -> 0`` of ``duration`` s under the full controller. Minimum jerk
  ``s(u) = 10u^3 - 15u^4 + 6u^5`` starts and ends with zero velocity and
  acceleration, so the equilibrium feed-forward has no step. With
  ``confirm_required`` (the ``gap_integral`` law) LIFTOFF does not end with
  the ramp: the reference stays at the nominal point until the controller's
  supervision calls :meth:`ModeMachine.confirm_liftoff` (the estimated gap
  has settled there) or declares the lift-off failed (:meth:`ModeMachine.fault`).
- LANDING: minimum-jerk from the present reference to ``support_x +
  overtravel`` (the ball is pressed onto the support), then the coil is cut.

:class:`ModeMachine` only decides modes and references; the controller
applies them (coil on/off, gains).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Mapping

from maglev_model.validation import check_nonnegative, check_positive, check_range

__all__ = ["Mode", "ModeConfig", "ModeMachine", "Reference", "minimum_jerk", "REQUESTS"]


class Mode(IntEnum):
    """``maglev_msgs/ControllerStatus`` MODE_*."""

    IDLE = 0
    LIFTOFF = 1
    LEVITATE = 2
    LANDING = 3
    ESTOP = 4
    FAULT = 5


#: request names (``maglev_msgs/SetMode`` REQUEST_* 1..4)
REQUESTS = ("levitate", "land", "estop", "reset")


def minimum_jerk(u: float) -> tuple[float, float, float]:
    """``(s, ds/du, d2s/du2)`` of the minimum-jerk blend on ``u`` in [0, 1] (clamped)."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    u2 = u * u
    s = u2 * u * (10.0 - 15.0 * u + 6.0 * u2)
    ds = 30.0 * u2 * (1.0 - u) ** 2
    dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return s, ds, dds


@dataclass(frozen=True)
class ModeConfig:
    """Lift-off / landing settings (``config/controller.yaml``: ``support_x``, ``liftoff.*``, ``landing.*``)."""

    support_x: float = 1.5e-3  #: m, landing support below the nominal point (sim: the same default)
    liftoff_hold: float = 0.3  #: s of pre-charge at the support (current loop only)
    precharge_level: float = 0.95  #: fraction of the lift-off current reached in the pre-charge
    precharge_ramp: float = 0.15  #: s of the current ramp within the pre-charge
    liftoff_duration: float = 1.0  #: s, minimum-jerk ramp support -> nominal
    landing_duration: float = 1.0  #: s, minimum-jerk ramp nominal -> support
    landing_overtravel: float = 0.3e-3  #: m, reference beyond the support at the end of a landing
    landing_off_delay: float = 0.1  #: s at the end of the landing ramp before the coil is cut
    reset_off_time: float = 0.5  #: s the coil must have been off before a reset (the ball has dropped)

    def __post_init__(self) -> None:
        check_range("support_x", self.support_x, 0.0, 20.0e-3, "m")
        check_nonnegative("liftoff.hold", self.liftoff_hold, "s")
        check_range("liftoff.precharge_level", self.precharge_level, 0.0, 0.99)
        check_range("liftoff.precharge_ramp", self.precharge_ramp, 1.0e-3, max(self.liftoff_hold, 1.0e-3), "s")
        check_positive("liftoff.duration", self.liftoff_duration, "s")
        check_positive("landing.duration", self.landing_duration, "s")
        check_range("landing.overtravel", self.landing_overtravel, 0.0, 5.0e-3, "m")
        check_nonnegative("landing.off_delay", self.landing_off_delay, "s")
        check_nonnegative("reset_off_time", self.reset_off_time, "s")

    @classmethod
    def from_mapping(cls, flat: Mapping[str, Any]) -> "ModeConfig":
        keys = {"support_x": "support_x", "liftoff.hold": "liftoff_hold",
                "liftoff.duration": "liftoff_duration",
                "liftoff.precharge_level": "precharge_level", "liftoff.precharge_ramp": "precharge_ramp", "landing.duration": "landing_duration",
                "landing.overtravel": "landing_overtravel", "landing.off_delay": "landing_off_delay",
                "reset_off_time": "reset_off_time"}
        return cls(**{attr: float(flat[k]) for k, attr in keys.items() if k in flat})


@dataclass(frozen=True)
class Reference:
    """Gap reference at one instant: position, velocity, acceleration (m, m/s, m/s^2)."""

    x: float = 0.0
    v: float = 0.0
    a: float = 0.0
    #: during the lift-off pre-charge: the fraction of the lift-off current to hold (else None)
    precharge: float | None = None


class ModeMachine:
    """Modes and the gap reference; every method takes the time ``t`` (s).

    ``request(name, t)`` answers ``(accepted, reason)``; ``fault(reason, t)``
    starts a controlled landing that ends in FAULT; ``cut(reason, t)`` cuts the
    coil now (FAULT); ``reference(t)`` advances the ramps and returns the
    present :class:`Reference` (it also ends LIFTOFF and LANDING). ``t`` may
    be ``None`` in ``request``: the ramp then starts at the next ``reference``
    call (the node answers a service between two samples).
    """

    def __init__(self, config: ModeConfig | None = None) -> None:
        self.config = config or ModeConfig()
        self.mode = Mode.IDLE
        self.faults: list[str] = []
        self._t0: float | None = None  # start of the present ramp
        self._from = self.config.support_x
        self._to = self.config.support_x
        self._off_since: float | None = 0.0  # coil off since (None: on)
        self._fault_landing = False
        self._last_t = 0.0
        self._ref = Reference(self.config.support_x)
        #: fraction of the lift-off current reached in the pre-charge (the law's; default the config's)
        self.precharge_level = self.config.precharge_level
        #: LIFTOFF ends only on :meth:`confirm_liftoff` (False: at the end of the ramp)
        self.confirm_required = False

    # -- queries --------------------------------------------------------------------
    @property
    def coil_on(self) -> bool:
        return self.mode in (Mode.LIFTOFF, Mode.LEVITATE, Mode.LANDING)

    @property
    def name(self) -> str:
        return self.mode.name.lower()

    # -- requests -------------------------------------------------------------------
    def request(self, name: str, t: float | None = None) -> tuple[bool, str]:
        """Apply a mode request (``levitate``, ``land``, ``estop``, ``reset``)."""
        m = self.mode
        if name == "estop":
            self._enter(Mode.ESTOP, t)
            return True, ""
        if name == "levitate":
            if m == Mode.IDLE:
                self._start_ramp(Mode.LIFTOFF, self.config.support_x, 0.0, t)
                self.faults = []
                return True, ""
            if m in (Mode.LIFTOFF, Mode.LEVITATE):
                return True, f"mode = {self.name}: already levitating"
            if m == Mode.LANDING:
                return False, "mode = landing: wait until the ball has landed (idle), then levitate"
            return False, f"mode = {self.name}: request reset first"
        if name == "land":
            if m in (Mode.LIFTOFF, Mode.LEVITATE):
                self._start_ramp(Mode.LANDING, self._ref.x,
                                 self.config.support_x + self.config.landing_overtravel, t)
                return True, ""
            if m == Mode.LANDING:
                return True, "mode = landing: already landing"
            return False, f"mode = {self.name}: nothing to land (the coil is off)"
        if name == "reset":
            if m not in (Mode.ESTOP, Mode.FAULT):
                return False, f"mode = {self.name}: reset only leaves estop or fault"
            now = self._last_t if t is None else t
            off = self._off_since
            if off is None or now - off < self.config.reset_off_time:
                return False, (f"mode = {self.name}: coil off for less than "
                               f"{self.config.reset_off_time:g} s, the ball may not rest on the support yet")
            self.mode = Mode.IDLE
            self.faults = []
            self._ref = Reference(self.config.support_x)
            return True, ""
        return False, f"request = {name!r}: expected one of {list(REQUESTS)}"

    def fault(self, reason: str, t: float | None = None) -> bool:
        """A fault while the coil is on: controlled landing, then FAULT. True if it changed the mode."""
        if reason not in self.faults:
            self.faults.append(reason)
        if self.mode in (Mode.LIFTOFF, Mode.LEVITATE):
            self._start_ramp(Mode.LANDING, self._ref.x,
                             self.config.support_x + self.config.landing_overtravel, t)
            self._fault_landing = True
            return True
        if self.mode == Mode.LANDING:
            self._fault_landing = True
        return False

    def cut(self, reason: str, t: float | None = None) -> None:
        """Coil off now (FAULT), e.g. no usable estimate at all."""
        if reason not in self.faults:
            self.faults.append(reason)
        if self.mode != Mode.ESTOP:
            self._enter(Mode.FAULT, t)

    # -- time -------------------------------------------------------------------------
    def reference(self, t: float) -> Reference:
        """The gap reference at ``t`` (advances LIFTOFF -> LEVITATE and LANDING -> IDLE/FAULT)."""
        self._last_t = t
        c = self.config
        if self.mode in (Mode.LIFTOFF, Mode.LANDING) and self._t0 is None:
            self._t0 = t
        if self.mode == Mode.LIFTOFF:
            r = self.peek(t)
            if t - self._t0 >= c.liftoff_hold + c.liftoff_duration:
                if not self.confirm_required:
                    self.mode = Mode.LEVITATE
                r = Reference(self._to)
            self._ref = r
        elif self.mode == Mode.LANDING:
            r = self.peek(t)
            if t - self._t0 >= c.landing_duration + c.landing_off_delay:
                self._enter(Mode.FAULT if self._fault_landing else Mode.IDLE, t)
                r = Reference(c.support_x)
            self._ref = r
        elif self.mode == Mode.LEVITATE:
            self._ref = Reference(0.0)
        else:
            self._ref = Reference(c.support_x)
        return self._ref

    def peek(self, t: float) -> Reference:
        """The reference at ``t`` of the present ramp, without changing anything."""
        c = self.config
        if self.mode == Mode.LEVITATE:
            return Reference(0.0)
        if self.mode not in (Mode.LIFTOFF, Mode.LANDING):
            return Reference(c.support_x)
        t0 = t if self._t0 is None else self._t0
        tau = t - t0
        if self.mode == Mode.LANDING:
            return self._ramp(tau, c.landing_duration)
        if tau < c.liftoff_hold:
            s, _, _ = minimum_jerk(tau / c.precharge_ramp)
            return Reference(self._from, precharge=self.precharge_level * s)
        return self._ramp(tau - c.liftoff_hold, c.liftoff_duration)

    @property
    def present(self) -> Reference:
        return self._ref

    def liftoff_ramp_end(self) -> float | None:
        """Time (s) at which the present lift-off ramp ends (None: not lifting off, or not started)."""
        if self.mode != Mode.LIFTOFF or self._t0 is None:
            return None
        return self._t0 + self.config.liftoff_hold + self.config.liftoff_duration

    def confirm_liftoff(self) -> None:
        """The ball holds the nominal gap: LIFTOFF -> LEVITATE (after the ramp only)."""
        if self.mode == Mode.LIFTOFF and self._t0 is not None and self._last_t >= self.liftoff_ramp_end():
            self.mode = Mode.LEVITATE
            self._ref = Reference(0.0)

    def abort_liftoff(self, reason: str, t: float | None = None) -> None:
        """Back to IDLE (coil off) during the pre-charge, the ball never left the support."""
        if reason not in self.faults:
            self.faults.append(reason)
        self._enter(Mode.IDLE, t)

    # -- helpers ------------------------------------------------------------------------
    def _ramp(self, tau: float, duration: float) -> Reference:
        s, ds, dds = minimum_jerk(tau / duration)
        d = self._to - self._from
        return Reference(self._from + d * s, d * ds / duration, d * dds / duration ** 2)

    def _start_ramp(self, mode: Mode, start: float, end: float, t: float | None) -> None:
        self.mode = mode
        self._from, self._to = float(start), float(end)
        self._t0 = t
        self._off_since = None
        if mode != Mode.LANDING:
            self._fault_landing = False

    def _enter(self, mode: Mode, t: float | None) -> None:
        if self.coil_on or self._off_since is None:
            self._off_since = self._last_t if t is None else t
        self.mode = mode
        self._fault_landing = False
        self._t0 = None
        self._ref = Reference(self.config.support_x)
