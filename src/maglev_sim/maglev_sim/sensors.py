"""Sensor imperfections of the rig (Chapter 6, SPEC section 9-10): pure numpy.

- anti-alias filter G5 (6.8): 4th-order Butterworth, f_c = 5 kHz, its exact
  discretisation for inputs linear over one internal step (:func:`g5_discretise`)
  and its frequency response (:func:`g5_response`);
- white measurement noise, slider-motor PWM interference (aliased by the
  sampling), A/D resolution and range, encoder quantisation (2.1) and sensor
  faults: :class:`SensorChain` (the per-sample arithmetic runs in
  :func:`maglev_sim.kernel.sense`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from maglev_model.params import Scales

from . import kernel as K
from .kernel import FAULT_CODES
from .options import CHANNELS, SimOptions

__all__ = [
    "G5_NUM",
    "G5_DEN",
    "g5_response",
    "g5_state_space",
    "g5_discretise",
    "SensorChain",
]

#: Numerator of G5(s) (6.8), highest power first.
G5_NUM = (9.741e17,)
#: Denominator of G5(s) (6.8): s^4 + 8.209e4 s^3 + 3.370e9 s^2 + 8.102e13 s + 9.741e17.
G5_DEN = (1.0, 8.209e4, 3.370e9, 8.102e13, 9.741e17)


def g5_response(frequency_hz):
    """Complex response ``G5(j 2 pi f)`` of (6.8) at ``frequency_hz`` (Hz)."""
    s = 2j * np.pi * np.asarray(frequency_hz, dtype=float)
    return np.polyval(G5_NUM, s) / np.polyval(G5_DEN, s)


def g5_state_space():
    """A well-scaled realisation (A, B, C) of G5 (6.8), D = 0.

    Controllable canonical form in the time scale ``tau = w0 t`` with
    ``w0 = den[4]^(1/4)`` (= 2 pi 5 kHz), so that the states are of the order of
    the signal; DC gain ``num/den[4]`` (= 1).
    """
    den = np.asarray(G5_DEN, dtype=float)
    w0 = den[4] ** 0.25
    a = den[1:] / w0 ** np.arange(1, 5)  # normalised coefficients a3', a2', a1', a0'
    A = np.zeros((4, 4))
    A[0, :] = -a
    A[1:, :-1] = np.eye(3)
    B = np.array([1.0, 0.0, 0.0, 0.0])
    C = np.array([0.0, 0.0, 0.0, G5_NUM[0] / w0**4])
    return w0 * A, w0 * B, C


def g5_discretise(h: float):
    """Exact discretisation of G5 for an input linear over each step ``h`` (s).

    With ``u(t) = u0 + (u1 - u0) t/h`` on a step,
    ``x(h) = Phi x(0) + (P0 - P1) u0 + P1 u1`` where
    ``P0 = int_0^h e^{A s} ds B`` and ``P1 = (1/h) int_0^h e^{A s} (h - s) ds B``,
    both from one block matrix exponential.

    Returns
    -------
    phi (4, 4), ga (4,), gb (4,), c (4,), x_per_unit (4,)
        ``x+ = phi x + ga u0 + gb u1``, ``y = c . x``; ``x_per_unit`` is the
        steady state for a unit constant input (to start the filter settled).
    """
    A, B, C = g5_state_space()
    n = 4
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A * h
    M[:n, n] = B * h
    M[n, n + 1] = 1.0
    E = expm(M)
    phi = E[:n, :n]
    p0 = E[:n, n]           # int_0^h e^{A s} B ds
    p1 = E[:n, n + 1]       # int_0^h e^{A s} B (h - s)/h ds
    x_unit = -np.linalg.solve(A, B)
    return phi, p0 - p1, p1, C.copy(), x_unit


class SensorChain:
    """A/D side of the rig: noise, PWM interference, A/D converter, encoders, faults.

    Writes its constants into the rig's packed buffers (:class:`maglev_sim.kernel.Buffers`)
    and holds the random streams; the per-sample arithmetic is
    :func:`maglev_sim.kernel.sense`.

    Parameters
    ----------
    scales : maglev_model.params.Scales
        The rig's A/D ranges, amplifier gains and encoders (plant.yaml ``scales``).
    options : SimOptions
    rng : numpy.random.Generator of the white noise and the PWM frequency jitter
        (drawn a block at a time: deterministic per seed).
    pwm_rng : numpy.random.Generator of the PWM phases.
    buffers : kernel.Buffers
    """

    BLOCK = 4096

    def __init__(self, scales: Scales, options: SimOptions, rng: np.random.Generator,
                 pwm_rng: np.random.Generator, buffers):
        self.scales = scales
        self.b = buffers
        self._rng = rng
        self.b.pwm_theta[:] = pwm_rng.uniform(0.0, 2.0 * math.pi, size=(5, 2))
        self.b.scalars[K.S_PWM_PHASE] = 0.0
        self.b.counts[:] = 0
        self.b.stuck[:] = 0.0
        self.b.meas[:] = 0.0
        self.b.enc[:] = 0.0
        self.b.faults[:] = 0
        self._noise = np.empty((0, 6))
        self._noise_i = 0
        self.configure(options)

    def configure(self, options: SimOptions) -> None:
        """(Re)read the options (noise, PWM, A/D resolution, faults); keeps the stream state."""
        self.options = options
        b, sc = self.b, self.b.scalars
        b.sigma[:] = np.sqrt([options.noise_variance_current] + [options.noise_variance_hall] * 4)
        b.pwm_amp[:] = [options.pwm_amplitude_current] + [options.pwm_amplitude_hall] * 4
        if options.anti_alias_filter:
            g = complex(g5_response(options.pwm_frequency))
            sc[K.S_PWM_GAIN], sc[K.S_PWM_SHIFT] = abs(g), math.atan2(g.imag, g.real)
        else:
            sc[K.S_PWM_GAIN], sc[K.S_PWM_SHIFT] = 1.0, 0.0
        sc[K.S_PWM_FREQ] = options.pwm_frequency
        sc[K.S_PWM_JITTER] = options.pwm_frequency_jitter
        sc[K.S_V_FULL] = options.pwm_full_speed
        # one LSB (that of the Hall range) for every channel: the current channel's
        # other range is folded into its gain (A/D volts per ampere x hall range / shunt range)
        q = self.scales
        b.adc_gain[:] = ([q.current_adc_gain * q.hall_adc_full_scale / q.shunt_adc_full_scale]
                         + [q.hall_adc_gain] * 4)
        sc[K.S_ADC_MAX] = float(2 ** (options.adc_bits - 1) - 1)
        sc[K.S_ADC_LSB] = q.hall_adc_full_scale / 2 ** (options.adc_bits - 1)
        sc[K.S_ENC_Q] = q.metres_per_count
        b.iscalars[K.I_FILTER_ON] = 1 if options.anti_alias_filter else 0
        for name in CHANNELS:
            self.set_fault(name, options.faults[name])

    # --- faults -----------------------------------------------------------------
    def set_fault(self, channel: str, mode: str) -> None:
        """Set the fault of ``channel`` (``CHANNELS``) to ``mode`` (``FAULT_MODES``).

        ``stuck`` freezes the channel at its latest sample.
        """
        ch = CHANNELS.index(channel)
        code = FAULT_CODES[mode]
        if code == 1 and self.b.faults[ch] != 1:
            self.b.stuck[ch] = self.b.meas[ch]
        self.b.faults[ch] = code

    # --- per sample -----------------------------------------------------------------
    def reset_encoders(self, ys: float, zs: float) -> None:
        """Encoder counts at reset (absolute: the slider is homed at ys = zs = 0)."""
        q = self.b.scalars[K.S_ENC_Q]
        self.b.counts[0] = math.floor(ys / q)
        self.b.counts[1] = math.floor(zs / q)

    def noise_row(self) -> np.ndarray:
        """Next six standard normal deviates (5 channels, PWM jitter)."""
        if self._noise_i >= len(self._noise):
            self._noise = self._rng.standard_normal((self.BLOCK, 6))
            self._noise_i = 0
        row = self._noise[self._noise_i]
        self._noise_i += 1
        return row
