"""Plant and sensor parameters (Table 2.1, Table 3.3, Tables 6.1-6.3) and the rig's I/O scales.

Parameters are explicit frozen dataclasses, validated on construction; every
field carries its unit. ``config/plant.yaml`` holds the numbers, each with its
source; :func:`load_params` reads it.

Equilibrium current (design decision)
-------------------------------------
The levitation equilibrium (2.31) is ``m g = k (I1 / X)^2``. With the rounded
numbers of Table 2.1 the closed form ``sqrt(m g / k) X`` gives 0.76498 A while
the table prints ``I1 = 0.764 A`` (0.13 % apart, within the 3-digit rounding of
``k`` and ``X0``). The thesis *defines* I1 as the x = 0 current of the fitted
lift-off line (2.40), ``i = sqrt(m g / k) (x + X)``, i.e. exactly the closed
form. The model therefore uses ``I_eq = sqrt(m g / k) X`` everywhere (the
linear gains k_x, k_i, k_v, E1, the Hall linearisation) so that ``x = 0,
i = I_eq, e = R I_eq`` is an *exact* equilibrium of the non-linear model and the
linear model is its exact Jacobian. The table I1 is kept as a cross-check only
(:func:`cross_check`). Both choices reproduce Table 4.1 within 0.5 %.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .validation import (
    ParameterError,
    check_bool,
    check_choice,
    check_finite,
    check_mapping,
    check_nonnegative,
    check_positive,
    check_shape,
    check_unknown_keys,
    require_key,
)

__all__ = [
    "CONFIG_DIR_ENV",
    "HallParams",
    "MechanicsOptions",
    "ModelParams",
    "PlantParams",
    "ReferenceValues",
    "Scales",
    "config_path",
    "cross_check",
    "default_params",
    "default_params_path",
    "equilibrium_current",
    "load_params",
    "load_ros_parameters",
    "load_yaml",
    "params_from_dict",
    "params_to_dict",
]

#: Environment variable naming a directory that holds ``plant.yaml`` etc.
CONFIG_DIR_ENV = "MAGLEV_CONFIG_DIR"


def equilibrium_current(m: float, g: float, k: float, X: float) -> float:
    """Equilibrium coil current of the levitated ball.

    From (2.31), ``m g = k (I / X)^2``, hence ``I = X sqrt(m g / k)`` (A)
    (the x = 0 intercept of the lift-off line (2.40)).

    Parameters
    ----------
    m : ball mass (kg); g : gravity (m/s^2); k : magnetic force constant
    (N m^2/A^2); X : total equivalent gap X0 + X1 (m).
    """
    return X * math.sqrt(m * g / k)


# ----------------------------------------------------------------------------
# plant


_PLANT_FIELDS: dict[str, tuple[str, str]] = {
    # name: (unit, rule) rule in {"pos", "nonneg"}
    "m": ("kg", "pos"),
    "g": ("m/s^2", "pos"),
    "R": ("ohm", "pos"),
    "X1": ("m", "pos"),
    "I1": ("A", "pos"),
    "k": ("N m^2/A^2", "pos"),
    "X0": ("m", "nonneg"),
    "Q": ("H m", "pos"),
    "L0": ("H", "nonneg"),
    "k_y": ("N/m", "pos"),
    "c_y": ("N s/m", "nonneg"),
    "k_z": ("N/m", "pos"),
    "c_z": ("N s/m", "nonneg"),
    "T": ("s", "pos"),
}


def _check_fields(obj: Any, prefix: str, spec: Mapping[str, tuple[str, str]]) -> None:
    for name, (unit, rule) in spec.items():
        raw = getattr(obj, name)
        check = check_positive if rule == "pos" else check_nonnegative
        object.__setattr__(obj, name, check(f"{prefix}.{name}", raw, unit))


@dataclass(frozen=True)
class PlantParams:
    """Electromagnet, ball and slider parameters (Table 2.1).

    All fields are the identified values of Table 2.1; everything else is
    derived (properties). ``I1`` is the printed table value, used only as a
    cross-check: the model uses :attr:`I_eq` (see the module docstring).
    """

    m: float  #: ball mass (kg)
    g: float  #: gravitational acceleration (m/s^2)
    R: float  #: coil resistance (ohm)
    X1: float  #: nominal gap between pole face and ball (m)
    I1: float  #: table value of the steady current (A), cross-check only
    k: float  #: magnetic force constant, f = k (i/(X+x))^2 (N m^2/A^2), (2.18)
    X0: float  #: gap constant of the iron path (m), (2.18)-(2.20)
    Q: float  #: inductance constant, L = Q/(X+x) + L0 (H m), (2.19)
    L0: float  #: leakage inductance (H), (2.19)
    k_y: float  #: horizontal restoring stiffness in y (N/m), (2.15)
    c_y: float  #: horizontal damping in y (N s/m), (2.15)
    k_z: float  #: horizontal restoring stiffness in z (N/m), (2.16)
    c_z: float  #: horizontal damping in z (N s/m), (2.16)
    T: float  #: slider velocity-loop time constant (s), (2.23)

    def __post_init__(self) -> None:
        _check_fields(self, "plant", _PLANT_FIELDS)

    # --- derived, equations of Chapter 2 --------------------------------------
    @property
    def X(self) -> float:
        """Total equivalent gap ``X = X0 + X1`` (m), below (2.22)."""
        return self.X0 + self.X1

    @property
    def L1(self) -> float:
        """Steady inductance ``L1 = L(0) = Q / X + L0`` (H), (2.19) at x = 0."""
        return self.Q / self.X + self.L0

    @property
    def I_eq(self) -> float:
        """Equilibrium current ``X sqrt(m g / k)`` (A), (2.31); used by the model."""
        return equilibrium_current(self.m, self.g, self.k, self.X)

    @property
    def E1(self) -> float:
        """Equilibrium coil voltage ``E1 = R I_eq`` (V), (2.32)."""
        return self.R * self.I_eq

    @property
    def k_x(self) -> float:
        """Position stiffness ``k_x = 2 k I^2 / X^3`` (N/m), (2.33)."""
        return 2.0 * self.k * self.I_eq**2 / self.X**3

    @property
    def k_i(self) -> float:
        """Current gain ``k_i = -2 k I / X^2`` (N/A), (2.33); negative: x is down."""
        return -2.0 * self.k * self.I_eq / self.X**2

    @property
    def k_v(self) -> float:
        """Motional EMF coefficient ``k_v = Q I / X^2`` (N s/m = V s/m), (2.34)."""
        return self.Q * self.I_eq / self.X**2

    @property
    def w_n(self) -> float:
        """Horizontal natural angular frequency ``sqrt(k_y / m)`` (rad/s), Sec. 5.1."""
        return math.sqrt(self.k_y / self.m)

    @property
    def w_n_z(self) -> float:
        """Natural angular frequency in z ``sqrt(k_z / m)`` (rad/s)."""
        return math.sqrt(self.k_z / self.m)

    @property
    def natural_period(self) -> float:
        """Horizontal natural period ``Ty = 2 pi / w_n`` (s), (5.21)."""
        return 2.0 * math.pi / self.w_n

    @property
    def zeta(self) -> float:
        """Horizontal damping ratio ``c_y / (2 sqrt(m k_y))`` (-)."""
        return self.c_y / (2.0 * math.sqrt(self.m * self.k_y))

    @property
    def zeta_z(self) -> float:
        """Damping ratio in z ``c_z / (2 sqrt(m k_z))`` (-)."""
        return self.c_z / (2.0 * math.sqrt(self.m * self.k_z))

    def inductance(self, x: Any) -> Any:
        """Coil inductance ``L(x) = Q / (X + x) + L0`` (H), (2.19); x in m."""
        return self.Q / (self.X + x) + self.L0


# ----------------------------------------------------------------------------
# Hall sensors


_HALL_SCALARS: dict[str, tuple[str, str]] = {
    "a": ("V/A", "pos"),
    "b": ("V", "nonneg"),
    "p": ("m", "pos"),
    "q": ("1/m", "pos"),
    "r": ("1/m", "pos"),
    "s": ("-", "nonneg"),
    "spacing": ("m", "pos"),
}


def _tuple_of(name: str, value: Any, shape: tuple[int, ...], unit: str) -> tuple:
    array = check_shape(name, value, shape, unit)
    return tuple(map(tuple, array.tolist())) if array.ndim == 2 else tuple(array.tolist())


@dataclass(frozen=True)
class HallParams:
    """Hall sensor model parameters (Table 3.3, Tables 6.1-6.3).

    Units are those that make (3.16) dimensionally consistent with its bracket
    dimensionless (``p/X1 + s ~ 1``): ``a`` V/A, ``b`` V, ``p`` m, ``q, r``
    1/m, ``s`` -. (Table 3.3 prints [V/Am], [V/m], [m^2], [-], [m], which do not
    balance (3.16); the numbers are the same.)

    ``per_sensor_k[j][n]`` is Table 6.1's ``k_{j+1, n+1}`` as printed: row j =
    coefficient of (dx, dy, dz, di), column n = sensor h1..h4 (V/m, V/m, V/m,
    V/A). ``per_sensor_yz_sign`` converts its y/z coefficients to the Chapter 3
    frame: every printed y and z coefficient of Table 6.1 has the sign
    opposite to (3.16)/(3.23) for all four sensors (a 180 degree turn of the
    horizontal axes between the chapters), so -1 (default) expresses Table 6.1
    in this model's frame and +1 uses it as printed.
    """

    a: float  #: current slope of the Hall gain (V/A), (3.16)
    b: float  #: Hall gain offset (V), (3.16)
    p: float  #: gap coefficient (m), (3.16)
    q: float  #: y sensitivity (1/m), (3.16)
    r: float  #: z sensitivity (1/m), (3.16), q = r in Table 3.3
    s: float  #: bracket offset (-), (3.16)
    H1: tuple[float, float, float, float]  #: steady voltages H11..H14 (V), Table 3.3
    spacing: float  #: distance between adjacent Hall elements (m), Sec. 1/SPEC
    per_sensor_k: tuple[tuple[float, ...], ...]  #: Table 6.1, 4x4, see class doc
    per_sensor_H_table_6_2: tuple[float, float, float, float]  #: (V), Table 6.2
    per_sensor_H_table_6_3: tuple[float, float, float, float]  #: (V), Table 6.3
    per_sensor_yz_sign: float = -1.0  #: -1 or +1, see class doc

    def __post_init__(self) -> None:
        _check_fields(self, "hall", _HALL_SCALARS)
        object.__setattr__(self, "H1", _tuple_of("hall.H1", self.H1, (4,), "V"))
        object.__setattr__(
            self, "per_sensor_k", _tuple_of("hall.per_sensor.k", self.per_sensor_k, (4, 4), "")
        )
        object.__setattr__(
            self,
            "per_sensor_H_table_6_2",
            _tuple_of("hall.per_sensor.H_table_6_2", self.per_sensor_H_table_6_2, (4,), "V"),
        )
        object.__setattr__(
            self,
            "per_sensor_H_table_6_3",
            _tuple_of("hall.per_sensor.H_table_6_3", self.per_sensor_H_table_6_3, (4,), "V"),
        )
        sign = check_finite("hall.per_sensor.yz_sign", self.per_sensor_yz_sign)
        if sign not in (-1.0, 1.0):
            raise ParameterError(
                f"hall.per_sensor.yz_sign = {self.per_sensor_yz_sign!r}: expected -1 or 1"
            )
        object.__setattr__(self, "per_sensor_yz_sign", sign)

    @property
    def per_sensor_k_array(self) -> np.ndarray:
        """Table 6.1 as printed, shape (4 coefficients, 4 sensors)."""
        return np.array(self.per_sensor_k, dtype=float)


# ----------------------------------------------------------------------------
# mechanics options (assumptions beyond the source, all off by default)


@dataclass(frozen=True)
class MechanicsOptions:
    """Switches for model extras that the thesis describes only qualitatively.

    All extras vanish to first order at the equilibrium, so the Jacobian of the
    non-linear model equals A_p (2.39) whatever is switched on; with the
    defaults the model is exactly (2.14)-(2.23). See :mod:`maglev_model.dynamics`.
    """

    #: "linear": F_y = -k_y y (2.15). "saturating": the restoring force of the
    #: field gradient falls off beyond a few mm (Sec. 2.5, "non-linear beyond
    #: +-3 mm"): F_y = -k_y y exp(-q / (2 W)), q = k_y y^2 + k_z z^2,
    #: W = (k_y + k_z)/2 * saturation_length^2 (assumption).
    horizontal_model: str = "linear"
    #: length w of the saturating shape (m); peak force k_y w e^-1/2 at |y| = w.
    saturation_length: float = 10.0e-3
    #: geometric vertical/horizontal coupling: the horizontal potential scales
    #: with the magnetic co-energy, i.e. with (i/I_eq)^2 X/(X+x); the vertical
    #: pull loses the matching term (assumption, 1.6 % of m g at 3 mm offset).
    magnetic_coupling: bool = False

    def __post_init__(self) -> None:
        check_choice("mechanics.horizontal_model", self.horizontal_model, ("linear", "saturating"))
        object.__setattr__(
            self,
            "saturation_length",
            check_positive("mechanics.saturation_length", self.saturation_length, "m"),
        )
        object.__setattr__(
            self, "magnetic_coupling", check_bool("mechanics.magnetic_coupling", self.magnetic_coupling)
        )


# ----------------------------------------------------------------------------
# printed values kept for cross-checks only


@dataclass(frozen=True)
class ReferenceValues:
    """Values the source prints but the model derives (cross-check only)."""

    L1: float | None = None  #: Table 2.1 steady inductance (H)
    k_x: float | None = None  #: Table 2.1 (N/m)
    k_i: float | None = None  #: Table 2.1 (N/A)
    k_v: float | None = None  #: Table 2.1 (N s/m)
    hall_k: tuple[float, ...] | None = None  #: Table 3.3 k1..k4 as printed

    def __post_init__(self) -> None:
        for name in ("L1", "k_x", "k_i", "k_v"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, check_finite(f"reference.{name}", value))
        if self.hall_k is not None:
            object.__setattr__(
                self, "hall_k", _tuple_of("reference.hall_k", self.hall_k, (4,), "")
            )


# ----------------------------------------------------------------------------
# the rig's I/O scales: what a code or a count of the board means in SI

_SCALE_FIELDS: dict[str, str] = {
    # name: unit
    "shunt_adc_full_scale": "V",
    "hall_adc_full_scale": "V",
    "dac_full_scale": "V",
    "shunt_resistance": "ohm",
    "shunt_amp_gain": "V/V",
    "hall_adc_gain": "V/V",
    "coil_amp_gain": "V/V",
    "encoder_cpr": "1/rev",
    "screw_lead": "m/rev",
    "speed_rpm_per_volt": "rpm/V",
}


@dataclass(frozen=True)
class Scales:
    """The rig's converters, amplifiers and encoders (``plant.yaml`` ``scales``; SPEC 1, 10; (2.1), (2.2)).

    One description of the signal chain for everything that turns the rig's
    codes and counts into SI or back: the simulator's A/D and encoder models
    (``maglev_sim.sensors``), the board emulator and the driver
    (``maglev_driver.conversions``). ADC and DAC codes are signed 16-bit;
    code ``c`` means ``c * full_scale / 32768`` volts. All values > 0.
    """

    shunt_adc_full_scale: float  #: V at the current ADC input for |code| = 32768
    hall_adc_full_scale: float  #: V at a Hall ADC input for |code| = 32768
    dac_full_scale: float  #: V at the DAC output for |code| = 32768
    shunt_resistance: float  #: coil current shunt (ohm)
    shunt_amp_gain: float  #: shunt differential amplifier gain (V/V)
    hall_adc_gain: float  #: ADC volts per volt of h; h of (3.16) is the amplified board value (V/V)
    coil_amp_gain: float  #: coil volts per DAC volt, drive circuit (V/V)
    encoder_cpr: float  #: encoder counts per screw revolution (1/rev), (2.1)
    screw_lead: float  #: ball-screw lead (m/rev), (2.1)
    speed_rpm_per_volt: float  #: servo drive speed input gain (rpm/V), (2.2)

    def __post_init__(self) -> None:
        for name, unit in _SCALE_FIELDS.items():
            object.__setattr__(self, name, check_positive(f"scales.{name}", getattr(self, name), unit))

    @property
    def current_adc_gain(self) -> float:
        """ADC volts per ampere of coil current, ``shunt_resistance * shunt_amp_gain`` (V/A)."""
        return self.shunt_resistance * self.shunt_amp_gain

    @property
    def metres_per_count(self) -> float:
        """Slider travel per encoder count, ``screw_lead / encoder_cpr`` (m), (2.1)."""
        return self.screw_lead / self.encoder_cpr

    @property
    def volts_per_speed(self) -> float:
        """Speed command voltage per m/s, (2.2): ``60 / (rpm_per_volt * lead)`` (V s/m)."""
        return 60.0 / (self.speed_rpm_per_volt * self.screw_lead)


@dataclass(frozen=True)
class ModelParams:
    """Everything the plant model needs: plant, Hall sensors, the rig's I/O scales, mechanics options."""

    plant: PlantParams
    hall: HallParams
    scales: Scales
    mechanics: MechanicsOptions = field(default_factory=MechanicsOptions)
    reference: ReferenceValues = field(default_factory=ReferenceValues)


def cross_check(params: ModelParams) -> list[tuple[str, float, float, float]]:
    """Compare derived values with the printed ones.

    Returns ``[(name, printed, derived, relative_difference), ...]`` for I1
    (Table 2.1 vs (2.31)) and every :class:`ReferenceValues` entry present.
    """
    from .hall import hall_gains  # local: hall imports params

    p = params.plant
    rows = [("I1", p.I1, p.I_eq)]
    ref = params.reference
    for name in ("L1", "k_x", "k_i", "k_v"):
        printed = getattr(ref, name)
        if printed is not None:
            rows.append((name, printed, getattr(p, name)))
    if ref.hall_k is not None:
        gains = hall_gains(params)
        for n, (printed, derived) in enumerate(zip(ref.hall_k, gains), start=1):
            rows.append((f"hall.k{n}", printed, derived))
    return [(n, a, b, abs(b - a) / abs(a) if a else math.inf) for n, a, b in rows]


# ----------------------------------------------------------------------------
# dictionaries and files


_TOP_KEYS = ("plant", "hall", "scales", "mechanics", "reference")
_HALL_KEYS = ("a", "b", "p", "q", "r", "s", "H1", "spacing", "per_sensor")
_PER_SENSOR_KEYS = ("k", "k_after_10min", "H_table_6_2", "H_table_6_3", "yz_sign")


def _section(d: Mapping[str, Any], key: str, prefix: str = "") -> Mapping[str, Any]:
    name = f"{prefix}.{key}" if prefix else key
    return check_mapping(name, require_key(d, key, prefix))


def params_from_dict(d: Mapping[str, Any]) -> ModelParams:
    """Build :class:`ModelParams` from the parsed ``plant.yaml`` mapping.

    Sections ``plant``, ``hall`` and ``scales`` are required, ``mechanics`` and
    ``reference`` optional. Unknown keys, missing keys, wrong types and
    non-physical values raise :class:`ParameterError` naming the key.
    """
    check_mapping("plant_file", d)
    check_unknown_keys(d, _TOP_KEYS)

    plant_d = _section(d, "plant")
    check_unknown_keys(plant_d, tuple(_PLANT_FIELDS), "plant")
    plant = PlantParams(**{k: require_key(plant_d, k, "plant", u) for k, (u, _) in _PLANT_FIELDS.items()})

    hall_d = _section(d, "hall")
    check_unknown_keys(hall_d, _HALL_KEYS, "hall")
    per = _section(hall_d, "per_sensor", "hall")
    check_unknown_keys(per, _PER_SENSOR_KEYS, "hall.per_sensor")
    if "k_after_10min" in per:  # Table 6.1 values in parentheses, informative only
        check_shape("hall.per_sensor.k_after_10min", per["k_after_10min"], (4, 4))
    hall = HallParams(
        **{k: require_key(hall_d, k, "hall", u) for k, (u, _) in _HALL_SCALARS.items()},
        H1=require_key(hall_d, "H1", "hall", "V"),
        per_sensor_k=require_key(per, "k", "hall.per_sensor"),
        per_sensor_H_table_6_2=require_key(per, "H_table_6_2", "hall.per_sensor", "V"),
        per_sensor_H_table_6_3=require_key(per, "H_table_6_3", "hall.per_sensor", "V"),
        per_sensor_yz_sign=per.get("yz_sign", -1.0),
    )

    scales_d = _section(d, "scales")
    check_unknown_keys(scales_d, tuple(_SCALE_FIELDS), "scales")
    scales = Scales(**{k: require_key(scales_d, k, "scales", u) for k, u in _SCALE_FIELDS.items()})

    mech_d = check_mapping("mechanics", d.get("mechanics", {}) or {})
    check_unknown_keys(mech_d, tuple(f.name for f in fields(MechanicsOptions)), "mechanics")
    mechanics = MechanicsOptions(**mech_d)

    ref_d = check_mapping("reference", d.get("reference", {}) or {})
    check_unknown_keys(ref_d, tuple(f.name for f in fields(ReferenceValues)), "reference")
    reference = ReferenceValues(**ref_d)
    return ModelParams(plant=plant, hall=hall, scales=scales, mechanics=mechanics, reference=reference)


def params_to_dict(params: ModelParams) -> dict[str, Any]:
    """Inverse of :func:`params_from_dict` (plain Python types, YAML-ready)."""
    p, h, sc, mech, ref = params.plant, params.hall, params.scales, params.mechanics, params.reference
    out: dict[str, Any] = {
        "plant": {name: getattr(p, name) for name in _PLANT_FIELDS},
        "hall": {
            **{name: getattr(h, name) for name in _HALL_SCALARS},
            "H1": list(h.H1),
            "per_sensor": {
                "k": [list(row) for row in h.per_sensor_k],
                "H_table_6_2": list(h.per_sensor_H_table_6_2),
                "H_table_6_3": list(h.per_sensor_H_table_6_3),
                "yz_sign": h.per_sensor_yz_sign,
            },
        },
        "scales": {name: getattr(sc, name) for name in _SCALE_FIELDS},
        "mechanics": {
            "horizontal_model": mech.horizontal_model,
            "saturation_length": mech.saturation_length,
            "magnetic_coupling": mech.magnetic_coupling,
        },
    }
    ref_out = {f.name: getattr(ref, f.name) for f in fields(ReferenceValues) if getattr(ref, f.name) is not None}
    if "hall_k" in ref_out:
        ref_out["hall_k"] = list(ref_out["hall_k"])
    if ref_out:
        out["reference"] = ref_out
    return out


def load_yaml(path: str | os.PathLike[str], name: str = "plant_file") -> Any:
    """Parse a YAML file; a missing/unreadable/invalid file is a ParameterError."""
    import yaml

    file = Path(path)
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(
            f"{name} = {str(file)!r}: expected a readable file ({exc.strerror or exc})"
        ) from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f"{name} = {str(file)!r}: expected valid YAML ({exc})") from exc


def load_ros_parameters(path: str | os.PathLike[str], name: str = "params_file") -> dict[str, Any]:
    """Read a ``/**: ros__parameters:`` file into a flat ``{"a.b": value}`` dict.

    The first node entry (``/**`` or a node name) that has ``ros__parameters``
    is used; nested mappings are flattened with dots, as ROS 2 names them.
    """
    data = check_mapping(name, load_yaml(path, name))
    for node, entry in data.items():
        if isinstance(entry, Mapping) and "ros__parameters" in entry:
            section = check_mapping(f"{name}[{node}].ros__parameters", entry["ros__parameters"])
            break
    else:
        raise ParameterError(
            f"{name} = {str(path)!r}: expected a '/**: ros__parameters:' section"
        )
    return flatten_parameters(section)


def flatten_parameters(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested mapping as ROS 2 names its parameters: ``{"a": {"b": 1}}`` -> ``{"a.b": 1}``.

    Parameters
    ----------
    mapping
        Nested mappings (a ``ros__parameters`` section).
    prefix
        Prepended to every name, with a dot.

    Returns
    -------
    dict
        Dotted name -> leaf value.
    """
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            flat.update(flatten_parameters(value, full))
        else:
            flat[full] = value
    return flat


def load_params(path: str | os.PathLike[str] | None = None) -> ModelParams:
    """Load and validate ``plant.yaml`` (``None`` or "" = :func:`default_params_path`)."""
    if path is None or str(path) == "":
        path = default_params_path()
    return params_from_dict(load_yaml(path, "plant_file"))


def _repo_config_dir() -> Path | None:
    for parent in Path(__file__).resolve().parents:
        candidate = parent / "config" / "plant.yaml"
        if candidate.is_file() and (parent / "src").is_dir():
            return parent / "config"
    return None


def config_path(filename: str, package: str = "maglev_model") -> Path:
    """Locate a configuration file.

    Search order: ``$MAGLEV_CONFIG_DIR/<filename>`` (explicit override), the
    installed ``share/<package>/config/<filename>`` (via ``ament_index_python``
    if importable), then ``share/maglev_bringup/config/<filename>``, then the
    repository's ``config/<filename>`` found upwards from this file.

    Raises
    ------
    ParameterError
        If no candidate exists.
    """
    tried: list[str] = []
    env_dir = os.environ.get(CONFIG_DIR_ENV, "")
    if env_dir:
        candidate = Path(env_dir) / filename
        tried.append(str(candidate))
        if candidate.is_file():
            return candidate
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:
        pass
    else:
        for pkg in dict.fromkeys((package, "maglev_bringup")):
            try:
                candidate = Path(get_package_share_directory(pkg)) / "config" / filename
            except (LookupError, OSError, ValueError):  # not installed / no AMENT_PREFIX_PATH
                continue
            tried.append(str(candidate))
            if candidate.is_file():
                return candidate
    repo = _repo_config_dir()
    if repo is not None:
        candidate = repo / filename
        tried.append(str(candidate))
        if candidate.is_file():
            return candidate
    raise ParameterError(
        f"config file {filename!r} = <missing>: expected one of {tried or ['(no search path)']}"
        f" (set {CONFIG_DIR_ENV})"
    )


def default_params_path() -> Path:
    """Path of the default ``plant.yaml`` (see :func:`config_path`)."""
    return config_path("plant.yaml", "maglev_model")


def default_params() -> ModelParams:
    """:func:`load_params` of :func:`default_params_path`."""
    return load_params(default_params_path())
