"""Parameters (Table 2.1, Table 3.3, Tables 6.1-6.3), derived constants, validation."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from maglev_model import params as P
from maglev_model.params import (
    ModelParams,
    PlantParams,
    cross_check,
    default_params_path,
    equilibrium_current,
    load_params,
    params_from_dict,
    params_to_dict,
)
from maglev_model.validation import ParameterError, ParameterTypeError

REPO = Path(__file__).resolve().parents[2]
PLANT_YAML = REPO / "config" / "plant.yaml"


@pytest.fixture(scope="module")
def raw():
    return yaml.safe_load(PLANT_YAML.read_text())


@pytest.fixture(scope="module")
def params() -> ModelParams:
    return load_params(PLANT_YAML)


def _with(raw, section, key, value):
    d = params_to_dict(params_from_dict(raw))
    if value is KeyError:
        del d[section][key]
    else:
        d[section][key] = value
    return d


def test_table_2_1_values(params):
    p = params.plant
    assert (p.m, p.g, p.R) == (63.7e-3, 9.80, 4.57)
    assert (p.X1, p.X0, p.k, p.Q, p.L0) == (5.00e-3, 2.20e-3, 5.53e-5, 8.45e-5, 0.119)
    assert (p.k_y, p.c_y, p.k_z, p.c_z, p.T) == (15.7, 7.97e-3, 15.7, 7.97e-3, 1.00e-3)
    assert p.I1 == 0.764


def test_equilibrium_current_balances_gravity(params):
    p = params.plant
    assert p.X == pytest.approx(7.2e-3, rel=1e-12)
    # (2.31): m g = k (I/X)^2 holds exactly for the current the model uses
    assert p.k * (p.I_eq / p.X) ** 2 == pytest.approx(p.m * p.g, rel=1e-12)
    assert p.I_eq == pytest.approx(equilibrium_current(p.m, p.g, p.k, p.X))
    assert p.I_eq == pytest.approx(0.76498, abs=1e-5)
    # the table's I1 is the same number to its rounding
    assert p.I_eq == pytest.approx(p.I1, rel=2e-3)
    # ... but is NOT an exact equilibrium: the residual force would be ~0.3 % of m g
    assert abs(p.k * (p.I1 / p.X) ** 2 - p.m * p.g) / (p.m * p.g) > 1e-3


def test_derived_constants_match_table_2_1(params):
    p = params.plant
    assert p.L1 == pytest.approx(0.131, rel=3e-3)  # Q/X + L0 = 0.13074
    assert p.k_x == pytest.approx(172.0, rel=1e-2)  # 2 k I^2/X^3 = 2 m g / X = 173.4
    assert p.k_x == pytest.approx(2 * p.m * p.g / p.X, rel=1e-12)
    assert p.k_i == pytest.approx(-1.63, rel=3e-3)
    assert p.k_v == pytest.approx(1.25, rel=3e-3)
    assert p.E1 == pytest.approx(p.R * p.I_eq)
    assert p.E1 == pytest.approx(3.496, abs=1e-3)


def test_horizontal_constants(params):
    p = params.plant
    assert p.w_n == pytest.approx(15.70, abs=0.01)  # SPEC erratum: not 1.57
    assert p.natural_period == pytest.approx(0.400, abs=1e-3)
    assert p.zeta == pytest.approx(3.99e-3, rel=2e-3)


def test_cross_check_rows(params):
    rows = {name: rel for name, _, _, rel in cross_check(params)}
    for name in ("I1", "L1", "k_x", "k_i", "k_v", "hall.k1", "hall.k2", "hall.k4"):
        assert rows[name] < 1e-2, name
    assert rows["hall.k3"] > 0.8  # Table 3.3 prints k3 = 338.7 (erratum)


def test_hall_tables(params):
    h = params.hall
    assert (h.a, h.b, h.p, h.q, h.r, h.s) == (1.569, 4.940e-2, 2.394e-3, 27.13, 27.13, 0.5204)
    assert h.H1 == (1.257, 1.256, 1.247, 1.251)
    k = h.per_sensor_k_array
    assert k.shape == (4, 4)
    assert k[0, 0] == -113.67 and k[2, 0] == -37.622 and k[3, 3] == 1.5251
    assert h.per_sensor_H_table_6_3 == (1.2398, 1.3017, 1.2507, 1.2320)
    assert h.per_sensor_H_table_6_2 == (1.1766, 1.2339, 1.1971, 1.1767)
    assert h.spacing == 6.0e-3
    assert h.per_sensor_yz_sign == -1.0


def test_the_rig_scales_of_spec_1_and_10(params):
    s = params.scales
    assert (s.shunt_adc_full_scale, s.hall_adc_full_scale, s.dac_full_scale) == (10.0, 10.0, 10.0)
    assert (s.shunt_resistance, s.shunt_amp_gain, s.hall_adc_gain, s.coil_amp_gain) == (0.1, 10.0, 1.0, 1.0)
    assert (s.encoder_cpr, s.screw_lead, s.speed_rpm_per_volt) == (2048, 6.0e-3, 500.0)
    assert s.current_adc_gain == pytest.approx(1.0, rel=1e-15)            # 1 V per A at the A/D
    assert s.metres_per_count == pytest.approx(2.9297e-6, rel=1e-4)       # (2.1): 6 mm / 2048
    assert s.volts_per_speed == pytest.approx(20.0, rel=1e-15)            # (2.2): 0.225 m/s -> 4.5 V


def test_round_trip(params):
    assert params_from_dict(params_to_dict(params)) == params


def test_frozen(params):
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.plant.m = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "section, key, value, match",
    [
        ("plant", "m", -1.0, r"^plant\.m = -1\.0: expected a finite value > 0 \(kg\)$"),
        ("plant", "m", 0.0, r"^plant\.m = 0\.0: expected a finite value > 0 \(kg\)$"),
        ("plant", "R", KeyError, r"^plant\.R = <missing>: expected a value \(required key\)"),
        ("plant", "k", float("nan"), r"^plant\.k = nan: expected a finite value > 0"),
        ("plant", "X1", float("inf"), r"^plant\.X1 = inf: expected a finite value > 0 \(m\)"),
        ("plant", "L0", -0.1, r"^plant\.L0 = -0\.1: expected a finite value >= 0 \(H\)"),
        ("plant", "T", -1e-3, r"^plant\.T = -0\.001: expected a finite value > 0 \(s\)"),
        ("hall", "a", KeyError, r"^hall\.a = <missing>"),
        ("hall", "H1", [1.0, 2.0], r"^hall\.H1 = .*: expected an array of shape \(4\)"),
        ("mechanics", "horizontal_model", "cubic", r"^mechanics\.horizontal_model = 'cubic': expected one of"),
        ("scales", "encoder_cpr", 0, r"^scales\.encoder_cpr = 0: expected a finite value > 0 \(1/rev\)$"),
        ("scales", "screw_lead", KeyError, r"^scales\.screw_lead = <missing>"),
    ],
)
def test_invalid_values_name_key_value_and_rule(raw, section, key, value, match):
    with pytest.raises(ParameterError, match=match):
        params_from_dict(_with(raw, section, key, value))


@pytest.mark.parametrize("value", ["heavy", True, None, [1.0]])
def test_wrong_type_is_a_type_error_and_a_parameter_error(raw, value):
    with pytest.raises(ParameterTypeError, match=r"^plant\.m = .*: expected") as info:
        params_from_dict(_with(raw, "plant", "m", value))
    assert isinstance(info.value, TypeError) and isinstance(info.value, ParameterError)


def test_unknown_key_is_rejected(raw):
    d = params_to_dict(params_from_dict(raw))
    d["plant"]["mass"] = 0.05
    with pytest.raises(ParameterError, match=r"^plant\.mass = 0\.05: expected no such key"):
        params_from_dict(d)


def test_missing_section(raw):
    d = params_to_dict(params_from_dict(raw))
    del d["hall"]
    with pytest.raises(ParameterError, match=r"^hall = <missing>"):
        params_from_dict(d)


def test_yaml_exponent_without_dot_is_a_type_error(tmp_path):
    text = PLANT_YAML.read_text().replace("T: 1.00e-3", "T: 1e-3")
    path = tmp_path / "plant.yaml"
    path.write_text(text)
    with pytest.raises(ParameterTypeError, match=r"^plant\.T = '1e-3'"):
        load_params(path)


def test_missing_file_is_a_parameter_error(tmp_path):
    with pytest.raises(ParameterError, match="plant_file = .*nope.yaml"):
        load_params(tmp_path / "nope.yaml")


def test_direct_construction_validates():
    with pytest.raises(ParameterError, match=r"^plant\.g = -9\.8"):
        PlantParams(m=0.0637, g=-9.8, R=4.57, X1=5e-3, I1=0.764, k=5.53e-5, X0=2.2e-3,
                    Q=8.45e-5, L0=0.119, k_y=15.7, c_y=7.97e-3, k_z=15.7, c_z=7.97e-3, T=1e-3)


def test_default_path_env_override(tmp_path, monkeypatch):
    (tmp_path / "plant.yaml").write_text(PLANT_YAML.read_text())
    monkeypatch.setenv(P.CONFIG_DIR_ENV, str(tmp_path))
    assert default_params_path() == tmp_path / "plant.yaml"


def test_default_path_finds_a_plant_file(monkeypatch):
    monkeypatch.delenv(P.CONFIG_DIR_ENV, raising=False)
    path = default_params_path()
    assert path.name == "plant.yaml" and path.is_file()
    assert load_params(None).plant.m == pytest.approx(63.7e-3)


def test_equilibrium_current_closed_form():
    assert equilibrium_current(1.0, 4.0, 1.0, 0.5) == pytest.approx(1.0)
    assert math.isclose(equilibrium_current(2.0, 9.8, 3.0, 0.01), 0.01 * math.sqrt(2 * 9.8 / 3))


def test_per_sensor_sign_must_be_unit(raw):
    d = params_to_dict(params_from_dict(raw))
    d["hall"]["per_sensor"]["yz_sign"] = 0.5
    with pytest.raises(ParameterError, match=r"hall\.per_sensor\.yz_sign = 0\.5"):
        params_from_dict(d)


def test_arrays_checked_for_nan(raw):
    d = params_to_dict(params_from_dict(raw))
    d["hall"]["per_sensor"]["k"][1][2] = float("nan")
    with pytest.raises(ParameterError, match=r"hall\.per_sensor\.k = .*finite"):
        params_from_dict(d)
    assert np.isfinite(params_from_dict(raw).hall.per_sensor_k_array).all()
