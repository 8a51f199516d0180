"""Simulator options: sensors, actuators and mechanics of the rig (pure, no ROS).

:class:`SimOptions` is the one description of every simulator setting: its
default, unit, range and meaning live in the field metadata, from which the
``sim`` node declares its ROS parameters (``config/sim.yaml`` mirrors the
defaults; a test keeps the two in sync).

Defaults are the source's numbers where it gives them (SPEC section numbers,
thesis equation numbers in brackets) and stated **assumptions** where it does
not (marked "assumption" in the descriptions and in ``config/sim.yaml``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from maglev_model.param_spec import ParamSpec
from maglev_model.params import MechanicsOptions
from maglev_model.validation import ParameterError, check_mapping, check_unknown_keys

__all__ = [
    "CHANNELS",
    "FAULT_MODES",
    "HALL_MODELS",
    "THERMAL_DRIVES",
    "AMPLIFIER_MODES",
    "SimOptions",
    "option_fields",
    "option_spec",
    "options_from_dict",
    "options_to_dict",
]

#: Analog channels of the board, in the order of the internal arrays.
CHANNELS = ("current", "h1", "h2", "h3", "h4")
#: Sensor fault modes (see :mod:`maglev_sim.sensors`).
FAULT_MODES = ("none", "stuck", "saturated", "open")
#: Hall models of the simulated rig (truth side).
HALL_MODELS = ("nonlinear", "per_sensor")
#: What heats the coil and the Hall elements (thermal drift).
THERMAL_DRIVES = ("power", "time")
#: Power stage: voltage amplifier (the rig) or ideal current source (tests).
AMPLIFIER_MODES = ("voltage", "current")
#: Sources of the steady Hall voltages of the per-sensor model (6.1).
_STEADY_SOURCES = ("model", "table_3_3", "table_6_2", "table_6_3")


def _opt(default, description, unit="", low=None, high=None, choices=None, size=None,
         factory=False):
    """A dataclass field whose metadata describes one option (and one ROS parameter)."""
    meta = {"description": description, "unit": unit, "low": low, "high": high,
            "choices": choices, "size": size}
    if factory:
        return field(default_factory=lambda: tuple(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class SimOptions:
    """Every setting of the simulated rig (SI units).

    Construct with keywords or :func:`options_from_dict`; values are validated
    on construction (``ParameterError`` naming the option). Use
    :meth:`replace` for a modified copy.
    """

    # --- integration ----------------------------------------------------------
    internal_step: float = _opt(
        1.0e-4, "internal integration step of the fixed-step RK4 (the thesis' Ts); the control "
        "period is split into round(dt/internal_step) equal substeps", "s", 1.0e-6, 1.0e-3)
    use_numba: bool = _opt(
        True, "integrate with the compiled (numba) kernel; false runs the same algorithm in plain "
        "Python on maglev_model's own derivative and Hall functions (slow, for checking)")

    # --- mechanics beyond the linear model ------------------------------------
    support_x: float = _opt(
        1.5e-3, "landing support position below the nominal levitation point (x positive down; "
        "gap = X1 + support_x); the ball starts resting on it", "m", 0.0, 20.0e-3)
    support_restitution: float = _opt(
        0.0, "coefficient of restitution of a landing on the support (0 = the ball stays; "
        "assumption)", "", 0.0, 0.95)
    horizontal_model: str = _opt(
        "saturating", "horizontal restoring force, maglev_model.MechanicsOptions: 'linear' (2.15) "
        "or 'saturating' (linear within +-3 mm, softening beyond; assumption)",
        choices=("linear", "saturating"))
    saturation_length: float = _opt(
        10.0e-3, "length scale of the saturating restoring force (MechanicsOptions; 4.4 % softer "
        "at 3 mm; assumption)", "m", 1.0e-3, 1.0)
    magnetic_coupling: bool = _opt(
        False, "geometric vertical/horizontal coupling (MechanicsOptions; the horizontal stiffness "
        "scales with the pull; assumption). Off by default: its size is not in the source, and "
        "with it the LQG run without vibration control (Fig. 4.9) loses the ball after the "
        "second impulse (2:1 parametric pumping of the swing), which the rig did not (Fig. 4.11)")

    # --- actuators --------------------------------------------------------------
    amplifier_mode: str = _opt(
        "voltage", "power stage: 'voltage' applies the coil voltage (the rig, (2.22)); 'current' "
        "is an ideal current source holding i = coil_voltage / R (analysis and tests)",
        choices=AMPLIFIER_MODES)
    coil_voltage_limits: tuple = _opt(
        [-15.0, 15.0], "amplifier output range [min, max] (assumption: +-15 V linear stage)", "V",
        -100.0, 100.0, size=2, factory=True)
    current_limit: float = _opt(
        2.0, "amplifier current limit |i| (assumption)", "A", 0.01, 20.0)
    slider_speed_limit: float = _opt(
        0.5, "slider speed limit |ys_dot|, |zs_dot| (assumption: SGMJV servo, 6 mm lead)", "m/s",
        1.0e-3, 5.0)
    slider_accel_limit: float = _opt(
        10.0, "slider acceleration limit (assumption)", "m/s^2", 0.01, 1000.0)
    slider_travel_y: tuple = _opt(
        [-0.3, 0.3], "travel of the y slider [min, max] (hard stops; assumption)", "m", -5.0, 5.0,
        size=2, factory=True)
    slider_travel_z: tuple = _opt(
        [-0.3, 0.3], "travel of the z slider [min, max] (hard stops; assumption)", "m", -5.0, 5.0,
        size=2, factory=True)

    # --- sensors: Hall model and noise -------------------------------------------
    hall_model: str = _opt(
        "nonlinear", "Hall model of the simulated sensors: 'nonlinear' (3.16) or 'per_sensor' "
        "(6.1, Table 6.1)", choices=HALL_MODELS)
    hall_steady_source: str = _opt(
        "table_6_3", "steady voltages H11..H14 of the per-sensor model (6.1)",
        choices=_STEADY_SOURCES)
    noise_variance_current: float = _opt(
        5.0e-6, "white measurement noise variance of the current sample (R_k of (4.5))", "A^2",
        0.0, 1.0)
    noise_variance_hall: float = _opt(
        5.0e-6, "white measurement noise variance of each Hall sample (R_k of (4.5))", "V^2",
        0.0, 1.0)

    # --- sensors: thermal drift (SPEC section 9: shape given, size not) ---------------
    thermal_drive: str = _opt(
        "power", "what drives the first-order thermal states: 'power' (coil loss i^2 R relative to "
        "the levitation loss I_eq^2 R) or 'time' (heating from t = 0 as in Fig. 6.1)",
        choices=THERMAL_DRIVES)
    thermal_initial: float = _opt(
        0.0, "thermal state at reset (0 cold, 1 settled at the levitation loss)", "", 0.0, 2.0)
    hall_drift: tuple = _opt(
        [-4.0e-3, -3.0e-3, -5.0e-3, -4.0e-3], "settled thermal drift of h1..h4 at the levitation "
        "loss (assumption: ~20 K at the pole face, datasheet ~10 mV per 50 K)", "V", -0.5, 0.5,
        size=4, factory=True)
    hall_drift_tau: float = _opt(
        900.0, "time constant of the Hall drift (assumption: fast for 10-20 min, settled by "
        "60 min, Figs. 6.1/6.2)", "s", 1.0e-3, 1.0e6)
    resistance_drift: float = _opt(
        0.3, "settled rise of the coil resistance at the levitation loss (assumption: ~17 K copper "
        "rise, +6.6 %)", "ohm", -5.0, 5.0)
    resistance_drift_tau: float = _opt(
        900.0, "time constant of the coil resistance drift (assumption)", "s", 1.0e-3, 1.0e6)

    # --- sensors: slider PWM interference and anti-alias filter -----------------------
    pwm_frequency: float = _opt(
        12.2e3, "carrier frequency of the slider motor drives' PWM interference (assumption; above "
        "Nyquist, it aliases into the samples)", "Hz", 1.0, 1.0e6)
    pwm_frequency_jitter: float = _opt(
        0.0, "rms sample-to-sample jitter of the PWM carrier frequency (0 = pure tone; > 0 spreads "
        "the aliased noise over the band as in Fig. 6.12)", "Hz", 0.0, 1.0e5)
    pwm_amplitude_hall: float = _opt(
        10.0e-3, "PWM interference amplitude on each Hall channel at full slider activity "
        "(assumption)", "V", 0.0, 10.0)
    pwm_amplitude_current: float = _opt(
        5.0e-3, "PWM interference amplitude on the current channel at full slider activity "
        "(assumption)", "A", 0.0, 10.0)
    pwm_full_speed: float = _opt(
        10.0e-3, "slider speed at which the interference of that axis' drive reaches full "
        "amplitude (it scales with |speed| below; zero while the slider stands)", "m/s",
        1.0e-6, 10.0)
    anti_alias_filter: bool = _opt(
        True, "analog 4th-order Butterworth low-pass before the A/D, f_c = 5 kHz, G5 of (6.8), on "
        "the current and Hall channels (on by default: the rig as rebuilt in Sec. 6.3)")

    # --- sensors: A/D resolution. Its range, the amplifier gains and the encoders are
    # the rig's scales (plant.yaml ``scales``, maglev_model.params.Scales): one place for
    # the simulator, the board emulator and the driver.
    adc_bits: int = _opt(16, "A/D converter resolution (DS1104)", "bit", 8, 24)

    # --- sensor faults (fault-injection hooks) -----------------------------------------
    fault_current: str = _opt(
        "none", "fault of the current sensor: none, stuck (holds its last value), saturated "
        "(reads the A/D limit), open (reads ~0)", choices=FAULT_MODES)
    fault_h1: str = _opt("none", "fault of Hall sensor h1 (see fault_current)", choices=FAULT_MODES)
    fault_h2: str = _opt("none", "fault of Hall sensor h2 (see fault_current)", choices=FAULT_MODES)
    fault_h3: str = _opt("none", "fault of Hall sensor h3 (see fault_current)", choices=FAULT_MODES)
    fault_h4: str = _opt("none", "fault of Hall sensor h4 (see fault_current)", choices=FAULT_MODES)

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _check_field(f, getattr(self, f.name)))
        for name in ("coil_voltage_limits", "slider_travel_y", "slider_travel_z"):
            low, high = getattr(self, name)
            if not low < high:
                raise ParameterError(f"{name} = {[low, high]!r}: expected [min, max] with min < max")
        low, high = self.coil_voltage_limits
        if low > 0.0 or high < 0.0:
            raise ParameterError(
                f"coil_voltage_limits = {[low, high]!r}: expected a range containing 0 V (safe output)")
        for name in ("slider_travel_y", "slider_travel_z"):
            low, high = getattr(self, name)
            if low > 0.0 or high < 0.0:
                raise ParameterError(f"{name} = {[low, high]!r}: expected a range containing 0 m")

    # --- helpers -----------------------------------------------------------------
    def replace(self, **changes: Any) -> "SimOptions":
        """A validated copy with ``changes`` (unknown names raise ``ParameterError``)."""
        check_unknown_keys(changes, option_fields())
        return dataclasses.replace(self, **changes)

    @property
    def mechanics(self) -> MechanicsOptions:
        """The model extras as maglev_model's :class:`MechanicsOptions` (validated there)."""
        return MechanicsOptions(horizontal_model=self.horizontal_model,
                                saturation_length=self.saturation_length,
                                magnetic_coupling=self.magnetic_coupling)

    @property
    def faults(self) -> dict[str, str]:
        """Sensor fault mode by channel name (``CHANNELS``)."""
        return {c: getattr(self, "fault_" + c) for c in CHANNELS}


def option_spec(f: dataclasses.Field) -> ParamSpec:
    """The parameter row of the option field ``f``, from its metadata (the sim node declares it)."""
    meta = f.metadata
    default = list(f.default_factory()) if f.default is dataclasses.MISSING else f.default
    return ParamSpec(f.name, default, meta["description"], meta["unit"], meta["low"], meta["high"],
                     meta["choices"], size=meta["size"])


@functools.cache
def _option_specs() -> dict[str, ParamSpec]:
    return {f.name: option_spec(f) for f in fields(SimOptions)}


def _check_field(f: dataclasses.Field, value: Any) -> Any:
    """``value`` of option ``f`` checked by its row (a list becomes a tuple of floats)."""
    result = _option_specs()[f.name].checked(value)
    return tuple(float(v) for v in result) if isinstance(result, list) else result


def option_fields() -> tuple[str, ...]:
    """Names of all options, in declaration order."""
    return tuple(f.name for f in fields(SimOptions))


def options_from_dict(d: Mapping[str, Any] | None, base: SimOptions | None = None,
                      prefix: str = "") -> SimOptions:
    """Validated :class:`SimOptions` from a mapping of option names (e.g. a scenario's ``sim``).

    Unknown keys raise ``ParameterError`` naming them; missing keys keep the
    value of ``base`` (default: the defaults).
    """
    d = {} if d is None else check_mapping(prefix or "sim options", d)
    check_unknown_keys(d, option_fields(), prefix)
    base = SimOptions() if base is None else base
    try:
        return dataclasses.replace(base, **dict(d))
    except ParameterError as exc:
        if prefix:
            raise ParameterError(f"{prefix}.{exc}") from exc
        raise


def options_to_dict(options: SimOptions) -> dict[str, Any]:
    """Plain-Python mapping of every option (YAML-ready; inverse of :func:`options_from_dict`)."""
    out = {}
    for f in fields(options):
        value = getattr(options, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out
