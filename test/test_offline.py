"""Offline closed loop (maglev_bringup.offline) on the scenario files, and ``./maglev simulate``.

These go through ``offline.py`` and ``config/scenarios/*.yaml``: rig ->
observer -> controller (+ conveyor) -> rig with the one-sample latch.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from maglev_bringup import offline

pytest.importorskip("maglev_control.levitation", reason="the controller core is not there yet")


@pytest.fixture(scope="module")
def with_vc():
    return offline.run("impulse_vibration_control")


@pytest.fixture(scope="module")
def without_vc():
    return offline.run("impulse_no_vibration_control")


def test_thesis_impulses_bounds_with_vibration_control(with_vc):
    m = with_vc.metrics
    assert m["max_abs_x_m"] <= 1.0e-3
    assert m["touched_pole_face"] is False
    for axis in ("y", "z"):
        rd = m["ring_down_time_s"][axis]
        assert rd is not None and rd <= 2.0, m["ring_down"]
        for r in m["ring_down"]:
            assert r[axis] is not None and r[axis] <= 2.0, r
            assert 0.3e-3 < r[f"peak_{axis}_m"] < 3e-3, r  # the impulse did swing the ball
    assert set(m["residual_swing_m"]) == {"y", "z"}
    assert set(m["rms_estimation_error_m"]) == {"x", "y", "z"}
    for key in ("final_position_error_m", "settling_time_s"):
        assert key in m


def test_thesis_impulses_without_vibration_control_keep_ringing(without_vc, with_vc):
    m = without_vc.metrics
    assert m["max_abs_x_m"] <= 1.0e-3
    assert m["touched_pole_face"] is False
    for axis in ("y", "z"):
        # still above 10 % of its peak 3.5 s after the impulse (zeta = 0.004)
        for r in m["ring_down"]:
            assert r[axis] is None or r[axis] > 2.0, r
        assert m["residual_swing_m"][axis] > 10 * with_vc.metrics["residual_swing_m"][axis]
    # the slider stays: no horizontal command
    assert np.max(np.abs(without_vc.command[:, 1:])) < 1e-9


def test_metrics_are_the_shared_run_summary(with_vc):
    """compute_metrics is maglev_analysis.metrics.run_summary (the definitions ./maglev demo
    and ./maglev analyze use) plus steps_per_second."""
    from maglev_analysis.metrics import run_summary

    r = with_vc
    want = offline.to_jsonable(run_summary(r.t, r.truth, r.estimate, r.mode, r.flags, r.events, r.moves,
                                           r.requests, pole_contacts=r.pole_contacts))
    got = dict(r.metrics)
    assert got.pop("steps_per_second") == pytest.approx(r.steps_per_second)
    assert json.dumps(got) == json.dumps(want)
    assert np.all(np.isfinite(r.estimate))  # offline runs estimate every sample
    assert offline.compute_metrics(r, ring_fraction=0.2)["ring_down_fraction"] == 0.2


def test_histories_and_one_sample_latch(with_vc):
    r = with_vc
    n = r.t.size
    assert n == r.steps + 1
    assert r.truth.shape == (n, 11) and r.estimate.shape == (n, 9) and r.command.shape == (n, 3)
    assert r.mode.shape == (n,) and r.force.shape == (n, 3)
    assert np.allclose(np.diff(r.t), r.dt)
    # the impulse shows in the force history at its scheduled samples (10 ms)
    on = r.t[r.force[:, 1] > 0]
    assert on.size == 20 and abs(on[0] - 1.0) < 1e-9 and abs(on[10] - 4.5) < 1e-9
    # the estimate follows the truth (the loop is wired the right way round)
    assert max(r.metrics["rms_estimation_error_m"].values()) < 0.5e-3


def test_one_sample_delay_is_the_rigs_latch():
    """The command answering sample k is applied over [t_k+1, t_k+2): the offline
    loop never feeds a command into the period of the sample it answers."""
    from maglev_model.params import load_params
    from maglev_sim.rig import Rig

    params = load_params()
    rig = Rig(params, offline.sim_options({}), 0)
    rig.reset(state=offline.equilibrium_state(params),
              command=offline.Command(params.plant.E1, (0.0, 0.0), True))
    s0 = rig.sample()
    rig.step(offline.Command(params.plant.E1 + 1.0, (0.0, 0.0), True), 1e-3)
    s1 = rig.sample()
    assert s0.coil_voltage == pytest.approx(params.plant.E1)
    assert s1.coil_voltage == pytest.approx(params.plant.E1 + 1.0)  # latched at the next tick


def test_runs_are_deterministic():
    a = offline.run("impulse_vibration_control", duration=0.5)
    b = offline.run("impulse_vibration_control", duration=0.5)
    assert np.array_equal(a.truth, b.truth) and np.array_equal(a.command, b.command)


def test_json_is_strict(with_vc):
    text = json.dumps(with_vc.as_dict(), allow_nan=False)
    assert json.loads(text)["metrics"]["touched_pole_face"] is False


def _simulate(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "simulate", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_simulate_command_json():
    r = _simulate("--scenario", "impulse_vibration_control", "--json", "--duration", "2.5", "-q")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    m = out["metrics"]
    for key in ("max_abs_x_m", "touched_pole_face", "residual_swing_m", "rms_estimation_error_m",
                "final_position_error_m", "settling_time_s", "ring_down_time_s"):
        assert key in m
    assert out["scenario"] == "impulse_vibration_control"
    assert math.isfinite(out["steps_per_second"])


def test_simulate_list_and_bad_name():
    r = _simulate("--list")
    assert r.returncode == 0
    names = r.stdout.split()
    assert "impulse_vibration_control" in names and "impulse_no_vibration_control" in names
    bad = _simulate("--scenario", "no_such_scenario")
    assert bad.returncode == 2
    assert "impulse_vibration_control" in bad.stderr and "no_such_scenario" in bad.stderr
