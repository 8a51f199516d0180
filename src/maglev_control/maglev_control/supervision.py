"""Levitation supervision without a gap sensor: failed lift-off, ball on the support, ball at the pole face (pure).

The rig has no gap sensor; what the controller knows is the observer's
estimate (its gap follows the Hall sensors, whose reading depends on the gap
and the current only), the measured coil current and the model's lift-off
current. :class:`Supervisor` turns them into three verdicts, each with a
reason that names the numbers:

- **lift-off confirmed** (laws that wait for it, ``ModeMachine.confirm_required``):
  after the ramp, ``|x_hat - x_ref| <= liftoff_tolerance`` for ``liftoff_confirm`` s;
- **lift-off failed**: not confirmed ``liftoff_timeout`` s after the ramp; for
  the laws that do not wait (LQG, LQI): the ball is still on the support
  (below) when the ramp ends;
- **resting on the support** (any law, in LEVITATE): ``x_hat > support_x -
  resting_margin`` for ``resting_time`` s (a ball too heavy for the law's
  current lies on the support while the reference says levitate);
- **at the pole face** (any coil-on mode after the pre-charge): ``x_hat <
  -(X1 - pole_margin)`` for ``pole_time`` s.

The controller acts on them (``maglev_control.levitation``): a failed lift-off
and a resting ball start a controlled landing that ends in FAULT, a ball at the
pole face cuts the coil (FAULT); the reasons go to ``controller_status.faults``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from maglev_model.validation import check_positive

__all__ = ["SupervisionConfig", "Supervisor", "Verdict"]


@dataclass(frozen=True)
class SupervisionConfig:
    """Thresholds of the supervision (``config/controller.yaml`` ``supervision.*``)."""

    liftoff_tolerance: float = 0.3e-3  #: m, |x_hat - x_ref| that counts as lifted off
    liftoff_confirm: float = 0.2  #: s within the tolerance -> LEVITATE
    liftoff_timeout: float = 2.0  #: s after the ramp without confirmation -> lift-off failed
    resting_margin: float = 0.5e-3  #: m, x_hat above support_x - margin counts as on the support
    resting_time: float = 0.3  #: s on the support while levitating -> landing, FAULT
    pole_margin: float = 1.0e-3  #: m, x_hat below -(X1 - margin) counts as at the pole face
    pole_time: float = 0.02  #: s at the pole face -> coil cut

    def __post_init__(self) -> None:
        for name, unit in (("liftoff_tolerance", "m"), ("liftoff_confirm", "s"), ("liftoff_timeout", "s"),
                           ("resting_margin", "m"), ("resting_time", "s"), ("pole_margin", "m"),
                           ("pole_time", "s")):
            object.__setattr__(self, name, check_positive(f"supervision.{name}", getattr(self, name), unit))

    @classmethod
    def from_mapping(cls, flat: Mapping[str, Any]) -> "SupervisionConfig":
        """From flat names ``supervision.<field>``; other keys are ignored."""
        return cls(**{n: float(flat[f"supervision.{n}"]) for n in cls.__dataclass_fields__
                      if f"supervision.{n}" in flat})


@dataclass(frozen=True)
class Verdict:
    """What :meth:`Supervisor.update` found: ``kind`` ``confirm``, ``failed``, ``resting`` or ``pole``."""

    kind: str
    reason: str = ""


class Supervisor:
    """Timers of the module docstring's verdicts; ``update`` once per estimate."""

    def __init__(self, config: SupervisionConfig, support_x: float, gap: float) -> None:
        self.config = config
        self.support_x = float(support_x)  #: m, the support below the nominal point
        self.gap = float(gap)  #: m, nominal gap X1 (the pole face is at x = -X1)
        self.reset()

    def reset(self) -> None:
        self._near_since: float | None = None
        self._resting_since: float | None = None
        self._pole_since: float | None = None

    def update(self, t: float, x_hat: float, x_ref: float, *, levitating: bool, ramp_end: float | None,
               awaiting: bool, current: float, liftoff_current: float) -> Verdict | None:
        """One estimate at ``t`` (s): the estimated gap deviation ``x_hat`` (m, down +).

        Parameters
        ----------
        t : float
            Sample time (s).
        x_hat, x_ref : float
            Estimated and reference gap deviation (m).
        levitating : bool
            Mode LEVITATE (the resting check applies).
        ramp_end : float or None
            End of the present lift-off ramp (s), None outside LIFTOFF.
        awaiting : bool
            LIFTOFF waits for a confirmation after the ramp.
        current, liftoff_current : float
            Measured coil current and the model's lift-off current at the support (A), for the reason.

        Returns
        -------
        Verdict or None
        """
        c = self.config
        if x_hat < -(self.gap - c.pole_margin):
            self._pole_since = t if self._pole_since is None else self._pole_since
            if t - self._pole_since >= c.pole_time - 1e-9:
                return Verdict("pole", f"ball at the pole face: estimated x = {x_hat * 1e3:.2f} mm for "
                                       f"{c.pole_time:g} s (pole face at {-self.gap * 1e3:.2f} mm): coil cut")
        else:
            self._pole_since = None
        on_support = x_hat > self.support_x - c.resting_margin
        if levitating and on_support:
            self._resting_since = t if self._resting_since is None else self._resting_since
            if t - self._resting_since >= c.resting_time - 1e-9:
                return Verdict("resting", f"ball resting on the support, not levitating: estimated x = "
                                          f"{x_hat * 1e3:.2f} mm for {c.resting_time:g} s (support at "
                                          f"{self.support_x * 1e3:.2f} mm), coil current {current:.3f} A "
                                          f"(model lift-off current {liftoff_current:.3f} A)")
        else:
            self._resting_since = None
        if ramp_end is None or t < ramp_end:
            self._near_since = None
            return None
        if not awaiting:  # the ramp ends now: LEVITATE next, unless the ball is still on the support
            return self._failed(x_hat, on_support, 0.0, current, liftoff_current) if on_support else None
        if abs(x_hat - x_ref) <= c.liftoff_tolerance:
            self._near_since = t if self._near_since is None else self._near_since
            if t - self._near_since >= c.liftoff_confirm - 1e-9:
                return Verdict("confirm")
        else:
            self._near_since = None
        if t - ramp_end >= c.liftoff_timeout:
            return self._failed(x_hat, on_support, c.liftoff_timeout, current, liftoff_current)
        return None

    def _failed(self, x_hat: float, on_support: bool, after: float, current: float,
                liftoff_current: float) -> Verdict:
        where = "on the support" if on_support else "away from the nominal gap"
        when = f"{after:g} s after the ramp" if after > 0 else "at the end of the ramp"
        return Verdict("failed", f"lift-off failed: estimated x = {x_hat * 1e3:.2f} mm ({where}) "
                                 f"{when} (tolerance "
                                 f"{self.config.liftoff_tolerance * 1e3:.2f} mm), coil current {current:.3f} A "
                                 f"(model lift-off current {liftoff_current:.3f} A)")
