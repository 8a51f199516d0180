"""The estimator node's declared parameters and config/estimator.yaml agree."""

from __future__ import annotations

import pytest

from maglev_estimator.node_config import SPECS
from maglev_estimator.observer import ACCURATE_Q, SOURCE_Q, Observer, ObserverConfig
from maglev_model.params import load_params, load_ros_parameters


def test_yaml_mirrors_the_declared_parameters(config_dir):
    flat = load_ros_parameters(config_dir / "estimator.yaml")
    names = [s.name for s in SPECS]
    assert sorted(flat) == sorted(names)
    for spec in SPECS:
        value = flat[spec.name]
        expected = spec.default
        if isinstance(expected, list):
            assert list(value) == pytest.approx(expected), spec.name
        else:
            assert value == expected and type(value) is type(expected), spec.name
        assert spec.reason_to_reject(value) is None, spec.name
        assert spec.description, spec.name
        numeric = isinstance(spec.default, (int, float, list)) and not isinstance(spec.default, bool)
        assert not numeric or (spec.low is not None and spec.high is not None), spec.name


def test_declared_defaults_build_the_observer(config_dir):
    params = load_params(config_dir / "plant.yaml")
    values = {s.name: s.default for s in SPECS}
    for profile, q in (("source", SOURCE_Q), ("accurate", ACCURATE_Q)):
        cfg = ObserverConfig.from_mapping({**values, "weights_profile": profile})
        assert cfg.q_diag == q
        obs = Observer(params, cfg, values["loop_period"])
        assert obs.nis_monitor.window == 40 and obs.nis_monitor.count == 10


def test_ranges_reject_bad_values():
    spec = {s.name: s for s in SPECS}
    reason = spec["kalman.q_diag"].reason_to_reject([-1.0] + [1.0] * 8)
    assert reason.startswith("kalman.q_diag[0] = -1.0: expected a finite value >= 0.0")
    assert "expected one of" in spec["weights_profile"].reason_to_reject("fast")
    assert spec["nis.alpha"].reason_to_reject(0.9) is not None
