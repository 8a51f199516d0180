"""Driver parameters: the table, config/driver.yaml, cross-checks, board.yaml agreement."""
import pytest
import yaml

from maglev_driver.config import DEFAULTS, PARAMETERS, ParameterError, build_config, flatten_yaml


def driver_yaml(config_dir):
    doc = yaml.safe_load((config_dir / "driver.yaml").read_text())
    return flatten_yaml(doc["/**"]["ros__parameters"])


def test_driver_yaml_mirrors_the_parameter_table(config_dir):
    values = driver_yaml(config_dir)
    assert set(values) == set(DEFAULTS)
    for p in PARAMETERS:
        v = values[p.name]
        assert type(v) is type(p.default), p.name        # 1.0 not 1: ROS parameter types are strict
        assert v == p.default, p.name
        assert p.description and (p.low is None) == (p.high is None)
    build_config(values)


def test_every_parameter_has_a_unit_or_is_dimensionless():
    units = {p.name: p.unit for p in PARAMETERS}
    assert units["period"] == "s" and units["limits.coil_voltage_max"] == "V"
    assert units["calibration.hall_offset"] == "V" and units["limits.slider_speed_max"] == "m/s"


@pytest.mark.parametrize("name,value,words", [
    ("bind_port", 0, "bind_port = 0"),
    ("period", -1e-3, "period = -0.001"),
    ("period", float("nan"), "finite"),
    ("limits.coil_voltage_min", 20.0, "< limits.coil_voltage_max"),
    ("late_tolerance", 0.5, "<= stale_age"),
    ("board_address", "0.0.0.0", "specific address"),
    ("board_address", "rig.local", "IPv4"),
    ("calibration.hall_gain", [1.0, 1.0, 1.0], "a list of 4 values"),
    ("calibration.hall_gain", [1.0, 1.0, 1.0, 5.0], "calibration.hall_gain[3] = 5.0"),
    ("reenable_on_enable_edge", 1, "true or false"),
    ("receive_spin", 0.5, "receive_spin = 0.5"),
    ("receive_spin", -0.1, "receive_spin = -0.1"),
    ("no_such_parameter", 1, "known driver parameter"),
])
def test_bad_values_are_rejected_with_a_reason(name, value, words):
    with pytest.raises(ParameterError) as err:
        build_config({name: value})
    assert words in str(err.value)
    assert ": expected " in str(err.value)


def test_board_and_driver_agree(config_dir):
    board = yaml.safe_load((config_dir / "board.yaml").read_text())
    drv = driver_yaml(config_dir)
    # the scales are neither's: both read the plant file's scales section (the same file)
    assert not any(k.startswith("scales.") for k in drv) and "rig" not in board
    assert drv["plant_file"] == board["simulation"]["plant_file"] == ""
    assert drv["board_port"] == board["network"]["port"]
    assert drv["bind_port"] == board["network"]["driver_port"]
    assert drv["board_address"] == board["network"]["address"]
    assert drv["period"] == board["timing"]["period"]
    # the driver's link loss is detected well before the board's time-out lands the ball
    assert drv["link_timeout"] < board["timing"]["command_timeout"]
