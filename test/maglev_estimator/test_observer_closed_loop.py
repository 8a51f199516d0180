"""Observer in the offline closed loop: Rig + Observer + discrete LQR with the delay.

Acceptance of issue #4 (SPEC sections 7, 9), in simulation with the source's
measurement noise R_k (5e-6 A^2 / V^2 per sample; PWM interference off: it is
the Chapter 6 effect, tested separately):

- thesis impulses, 10 s: RMS estimation error <= 40 um per axis with the
  source's weights, <= 15 um (x) / 25 um (y, z) with ``weights_profile:
  accurate``, the loop in ISO 14839-3 zone A (peak sensitivity < 3);
- a stuck, a saturated Hall sensor and a 0 A current reading flagged within
  50 ms (and the ball still levitating on the remaining sensors);
- 20 mV of mixed-sign Hall drift over 10 min: the plain observer's steady
  offset is reported, the augmented observer keeps the mean error of the last
  minute <= 50 um per axis (slow);
- 10 min of nominal noise: no alarm (slow).

The rig's Hall voltages follow (3.16), whose steady value at the equilibrium
is the model's (``hall_steady: model``); with the plant file's Table 3.3 values
the offset is what ``estimator/calibrate`` measures (tested there).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
import pytest

from maglev_control.design import design_discrete_lqr, load_controller_weights
from maglev_estimator.health import FAULT_DISCONNECTED, FAULT_NONE, FAULT_SATURATED, FAULT_STUCK
from maglev_estimator.ltr import input_sensitivity_peaks
from maglev_estimator.metrics import error_table, format_error_table, rms_estimation_error
from maglev_estimator.observer import Observer, ObserverConfig
from maglev_model.params import load_params
from maglev_sim.options import SimOptions
from maglev_sim.rig import Rig

try:
    from maglev_model.signals import Command
except ImportError:  # until maglev_model.signals.Command lands
    Command = namedtuple("Command", "coil_voltage slider_velocity enable")

DT = 1.0e-3
QUIET = dict(pwm_amplitude_hall=0.0, pwm_amplitude_current=0.0)  # source noise R_k only


@pytest.fixture(scope="module")
def params(config_dir):
    return load_params(config_dir / "plant.yaml")


@pytest.fixture(scope="module")
def lqr(params, config_dir):
    return design_discrete_lqr(params, load_controller_weights(config_dir / "controller.yaml"), DT)


def observer_config(profile, **extra):
    d = {"weights_profile": profile, "hall_steady": "model"}
    d.update(extra)
    return ObserverConfig.from_mapping(d)


def closed_loop(params, lqr, config, seconds, options=None, seed=1, impulses=True, fault_at=None,
                record_every=1):
    """Levitate from the equilibrium; return (truth states, estimates, observer, rig, flags)."""
    rig = Rig(params, SimOptions(**QUIET) if options is None else options, seed)
    s0 = np.zeros(11)
    s0[6] = params.plant.I_eq
    rig.reset(state=s0, command=Command(params.plant.E1, (0.0, 0.0), True))
    if impulses:  # SPEC section 7: 0.10/0.15/0.20 N, 10 ms, at 1.0 s and 4.5 s
        for start in (1.0, 4.5):
            rig.schedule_force("impulse", [0.10, 0.15, 0.20], start, 0.01)
    obs = Observer(params, config, DT)
    Kx, Ku = lqr.Kx, lqr.Ku
    E1 = params.plant.E1
    c_prev = np.zeros(3)
    n = int(round(seconds / DT))
    truth, est, first_fault = [], [], None
    for k in range(n):
        if fault_at is not None and k == fault_at[0]:
            rig.set_sensor_fault(fault_at[1], fault_at[2])
        smp = rig.sample()
        e = obs.update(DT, smp)
        if first_fault is None and e.fault != FAULT_NONE:
            first_fault = (smp.t, e.fault, e.fault_detail)
        if k % record_every == 0:
            truth.append(rig.state.copy())
            est.append(e.state)
        c = -(Kx @ e.state) - Ku @ c_prev
        c_prev = c
        rig.step(Command(E1 + c[0], (c[1], c[2]), True), DT)
    return np.array(truth), np.array(est), obs, rig, first_fault


@pytest.fixture(scope="module")
def impulse_runs(params, lqr):
    out = {}
    for name, cfg in (("source (Table 4.1)", observer_config("source", output_model="linear")),
                      ("accurate", observer_config("accurate", output_model="nonlinear")),
                      ("accurate + augmented", observer_config("accurate", output_model="nonlinear",
                                                               **{"augmented.enabled": True}))):
        truth, est, obs, rig, fault = closed_loop(params, lqr, cfg, 10.0)
        out[name] = dict(rms=rms_estimation_error(truth, est), predicted=obs.predicted_std[[0, 2, 4]],
                         observer=obs, fault=fault, truth=truth)
    return out


def test_impulse_rms_error_source_weights(impulse_runs):
    r = impulse_runs["source (Table 4.1)"]
    assert np.all(r["rms"] <= 40e-6), r["rms"]
    # the filter's own prediction (noise only) is ~31 um x, ~33 um y/z
    assert r["predicted"] == pytest.approx([30.7e-6, 33.0e-6, 33.0e-6], rel=0.03)
    assert r["fault"] is None, r["fault"]


def test_impulse_rms_error_accurate_weights_in_zone_a(impulse_runs, lqr):
    r = impulse_runs["accurate"]
    assert r["rms"][0] <= 15e-6 and np.all(r["rms"][1:] <= 25e-6), r["rms"]
    assert r["fault"] is None, r["fault"]
    peaks = input_sensitivity_peaks(r["observer"].design, lqr.Kx, lqr.Ku)
    assert np.all(peaks < 3.0), peaks  # ISO 14839-3 zone A
    # the disturbance really excited the ball (a vacuous loop would pass too)
    peak_motion = np.abs(r["truth"][:, [0, 2, 4]]).max(axis=0)
    assert peak_motion[0] > 0.15e-3 and np.all(peak_motion[1:] > 0.8e-3), peak_motion


def test_error_table_side_by_side(impulse_runs):
    limits = {"source (Table 4.1)": (40e-6,) * 3, "accurate": (15e-6, 25e-6, 25e-6),
              "accurate + augmented": (20e-6, 30e-6, 30e-6)}
    rows = error_table({k: dict(rms=v["rms"], predicted=v["predicted"], limit=limits[k])
                        for k, v in impulse_runs.items()})
    print("\n" + format_error_table(rows))
    assert all(r.passed for r in rows)
    # the accurate profile is better than the source's in every axis, measured and predicted
    src, acc, _aug = rows
    assert all(a < s for a, s in zip(acc.rms, src.rms))
    assert all(a < s for a, s in zip(acc.predicted, src.predicted))


@pytest.mark.parametrize("channel, mode, code", [
    ("h2", "stuck", FAULT_STUCK),
    ("h3", "saturated", FAULT_SATURATED),
    ("current", "open", FAULT_DISCONNECTED),
])
@pytest.mark.parametrize("augmented", [False, True])
def test_sensor_fault_flagged_within_50ms(params, lqr, channel, mode, code, augmented):
    at = 1000
    cfg = observer_config("accurate", **{"augmented.enabled": augmented})
    truth, est, obs, rig, fault = closed_loop(params, lqr, cfg, 2.0, impulses=False,
                                              fault_at=(at, channel, mode))
    assert fault is not None, "fault not flagged"
    t_fault = (at + 1) * DT  # the first faulty sample is the one after set_sensor_fault
    latency = fault[0] - t_fault
    assert fault[1] == code and channel in fault[2], fault
    assert 0.0 <= latency <= 0.050, latency
    # the faulty channel is dropped and the ball keeps levitating on the others
    assert not rig.truth().on_support and not rig.truth().pole_contact
    err = np.abs(est[at:, [0, 2, 4]] - truth[at:, [0, 2, 4]]).max()
    assert err < 0.2e-3, err


DRIFT = (0.020, 0.020, -0.020, 0.020)  # V, mixed signs: common, y, z and twist parts all 5 mV


def drift_options():
    # Hall drift and coil-resistance rise (default +0.3 ohm) as first-order lags
    # from t = 0; tau = 120 s puts ~99 % of the 20 mV in within the 10 minutes.
    return SimOptions(**QUIET, thermal_drive="time", hall_drift=DRIFT, hall_drift_tau=120.0,
                      resistance_drift_tau=120.0)


def drift_run(params, lqr, augmented):
    """10 min under the drift; (mean error over the last minute, observer, first fault, rig)."""
    cfg = observer_config("accurate", output_model="nonlinear", **{"augmented.enabled": augmented})
    truth, est, obs, rig, fault = closed_loop(params, lqr, cfg, 600.0, options=drift_options(),
                                              impulses=False, record_every=10)
    last = int(60.0 / DT / 10)  # records every 10th sample
    offset = (est[-last:, [0, 2, 4]] - truth[-last:, [0, 2, 4]]).mean(axis=0)
    return offset, obs, fault, rig


@pytest.mark.slow
def test_hall_drift_offsets_the_plain_observer(params, lqr):
    offset, obs, fault, rig = drift_run(params, lqr, False)
    print(f"\nplain observer, steady offset over the last minute (um): {offset * 1e6}")
    assert np.all(np.abs(offset) > 50e-6), offset  # the drift does move the plain estimate
    # and the plain filter notices the inconsistency (sustained NIS excess)
    assert fault is not None and "NIS" in fault[2], fault


@pytest.mark.slow
def test_augmented_observer_rides_out_the_drift(params, lqr):
    offset, obs, fault, rig = drift_run(params, lqr, True)
    print(f"\naugmented observer, steady error over the last minute (um): {offset * 1e6}")
    assert np.all(np.abs(offset) <= 50e-6), offset
    assert fault is None, fault
    np.testing.assert_allclose(obs.state[9:13], rig.hall_drift, atol=2e-3)
    assert obs.state[13] < 0.0  # the coil's resistance rose: a negative voltage disturbance


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["source", "accurate"])
def test_ten_minutes_nominal_noise_no_alarm(params, lqr, profile):
    nominal = SimOptions(**QUIET, hall_drift=(0.0,) * 4, resistance_drift=0.0)
    truth, est, obs, rig, fault = closed_loop(params, lqr, observer_config(profile), 600.0,
                                              options=nominal, impulses=False, record_every=1000, seed=7)
    assert fault is None, (profile, fault)
