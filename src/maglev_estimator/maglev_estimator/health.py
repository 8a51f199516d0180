"""Estimate health: innovation test (NIS) and raw-sensor fault diagnostics (pure).

Two independent detectors, both O(1) per sample with no allocation:

:class:`NisMonitor`
    The normalised innovation squared ``NIS_k = nu_k' S^-1 nu_k`` of a correct
    Kalman filter is chi-square distributed with ``p`` degrees of freedom
    (``p`` = number of measurements used) and white. Each sample is compared
    with the per-sample threshold ``chi2.isf(alpha, p)``. One exceedance means
    nothing (probability ``alpha`` per sample); a *sustained* excess does: the
    estimate is marked invalid when at least ``count`` of the last ``window``
    samples exceed. Under H0 the exceedances are independent Bernoulli(alpha),
    so one window trips with ``P_w = binom.sf(count - 1, window, alpha)`` and,
    by the union bound over the ``horizon / dt`` overlapping windows, the false
    alarm probability over a horizon is ``<= horizon/dt * P_w``
    (:func:`nis_false_alarm_probability`). The default design (alpha = 1e-3,
    count 10 of 40 samples) gives 5e-16 over 10 min at 1 kHz.

:class:`SensorDiagnostics`
    Tells three failures of a raw channel apart, naming the sensor:

    - *saturated*: the reading sits at the ADC range limit (within ``tol``) for
      ``saturated_samples`` consecutive samples;
    - *disconnected*: the reading is ~0 (|v| <= ``zero_tol``) for
      ``disconnected_samples`` consecutive samples (a Hall element at zero coil
      current still reads ``b (p/X1 + s)`` ~ 50 mV, so 0 V is never a valid
      Hall reading; the current channel is only judged while the coil is
      driven: enabled and an expected current, from the applied voltage
      through the coil's L/R lag, above ``current_expected_min``);
    - *stuck*: the reading does not change at all (|v_k - v_k-1| <= ``stuck_tol``)
      for ``stuck_samples`` consecutive samples (zero variance over a window).
      Real readings carry noise of a few mV and never repeat exactly; this
      test is disabled with ``stuck_samples = 0`` for noise-free simulation.

    Priority when several hold (a dead channel is also constant): saturated,
    then disconnected, then stuck.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import stats

from maglev_model.params import Scales

__all__ = [
    "CHANNEL_NAMES",
    "FAULT_DISCONNECTED",
    "FAULT_INNOVATION",
    "FAULT_NAMES",
    "FAULT_NONE",
    "FAULT_SAFE_OUTPUT",
    "FAULT_SATURATED",
    "FAULT_STUCK",
    "FAULT_TIMEOUT",
    "NisConfig",
    "NisMonitor",
    "SensorConfig",
    "SensorDiagnostics",
    "SensorFault",
    "nis_false_alarm_probability",
    "nis_threshold",
    "smallest_count",
]

#: Fault codes, identical to maglev_msgs/StateEstimate FAULT_* (the node copies them).
FAULT_NONE = 0
FAULT_INNOVATION = 1
FAULT_STUCK = 2
FAULT_SATURATED = 3
FAULT_DISCONNECTED = 4
FAULT_TIMEOUT = 5
#: the rig is at its safe output (its command watchdog tripped: the sample's
#: ``FLAG_LINK_LOSS``): the coil is not driven, so the ball lies on the support
#: whatever the model predicts, and the estimate says nothing about a levitating ball
FAULT_SAFE_OUTPUT = 6
FAULT_NAMES = {
    FAULT_NONE: "none",
    FAULT_INNOVATION: "innovation",
    FAULT_STUCK: "stuck",
    FAULT_SATURATED: "saturated",
    FAULT_DISCONNECTED: "disconnected",
    FAULT_TIMEOUT: "timeout",
    FAULT_SAFE_OUTPUT: "safe_output",
}

#: ``maglev_msgs/RawSample`` FLAG_LINK_LOSS: the rig's command watchdog has tripped (the
#: board's command time-out, or the simulator's): safe output, latched until re-enable
FLAG_LINK_LOSS = 8

#: Raw channels watched by :class:`SensorDiagnostics`, in this order.
CHANNEL_NAMES = ("current", "h1", "h2", "h3", "h4")


# ----------------------------------------------------------------------------
# NIS


def nis_threshold(alpha: float, dof: int) -> float:
    """Per-sample chi-square threshold: ``P(NIS > threshold) = alpha`` for ``dof`` dof."""
    return float(stats.chi2.isf(alpha, dof))


def nis_false_alarm_probability(alpha: float, window: int, count: int, horizon: float, dt: float) -> float:
    """Upper bound of the false-alarm probability of the windowed NIS test.

    ``P_w = P(Binomial(window, alpha) >= count)`` per window; the union bound
    over ``horizon / dt`` window positions gives ``min(1, horizon/dt * P_w)``.
    """
    p_window = float(stats.binom.sf(count - 1, window, alpha))
    return min(1.0, horizon / dt * p_window)


def smallest_count(alpha: float, window: int, target: float, horizon: float, dt: float) -> int:
    """Smallest ``count`` whose false-alarm bound over ``horizon`` is <= ``target``."""
    for count in range(1, window + 1):
        if nis_false_alarm_probability(alpha, window, count, horizon, dt) <= target:
            return count
    raise ValueError(
        f"nis window = {window}: expected a window long enough for a false-alarm "
        f"probability <= {target} over {horizon} s at alpha = {alpha}"
    )


@dataclass(frozen=True)
class NisConfig:
    """Windowed NIS test (see module doc). Times in s, converted with the period."""

    alpha: float = 1.0e-3  #: per-sample exceedance probability under H0 (-)
    window: float = 0.040  #: sliding window (s)
    count: int = 10  #: exceedances in the window that mark the estimate invalid
    recover: float = 0.100  #: exceedance-free time before valid again (s)

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha < 1.0:
            raise ValueError(f"nis.alpha = {self.alpha!r}: expected 0 < alpha < 1")
        if not self.window > 0.0:
            raise ValueError(f"nis.window = {self.window!r}: expected > 0 s")
        if int(self.count) < 1:
            raise ValueError(f"nis.count = {self.count!r}: expected an integer >= 1")
        if not self.recover >= 0.0:
            raise ValueError(f"nis.recover = {self.recover!r}: expected >= 0 s")


class NisMonitor:
    """Per-sample NIS against a chi-square threshold, windowed decision.

    ``update(nis)`` returns True while the excess is sustained (invalid).
    ``update(nis, dof)`` judges one sample of fewer measurements (a channel
    gated out of that sample only) against the threshold of its own ``dof``,
    without changing the monitor's; :meth:`threshold_for` gives it.
    """

    def __init__(self, config: NisConfig, dof: int, dt: float) -> None:
        self.config = config
        self.dof = int(dof)
        self.window = max(1, int(round(config.window / dt)))
        self.count = int(config.count)
        if self.count > self.window:
            raise ValueError(
                f"nis.count = {self.count}: expected <= the window of {self.window} samples"
            )
        self.recover = int(round(config.recover / dt))
        self.threshold = nis_threshold(config.alpha, self.dof)
        self._thresholds = {self.dof: self.threshold}
        self._ring = np.zeros(self.window, dtype=bool)
        self.reset()

    def threshold_for(self, dof: int) -> float:
        """The per-sample threshold for ``dof`` measurements (chi-square, ``config.alpha``)."""
        th = self._thresholds.get(dof)
        if th is None:
            th = self._thresholds[dof] = nis_threshold(self.config.alpha, int(dof))
        return th

    def set_dof(self, dof: int) -> None:
        """Change the number of measurements (after a sensor is dropped)."""
        self.dof = int(dof)
        self.threshold = self.threshold_for(self.dof)
        self.reset()

    def reset(self) -> None:
        self._ring[:] = False
        self._pos = 0
        self._hits = 0
        self._quiet = 0
        self.tripped = False

    def false_alarm_probability(self, horizon: float, dt: float) -> float:
        """Bound of :func:`nis_false_alarm_probability` for this monitor's design."""
        return nis_false_alarm_probability(self.config.alpha, self.window, self.count, horizon, dt)

    def update(self, nis: float, dof: int | None = None) -> bool:
        threshold = self.threshold if dof is None or dof == self.dof else self.threshold_for(dof)
        hit = not (nis <= threshold)  # NaN counts as an exceedance
        ring = self._ring
        pos = self._pos
        self._hits += int(hit) - int(ring[pos])
        ring[pos] = hit
        self._pos = pos + 1 if pos + 1 < self.window else 0
        if self._hits >= self.count:
            self.tripped = True
            self._quiet = 0
        elif self.tripped:
            self._quiet = 0 if hit else self._quiet + 1
            if self._quiet >= self.recover and self._hits == 0:
                self.tripped = False
        return self.tripped


# ----------------------------------------------------------------------------
# raw sensor faults


@dataclass(frozen=True)
class SensorConfig:
    """Raw-channel fault tests (see module doc). Times in s.

    The A/D ranges the tests judge against are not settings: they are the
    rig's scales (plant.yaml ``scales``, :class:`maglev_model.params.Scales`),
    which :class:`SensorDiagnostics` takes.
    """

    range_tol: float = 1.0e-3  #: a reading within this of a limit is "at the limit" (V or A; > 1 LSB)
    zero_tol_hall: float = 0.01  #: |h| below this reads as open circuit (V)
    zero_tol_current: float = 0.01  #: |i| below this reads as open circuit (A)
    current_expected_min: float = 0.2  #: judge the current channel only above this expected current (A)
    stuck_tol: float = 0.0  #: |change| at or below this counts as "no change" (V or A)
    stuck_time: float = 0.010  #: unchanged this long = stuck (s); 0 disables
    saturated_time: float = 0.003  #: at a limit this long = saturated (s)
    disconnected_time: float = 0.005  #: ~0 this long = disconnected (s)

    def __post_init__(self) -> None:
        for name in ("range_tol", "zero_tol_hall", "zero_tol_current", "current_expected_min",
                     "stuck_tol", "stuck_time", "saturated_time", "disconnected_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"sensors.{name} = {value!r}: expected a finite number >= 0")


@dataclass(frozen=True)
class SensorFault:
    """One detected raw-sensor failure."""

    code: int  #: FAULT_STUCK / FAULT_SATURATED / FAULT_DISCONNECTED
    channel: int  #: index into CHANNEL_NAMES
    name: str  #: channel name, e.g. "h3"
    value: float  #: the reading that confirmed it
    t: float  #: sample time of the detection (s)

    @property
    def detail(self) -> str:
        unit = "A" if self.channel == 0 else "V"
        what = {FAULT_STUCK: "stuck (no change over the window)",
                FAULT_SATURATED: "saturated (at the ADC range limit)",
                FAULT_DISCONNECTED: "disconnected (reads ~0)"}[self.code]
        return f"{self.name} {what}: {self.value:.4g} {unit} at t = {self.t:.3f} s"


class SensorDiagnostics:
    """Consecutive-sample counters per channel (current, h1..h4); no buffers.

    ``update(current, hall, expected_current, enabled, t)`` returns the list
    of faults active now (empty list when healthy; the same list object is
    reused, copy it to keep it). A fault latches until :meth:`reset`.
    ``suspect`` is the first unconfirmed channel whose reading is implausible
    in this very sample (at a range limit or ~0), -1 if none: the observer
    leaves it out of this sample's update while the fault is being confirmed.
    """

    def __init__(self, config: SensorConfig, scales: Scales, dt: float) -> None:
        self.config = config
        n = lambda s: max(1, int(math.ceil(s / dt - 1e-9)))  # noqa: E731
        self.n_stuck = n(config.stuck_time) if config.stuck_time > 0 else 0
        self.n_sat = n(config.saturated_time)
        self.n_disc = n(config.disconnected_time)
        # A/D ranges in SI: +-full scale through the channel's gain (10 A at 1 V/A, 10 V of h)
        hall = scales.hall_adc_full_scale / scales.hall_adc_gain
        current = scales.shunt_adc_full_scale / scales.current_adc_gain
        tol = config.range_tol
        self._lo = [-current + tol] + [-hall + tol] * 4
        self._hi = [current - tol] + [hall - tol] * 4
        self._zero = [config.zero_tol_current] + [config.zero_tol_hall] * 4
        self.faults: list[SensorFault] = []
        self.reset()

    def reset(self) -> None:
        self._prev = [math.nan] * 5
        self._same = [0] * 5
        self._sat = [0] * 5
        self._disc = [0] * 5
        self._latched = [0] * 5
        self.suspect = -1
        self.faults.clear()

    @property
    def faulty_channels(self) -> tuple[int, ...]:
        return tuple(f.channel for f in self.faults)

    def update(self, current: float, hall: Sequence[float], current_expected: float,
               enabled: bool, t: float) -> list[SensorFault]:
        judge_current = enabled and current_expected >= self.config.current_expected_min
        self.suspect = -1
        for ch in range(5):
            v = float(current) if ch == 0 else float(hall[ch - 1])
            if v != v:  # NaN: treat as disconnected at once
                self._disc[ch] = self.n_disc
            else:
                self._sat[ch] = self._sat[ch] + 1 if (v >= self._hi[ch] or v <= self._lo[ch]) else 0
                self._disc[ch] = self._disc[ch] + 1 if abs(v) <= self._zero[ch] else 0
                prev = self._prev[ch]
                self._same[ch] = self._same[ch] + 1 if abs(v - prev) <= self.config.stuck_tol else 0
            self._prev[ch] = v
            if self._latched[ch] or (ch == 0 and not judge_current):
                continue
            if self.suspect < 0 and (self._sat[ch] or self._disc[ch]):
                self.suspect = ch  # implausible now, not yet confirmed
            code = 0
            if self._sat[ch] >= self.n_sat and abs(v) > self._zero[ch]:
                code = FAULT_SATURATED
            elif self._disc[ch] >= self.n_disc:
                code = FAULT_DISCONNECTED
            elif self.n_stuck and self._same[ch] >= self.n_stuck - 1:
                code = FAULT_STUCK
            if code:
                self._latched[ch] = code
                self.faults.append(SensorFault(code, ch, CHANNEL_NAMES[ch], v, float(t)))
        return self.faults
