"""Counts and codes <-> SI for the rig's I/O board (pure; SPEC §10).

Signal chain (docs/board_protocol.md §4):

- coil current: shunt 0.1 ohm -> x10 differential amplifier -> ADC, so
  ``i = V_adc / (gain_shunt * R_shunt)``;
- Hall voltages: element -> x10 amplifier -> ADC.  The Hall voltages h of the
  model (3.16) and Table 3.3 (~1.25 V) are the amplified board values (x10 of
  1.25 V would exceed the +-10 V A/D), so ``h = V_adc / hall_adc_gain`` with
  ``hall_adc_gain = 1`` (the same reading as the simulator's A/D model);
- slider: 2048 pulse/rev encoder on a 6 mm lead ball screw, so
  ``ys = lead/cpr * counts`` and (2.1) ``ys_dot = lead/(cpr*Ts) * dcounts``;
- slider speed input (2.2): ``V = 60/(rpm_per_volt * lead) * u`` (0.225 m/s -> 4.5 V);
- coil: DAC -> power amplifier of gain ``coil_amp_gain`` -> coil.

ADC and DAC codes are signed 16-bit; code ``c`` means ``c * full_scale / 32768`` volts.
The scale factors are :class:`maglev_model.params.Scales`, the ``scales``
section of ``plant.yaml`` (one place for the driver, the board emulator and
the simulator).
Calibration (per channel ``value = gain * raw + offset``) is applied after
the nominal conversion.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence, Tuple

from maglev_model.params import Scales  # the rig's scales, read from plant.yaml ``scales``

CODE_SPAN = 32768  # 2**15: codes are int16
CODE_MIN, CODE_MAX = -32768, 32767


@dataclass(frozen=True)
class Calibration:
    """Per-channel linear correction ``value = gain * nominal + offset``."""

    current_gain: float = 1.0
    current_offset: float = 0.0                                   # A
    hall_gain: Tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    hall_offset: Tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)         # V
    slider_position_offset: Tuple[float, ...] = (0.0, 0.0)        # m, position at 0 counts


# --- ADC / DAC --------------------------------------------------------------

def code_to_volts(code: int, full_scale: float) -> float:
    """ADC or DAC code -> volts at the converter."""
    return code * full_scale / CODE_SPAN


def volts_to_code(volts: float, full_scale: float) -> Tuple[int, bool]:
    """Volts -> nearest code, clamped to int16; returns (code, clamped).

    A non-finite input gives code 0 and clamped = True.
    """
    if not math.isfinite(volts):
        return 0, True
    x = round(volts / full_scale * CODE_SPAN)
    if x < CODE_MIN:
        return CODE_MIN, True
    if x > CODE_MAX:
        return CODE_MAX, True
    return int(x), False


def adc_saturated(code: int) -> bool:
    return code <= CODE_MIN or code >= CODE_MAX


# --- sensors ----------------------------------------------------------------

def current_from_code(code: int, s: Scales, cal: Calibration = Calibration()) -> float:
    """Shunt ADC code -> coil current [A]: i = V_adc / (gain * R_shunt)."""
    i = code_to_volts(code, s.shunt_adc_full_scale) / (s.shunt_amp_gain * s.shunt_resistance)
    return cal.current_gain * i + cal.current_offset


def current_to_code(current: float, s: Scales) -> Tuple[int, bool]:
    """Coil current [A] -> shunt ADC code (the board's side)."""
    return volts_to_code(current * s.shunt_resistance * s.shunt_amp_gain, s.shunt_adc_full_scale)


def hall_from_code(code: int, channel: int, s: Scales, cal: Calibration = Calibration()) -> float:
    """Hall ADC code -> Hall voltage h [V] (model units): h = V_adc / hall_adc_gain."""
    h = code_to_volts(code, s.hall_adc_full_scale) / s.hall_adc_gain
    return cal.hall_gain[channel] * h + cal.hall_offset[channel]


def hall_to_code(hall: float, s: Scales) -> Tuple[int, bool]:
    """Hall voltage h [V] -> ADC code (the board's side)."""
    return volts_to_code(hall * s.hall_adc_gain, s.hall_adc_full_scale)


def count_delta(new: int, old: int) -> int:
    """Difference of two cumulative int32 encoder counts, across wrap-around."""
    return ((new - old + (1 << 31)) % (1 << 32)) - (1 << 31)


def slider_position(counts: int, axis: int, s: Scales, cal: Calibration = Calibration()) -> float:
    """Cumulative encoder counts -> slider position [m]."""
    return counts * s.metres_per_count + cal.slider_position_offset[axis]


def slider_position_to_counts(position: float, s: Scales) -> int:
    """Slider position [m] -> cumulative counts, wrapped into int32 (the board's side)."""
    c = int(round(position / s.metres_per_count))
    return ((c + (1 << 31)) % (1 << 32)) - (1 << 31)


def slider_speed(dcounts: float, dt: float, s: Scales) -> float:
    """(2.1): ys_dot [m/s] = lead / (cpr * Ts) * (counts per sample)."""
    return s.screw_lead / (s.encoder_cpr * dt) * dcounts


# --- actuators --------------------------------------------------------------

def speed_command_voltage(speed: float, s: Scales) -> float:
    """(2.2): V [V] = 60 / (rpm_per_volt * lead) * u [m/s]."""
    return s.volts_per_speed * speed


def speed_from_command_voltage(volts: float, s: Scales) -> float:
    return volts / s.volts_per_speed


def speed_to_code(speed: float, s: Scales) -> Tuple[int, bool]:
    return volts_to_code(speed_command_voltage(speed, s), s.dac_full_scale)


def speed_from_code(code: int, s: Scales) -> float:
    return speed_from_command_voltage(code_to_volts(code, s.dac_full_scale), s)


def coil_voltage_to_code(voltage: float, s: Scales) -> Tuple[int, bool]:
    return volts_to_code(voltage / s.coil_amp_gain, s.dac_full_scale)


def coil_voltage_from_code(code: int, s: Scales) -> float:
    return code_to_volts(code, s.dac_full_scale) * s.coil_amp_gain


def clamp(value: float, low: float, high: float) -> Tuple[float, bool]:
    """Clamp ``value`` to [low, high]; returns (value, clamped)."""
    if value < low:
        return low, True
    if value > high:
        return high, True
    return value, False


def sequence_of(values: Sequence[float], n: int, name: str) -> Tuple[float, ...]:
    values = tuple(float(v) for v in values)
    if len(values) != n:
        raise ValueError(f"{name} = {list(values)}: expected {n} values")
    return values
