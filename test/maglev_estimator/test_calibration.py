"""Steady Hall voltage calibration: refusal rules, averaging, plant file update."""

from __future__ import annotations

import datetime as dt
from collections import namedtuple
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from maglev_estimator.calibration import (HallAverager, calibration_refusal, steady_hall_voltages,
                                          updated_plant_text, write_calibration)
from maglev_model.hall import hall_rows
from maglev_model.linear import linear_model
from maglev_model.params import load_params, params_from_dict


def status(mode=2, law="lqi", faults=()):
    return SimpleNamespace(mode=mode, mode_name={2: "LEVITATE", 0: "IDLE"}.get(mode, "?"),
                           levitation_law=law, faults=list(faults))


def test_refusals_name_the_reason():
    assert calibration_refusal(status(), 5.0) == ""
    assert "no controller_status" in calibration_refusal(None, 5.0)
    assert "LEVITATE" in calibration_refusal(status(mode=0), 5.0)
    assert "'lqi'" in calibration_refusal(status(law="lqg"), 5.0)
    assert "duration" in calibration_refusal(status(), 0.0)
    assert "duration" in calibration_refusal(status(), float("nan"))
    assert "faults" in calibration_refusal(status(faults=["pole contact"]), 5.0)


def test_averager_mean_and_std():
    rng = np.random.default_rng(0)
    avg = HallAverager()
    h = np.array([1.2398, 1.3017, 1.2507, 1.2320]) + rng.normal(0, 2.2e-3, (5000, 4))
    i = 0.765 + rng.normal(0, 2.2e-3, 5000)
    for k in range(5000):
        avg.add(i[k], h[k])
    np.testing.assert_allclose(avg.mean[1:], h.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(avg.std[1:], h.std(axis=0, ddof=1), rtol=1e-6)


def test_current_offset_correction(config_dir):
    """A residual current offset moves the steady state along the force balance."""
    p = load_params(config_dir / "plant.yaml")
    lm = linear_model(p)
    rows = hall_rows(p)
    H = np.array(p.hall.H1)
    di = 2e-3
    # steady state with i = di: x'' = 0 -> x = -(k_i/k_x) di, y = z = 0
    x_ss = -(p.plant.k_i / p.plant.k_x) * di
    h_meas = H + rows[:, 0] * x_ss + rows[:, 6] * di
    got = steady_hall_voltages(h_meas, p.plant.I_eq + di, p.plant.I_eq, rows, lm.A, lm.B)
    np.testing.assert_allclose(got, H, atol=1e-12)


def test_updated_plant_text_keeps_everything_else(config_dir):
    text = (config_dir / "plant.yaml").read_text()
    new = updated_plant_text(text, [1.2398, 1.3017, 1.2507, 1.2320], "2026-01-01T12:00:00")
    old_lines, new_lines = text.splitlines(), new.splitlines()
    assert len(old_lines) == len(new_lines)
    changed = [(a, b) for a, b in zip(old_lines, new_lines) if a != b]
    assert len(changed) == 1 and changed[0][1].lstrip().startswith("H1: [1.23980, 1.30170, 1.25070, 1.23200]")
    assert "2026-01-01T12:00:00" in changed[0][1]
    d_old, d_new = yaml.safe_load(text), yaml.safe_load(new)
    assert d_new["hall"]["H1"] == [1.2398, 1.3017, 1.2507, 1.2320]
    d_new["hall"]["H1"] = d_old["hall"]["H1"]
    assert d_new == d_old
    params_from_dict(yaml.safe_load(new))  # still a valid plant file


@pytest.mark.parametrize("bad", [[1.0, 2.0, 3.0], [1.0, 1.0, 1.0, float("nan")], [1.0, 1.0, 1.0, -1.0]])
def test_updated_plant_text_rejects_bad_values(config_dir, bad):
    with pytest.raises(ValueError, match="hall"):
        updated_plant_text((config_dir / "plant.yaml").read_text(), bad, "now")


def test_updated_plant_text_needs_the_h1_line():
    with pytest.raises(ValueError, match="H1"):
        updated_plant_text("plant:\n  m: 1.0\nhall:\n  a: 1.0\n", [1.2] * 4, "now")


def test_write_calibration_keeps_a_timestamped_copy(config_dir, tmp_path):
    plant = tmp_path / "plant.yaml"
    original = (config_dir / "plant.yaml").read_text()
    plant.write_text(original)
    now = dt.datetime(2026, 3, 4, 5, 6, 7)
    validate = lambda text: params_from_dict(yaml.safe_load(text))  # noqa: E731
    written, backup = write_calibration(plant, [1.24, 1.30, 1.25, 1.23], now, validate)
    assert written == plant and backup.name == "plant.yaml.20260304-050607.bak"
    assert backup.read_text() == original
    assert load_params(plant).hall.H1 == (1.24, 1.30, 1.25, 1.23)
    _, backup2 = write_calibration(plant, [1.25] * 4, now, validate)  # same second: no overwrite
    assert backup2 != backup and backup.read_text() == original
    # a validator that refuses leaves the file alone
    before = plant.read_text()
    with pytest.raises(ValueError):
        write_calibration(plant, [1.26] * 4, now, lambda text: (_ for _ in ()).throw(ValueError("no")))
    assert plant.read_text() == before


def test_calibration_recovers_the_rig_offsets(config_dir):
    """Levitating at the equilibrium current, the mean readings are the rig's H1n.

    The simulated rig's sensors follow (3.16): their steady value differs from
    the plant file's Table 3.3 numbers; averaging 5 s of samples at the
    equilibrium recovers it within the noise (2.2 mV / sqrt(5000)).
    """
    from maglev_sim.options import SimOptions
    from maglev_sim.rig import Rig
    from maglev_model.hall import hall_steady_voltages
    Command = namedtuple("Command", "coil_voltage slider_velocity enable")
    p = load_params(config_dir / "plant.yaml")
    rig = Rig(p, SimOptions(amplifier_mode="current", pwm_amplitude_hall=0.0, pwm_amplitude_current=0.0,
                            hall_drift=(0.0,) * 4), 5)
    s0 = np.zeros(11)
    s0[6] = p.plant.I_eq
    rig.reset(state=s0, command=Command(p.plant.E1, (0.0, 0.0), True))
    avg = HallAverager()
    for _ in range(5):  # a few periods: the free ball (current source) barely moves
        avg.add(rig.sample().current, rig.sample().hall)
        rig.step(Command(p.plant.E1, (0.0, 0.0), True), 1e-3)
    expected = hall_steady_voltages(p, "model")
    np.testing.assert_allclose(avg.mean[1:], expected, atol=3e-3)
    assert np.max(np.abs(np.array(p.hall.H1) - expected)) > 5e-3  # the file is off before calibration
