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
    # the LQG at 1 kHz: the linear discrete loop predicts 0.551 mm in x, the swing to 10 % in
    # 0.969 s, peaks 1.146 / 1.529 mm (maglev_analysis.fidelity; the thesis' LQR: 0.9 s, 1.1 / 1.5 mm)
    assert m["max_abs_x_m"] == pytest.approx(0.551e-3, rel=0.10)
    for axis, peak in (("y", 1.146e-3), ("z", 1.529e-3)):
        rd = m["ring_down_time_s"][axis]
        assert rd == pytest.approx(0.969, rel=0.05), m["ring_down"]
        for r in m["ring_down"]:
            assert r[axis] == pytest.approx(0.969, rel=0.05), r
            assert r[f"peak_{axis}_m"] == pytest.approx(peak, rel=0.05), r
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
    # the estimate follows the truth (the loop is wired the right way round): its error is
    # the filter's (31-33 um predicted; the impulses' 1.5-2 mm swings add a little in z)
    for axis, sigma in (("x", 30.7e-6), ("y", 33.0e-6), ("z", 33.0e-6)):
        assert r.metrics["rms_estimation_error_m"][axis] == pytest.approx(sigma, rel=0.15), axis


def test_monte_carlo_estimation_error_is_the_predicted_one():
    """RMS estimation error over seeds (levitating, before the impulse) against the
    steady-state filter's predicted posterior sigma: 5 % on the mean, 10 % per seed."""
    from maglev_estimator.observer import ObserverConfig, design_filter
    from maglev_model.params import load_params

    cfg = ObserverConfig.from_mapping(offline._node_parameters("estimator", offline.SIMULATED_RIG_ESTIMATOR))
    sigma = design_filter(load_params(), cfg, 1e-3).sigma_post[[0, 2, 4]]
    assert sigma == pytest.approx([30.7e-6, 33.0e-6, 33.0e-6], rel=0.01)
    rms = []
    for seed in range(4):
        r = offline.run("impulse_no_vibration_control", duration=0.95, seed=seed, metrics=False)
        err = r.estimate[100:, [0, 2, 4]] - r.truth[100:, [0, 2, 4]]    # x, y, z after 0.1 s
        rms.append(np.sqrt(np.mean(err ** 2, axis=0)))
        np.testing.assert_allclose(rms[-1], sigma, rtol=0.10)
    np.testing.assert_allclose(np.mean(rms, axis=0), sigma, rtol=0.05)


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
    # the whole 8 s: the ring-down is judged up to the next impulse (4.5 s), so a shorter run has none
    r = _simulate("--scenario", "impulse_vibration_control", "--json", "-q")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    m = out["metrics"]
    for key in ("max_abs_x_m", "touched_pole_face", "residual_swing_m", "rms_estimation_error_m",
                "final_position_error_m", "settling_time_s", "ring_down_time_s"):
        assert key in m
    assert out["scenario"] == "impulse_vibration_control"
    assert math.isfinite(out["steps_per_second"])
    # the scenario's expect: block, checked: the 1 kHz LQG's predictions against this run
    checks = {c["quantity"]: c for c in out["checks"]}
    assert set(checks) == {"peak |x|", "peak |y| after the 1.0 s impulse", "peak |z| after the 1.0 s impulse",
                           "y swing to 10 %", "z swing to 10 %"}
    for c in out["checks"]:
        assert c["passed"] is True and c["law"] == "lqg", c
        assert set(c) >= {"source", "thesis", "predicted", "measured", "tolerance", "deviation_from_thesis"}
    x = checks["peak |x|"]
    assert x["measured"] == m["max_abs_x_m"] and x["predicted"] == pytest.approx(0.551e-3)
    assert x["deviation_from_thesis"]["relative"] > 1.0 and "1 kHz" in x["deviation_from_thesis"]["reason"]


def test_simulate_list_and_bad_name():
    r = _simulate("--list")
    assert r.returncode == 0
    names = r.stdout.split()
    assert "impulse_vibration_control" in names and "impulse_no_vibration_control" in names
    bad = _simulate("--scenario", "no_such_scenario")
    assert bad.returncode == 2
    assert "impulse_vibration_control" in bad.stderr and "no_such_scenario" in bad.stderr
