"""Hall-sensor calibration at the support, before each lift-off (pure, no rclpy).

Without a gap sensor the gap is read through the Hall model (3.16),

.. math::

    h_n = (a i + b)\\left(\\frac{p}{X_1 + x} + \\sigma^y_n q y + \\sigma^z_n r z + s\\right),

so an error of the model moves the held gap: +1 % in ``a`` moves it by about
0.1 mm, +1 % in ``p`` or ``s`` by about 0.05 mm (docs/robustness.md). The one
place where the gap is known without a sensor is the support: the ball rests
on it at ``x = support_x`` (``y = z = 0``) whenever the coil is off, and stays
there while the coil current is well below the lift-off current at that gap,
whose force is at most ``current_fraction**2`` of the ball's weight.

:class:`SupportCalibration` watches the samples for such a *session*: the coil
off (``i < off_current``) for ``settle_time`` s, then the lift-off's
pre-charge ramp, up to ``current_fraction`` of the design lift-off current
``I_s = (X + x_s) sqrt(m g / k)`` (2.21). Over the session it fits each sensor
by least squares as a line in the current,

.. math:: h_n \\approx c_{1n} i + c_{0n} = (\\hat a_n i + \\hat b_n) S_s,
    \\qquad S_s = \\frac{p}{X_1 + x_s} + s

(running sums, O(1) per sample), which gives each sensor's own gain
``(a_n i + b_n)`` with the design's ``p`` and ``s``. From then on each reading
is mapped onto the design model,

.. math:: \\tilde h_n = h_n \\frac{a i + b}{\\hat a_n i + \\hat b_n},

and its deviation is taken from the model's steady voltage (3.21)
``H = (a I_eq + b)(p / X_1 + s)``: exact for errors of ``a``, ``b`` and a
common scale of ``p`` and ``s``, whatever the current; what remains is the
error of the ratio ``p/s``, about 13 um of gap per 2 % (docs/robustness.md).

A sample with the coil drive off is fitted at ``i = 0``, not at its measured current, which is
the ADC's noise (variance ``sigma_i^2``): noise in the regressor biases a least-squares slope
towards zero by the factor ``1 / (1 + n_off sigma_i^2 / S_ii)`` (regression dilution), and
``n_off`` grows with the time the ball has lain on the support.

Before the first session (a run that starts levitating) the deviations are ``h_n - H1n`` of
the plant file, as without this calibration. The fit stays
until the next session has its own (the next lift-off from the support).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from maglev_model.params import ModelParams, equilibrium_current
from maglev_model.validation import check_bool, check_int, check_positive, check_range

__all__ = ["SupportConfig", "SupportCalibration"]


@dataclass(frozen=True)
class SupportConfig:
    """Settings of the calibration at the support (``config/estimator.yaml``: ``support_calibration.*``)."""

    enabled: bool = True
    #: m, the support below the nominal point (the controller's and the simulator's ``support_x``)
    support_x: float = 1.5e-3
    #: upper limit of a sample of the session, as a fraction of the design lift-off current at
    #: the support: the force is then at most 0.56 of the weight, so the ball stays on the support
    #: for any plant whose m/k is at least 0.56 of the design's
    current_fraction: float = 0.75
    #: A, below this the coil counts as off
    off_current: float = 0.02
    #: s with the coil off before a session starts (the ball falls 1.5 mm in 17 ms)
    settle_time: float = 0.05
    #: samples with the coil off that a fit needs
    min_off_samples: int = 20
    #: a fit needs the session's current to have reached this fraction of the lift-off current
    min_current_fraction: float = 0.4
    #: a sensor's fitted gain (a i + b at I_eq, and a) may differ from the model's by at most
    #: this fraction; beyond it the sensor keeps the plant file's H1n (a faulty or misplaced sensor)
    gain_tolerance: float = 0.25

    def __post_init__(self) -> None:
        object.__setattr__(self, "enabled", check_bool("support_calibration.enabled", self.enabled))
        check_range("support_calibration.support_x", self.support_x, 0.0, 20.0e-3, "m")
        check_range("support_calibration.current_fraction", self.current_fraction, 0.05, 0.95)
        check_positive("support_calibration.off_current", self.off_current, "A")
        check_positive("support_calibration.settle_time", self.settle_time, "s")
        check_int("support_calibration.min_off_samples", self.min_off_samples, 2, 100000)
        check_range("support_calibration.min_current_fraction", self.min_current_fraction, 0.05,
                    self.current_fraction)
        check_range("support_calibration.gain_tolerance", self.gain_tolerance, 0.01, 0.9)


class SupportCalibration:
    """Per-sensor Hall gains fitted at the support; deviations of the readings from the model.

    Parameters
    ----------
    params : ModelParams
        The design plant and Hall model (``plant.X1``, ``plant.X``, ``m``, ``g``, ``k``;
        ``hall.a``, ``b``, ``p``, ``s``, ``H1``).
    config : SupportConfig
    steady : sequence of 4 floats, optional
        The steady voltages H11..H14 (V) used before the first fit (default the plant
        file's ``hall.H1``; the observer passes those of its ``hall_steady``).

    Attributes
    ----------
    gains : numpy.ndarray or None
        ``(4, 2)``: each sensor's fitted ``(a_n, b_n)`` (V/A, V), None before the first fit.
    accepted : numpy.ndarray
        ``(4,)`` bool: the sensors whose fit is applied.
    fits : int
        Sessions that gave a fit.
    """

    def __init__(self, params: ModelParams, config: SupportConfig, steady: Sequence[float] | None = None) -> None:
        self.config = config
        h, p = params.hall, params.plant
        self._a, self._b = float(h.a), float(h.b)
        self.S_s = h.p / (p.X1 + config.support_x) + h.s
        self.H_model = (h.a * p.I_eq + h.b) * (h.p / p.X1 + h.s)
        self.H_plant = np.array(h.H1 if steady is None else steady, dtype=float)
        self.I_eq = float(p.I_eq)
        #: A, design lift-off current at the support (2.21)
        self.I_support = equilibrium_current(p.m, p.g, p.k, p.X + config.support_x)
        self._i_max = config.current_fraction * self.I_support
        self._i_fit = config.min_current_fraction * self.I_support
        self.gains = None
        self.accepted = np.zeros(4, dtype=bool)
        self.fits = 0
        self.t_fit = math.nan
        self._sh = np.zeros(4)
        self._sih = np.zeros(4)
        # per sensor (a, b, a_n, b_n, H): deviation = h (a i + b) / (a_n i + b_n) - H;
        # without a fit (0, 1, 0, 1, H1n): h - H1n
        self._rows = tuple((0.0, 1.0, 0.0, 1.0, float(H)) for H in self.H_plant)
        self.reset()

    def reset(self) -> None:
        """Forget the session under way (the fit in use stays)."""
        self._off_since = math.nan
        self._open = False
        self._n = 0
        self._n_off = 0
        self._si = self._sii = 0.0
        self._i_top = 0.0
        self._fitted = False
        self._sh[:] = 0.0
        self._sih[:] = 0.0

    @property
    def in_session(self) -> bool:
        """Whether the samples are being fitted (the ball on the support)."""
        return self._open

    def add(self, t: float, current: float, hall: Sequence[float], *, enabled: bool) -> None:
        """Book one sample (time ``t`` s, measured coil current A, h1..h4 V).

        ``enabled``: the sample's coil drive (``RawSample.enabled``). With the drive off the
        current is zero whatever the ADC reads, and the sample is fitted at ``i = 0``.
        """
        cfg = self.config
        off = current < cfg.off_current
        if off:
            if self._off_since != self._off_since:  # nan: the coil has just gone off
                self._off_since = t
            if not self._open and t - self._off_since >= cfg.settle_time - 1e-9:
                self.reset()
                self._off_since = t
                self._open = True
        else:
            self._off_since = math.nan
            if not self._open:
                return
            if current > self._i_max:  # the lift-off is under way: the session ends
                self._open = False
                return
        if not self._open:
            return
        h = np.asarray(hall, dtype=float)
        i = current if enabled else 0.0
        self._n += 1
        self._n_off += off
        self._si += i
        self._sii += i * i
        self._sh += h
        self._sih += i * h
        if current > self._i_top:
            self._i_top = current
        if self._n_off >= cfg.min_off_samples and self._i_top >= self._i_fit:
            self._fit(t)

    def _fit(self, t: float) -> None:
        n = self._n
        mi = self._si / n
        var = self._sii / n - mi * mi
        if not var > 0.0:
            return
        mh = self._sh / n
        c1 = (self._sih / n - mi * mh) / var
        c0 = mh - c1 * mi
        a_n, b_n = c1 / self.S_s, c0 / self.S_s
        model = self._a * self.I_eq + self._b
        fitted = a_n * self.I_eq + b_n
        tol = self.config.gain_tolerance
        ok = (np.isfinite(fitted) & (np.abs(fitted / model - 1.0) <= tol)
              & (np.abs(a_n / self._a - 1.0) <= tol))
        self.gains = np.column_stack([a_n, b_n])
        self.accepted = ok
        self.t_fit = t
        if not self._fitted:
            self._fitted = True
            self.fits += 1
        self._rows = tuple((self._a, self._b, float(an), float(bn), self.H_model) if good
                           else (0.0, 1.0, 0.0, 1.0, float(H))
                           for an, bn, good, H in zip(a_n, b_n, ok, self.H_plant))

    def deviations(self, current: float, hall: Sequence[float], out: np.ndarray) -> np.ndarray:
        """``out[:] = h~_n - H``: the readings mapped onto the design model, less its steady
        voltage (the plant file's ``h_n - H1n`` for a sensor without a fit); returns ``out``.

        Per sample, in floats (four sensors: cheaper than numpy's per-call overhead).
        """
        i = float(current)
        for n, (na, nb, da, db, off) in enumerate(self._rows):
            out[n] = hall[n] * (na * i + nb) / (da * i + db) - off
        return out

    def summary(self) -> str:
        """One line for /diagnostics."""
        if self.gains is None:
            state = "no fit yet (plant H1)"
        else:
            ratios = (self.gains[:, 0] * self.I_eq + self.gains[:, 1]) / (self._a * self.I_eq + self._b)
            parts = [f"h{j + 1} x{r:.4f}" + ("" if ok else " (rejected)")
                     for j, (r, ok) in enumerate(zip(ratios, self.accepted))]
            state = f"gain at I_eq {', '.join(parts)} (t = {self.t_fit:.3f} s)"
        return state + (", session open" if self._open else "")
