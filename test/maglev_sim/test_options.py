"""config/sim.yaml mirrors the sim node's parameters and SimOptions' defaults exactly."""

from dataclasses import fields

import pytest
import yaml

from maglev_sim.node_config import NODE_PARAMS, all_param_rows
from maglev_sim.options import SimOptions, options_from_dict, options_to_dict
from maglev_sim import rig as rig_module


@pytest.fixture(scope="module")
def sim_yaml(config_dir):
    data = yaml.safe_load((config_dir / "sim.yaml").read_text())
    return data["/**"]["ros__parameters"]


def test_sim_yaml_has_every_parameter_with_its_default(sim_yaml):
    rows = {r.name: r for r in all_param_rows()}
    assert list(sim_yaml) == list(rows)
    for name, value in sim_yaml.items():
        default = rows[name].default
        assert type(value) is type(default), (name, value, default)
        assert value == default, name


def test_sim_yaml_loads_as_sim_options(sim_yaml):
    names = {f.name for f in fields(SimOptions)}
    opts = options_from_dict({k: (tuple(v) if isinstance(v, list) else v)
                              for k, v in sim_yaml.items() if k in names})
    assert opts == SimOptions()
    assert options_from_dict(options_to_dict(opts)) == opts


def test_support_position_for_the_controller(sim_yaml):
    # the controller reads the same key for lift-off/landing: 6.5 mm gap
    assert sim_yaml["support_x"] == 1.5e-3


def test_every_parameter_is_documented():
    for r in all_param_rows():
        assert len(r.description) > 20, r.name
        if isinstance(r.default, float):
            assert r.low is not None and r.high is not None, r.name
            assert r.low <= r.default <= r.high, r.name
    node_names = {p.name for p in NODE_PARAMS}
    assert not node_names & {f.name for f in fields(SimOptions)}


def test_flags_agree_with_raw_sample():
    msg = pytest.importorskip("maglev_msgs.msg")
    for name in ("FLAG_SATURATED_ADC", "FLAG_POLE_CONTACT", "FLAG_ON_SUPPORT", "FLAG_LINK_LOSS",
                 "FLAG_LATE_COMMAND"):
        assert getattr(rig_module, name) == getattr(msg.RawSample, name)
