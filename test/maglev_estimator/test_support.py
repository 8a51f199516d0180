"""maglev_estimator.support: the Hall gains fitted at the support, and what they do to the held gap."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from maglev_model.hall import hall_nonlinear
from maglev_model.params import config_path, default_params, load_ros_parameters
from maglev_estimator.observer import Observer, ObserverConfig
from maglev_estimator.support import SupportCalibration, SupportConfig

DESIGN = default_params()
X_S = SupportConfig().support_x


def _truth(**factors):
    h = DESIGN.hall
    return replace(DESIGN, hall=replace(h, **{n: getattr(h, n) * f for n, f in factors.items()}))


def _session(cal, truth, t0=0.0, n_off=100, n_ramp=300, top=0.7, x=X_S):
    """Coil off for n_off samples, then a ramp to ``top`` of the lift-off current; the ball at x."""
    t = t0
    for k in range(n_off + n_ramp):
        i = 0.0 if k < n_off else top * cal.I_support * (k - n_off + 1) / n_ramp
        cal.add(t, i, hall_nonlinear(x, 0.0, 0.0, i, truth), enabled=k >= n_off)
        t += 1e-3
    return t


@pytest.mark.parametrize("factors", [{"a": 1.02, "b": 0.97}, {"p": 1.02, "s": 1.02}, {"a": 0.98, "p": 0.99, "s": 0.99}])
def test_the_fit_maps_the_truth_onto_the_design_model(factors):
    """Errors of a, b and a common scale of p and s are fitted exactly: the mapped readings at the
    levitation point equal the design model's (3.16), at any current, so the gap reads 0 there."""
    truth = _truth(**factors)
    cal = SupportCalibration(DESIGN, SupportConfig())
    _session(cal, truth)
    assert cal.fits == 1 and cal.accepted.all()
    lam = factors.get("p", 1.0)  # the common scale of p and s
    assert cal.gains[:, 0] == pytest.approx(np.full(4, DESIGN.hall.a * factors.get("a", 1.0) * lam), rel=1e-9)
    assert cal.gains[:, 1] == pytest.approx(np.full(4, DESIGN.hall.b * factors.get("b", 1.0) * lam), rel=1e-9)
    out = np.zeros(4)
    for i in (0.6, DESIGN.plant.I_eq, 0.9):
        cal.deviations(i, hall_nonlinear(0.0, 0.0, 0.0, i, truth), out)
        expected = hall_nonlinear(0.0, 0.0, 0.0, i, DESIGN) - cal.H_model
        np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)


def test_the_p_s_ratio_is_what_remains():
    """p +2 %, s -2 %: the support cannot tell the ratio; the steady voltage stays off by the
    ratio's error between the support and the levitation point, about 13 um of gap per 2 % of each."""
    truth = _truth(p=1.02, s=0.98)
    cal = SupportCalibration(DESIGN, SupportConfig())
    _session(cal, truth)
    out = np.zeros(4)
    I = DESIGN.plant.I_eq
    cal.deviations(I, hall_nonlinear(0.0, 0.0, 0.0, I, truth), out)
    k1 = -DESIGN.hall.p * (DESIGN.hall.a * I + DESIGN.hall.b) / DESIGN.plant.X1 ** 2
    gap_error = out / k1   # m, what a gap estimate would read
    h = DESIGN.hall
    S0, Ss = h.p / DESIGN.plant.X1 + h.s, h.p / (DESIGN.plant.X1 + X_S) + h.s
    sens = h.p / DESIGN.plant.X1 / S0 - h.p / (DESIGN.plant.X1 + X_S) / Ss   # d ln(S0/Ss) / d ln p
    predicted = 2 * 0.02 * sens * (h.a * I + h.b) * S0 / k1
    np.testing.assert_allclose(gap_error, predicted, rtol=0.03)
    assert 20e-6 < abs(gap_error[0]) < 35e-6


def test_a_session_needs_the_coil_off_and_ends_at_the_current_limit():
    truth = _truth(a=1.03)
    cal = SupportCalibration(DESIGN, SupportConfig())
    out = np.zeros(4)
    h_eq = hall_nonlinear(0.0, 0.0, 0.0, DESIGN.plant.I_eq, truth)
    # a run that starts levitating: no session, the plant file's steady voltages
    for k in range(200):
        cal.add(k * 1e-3, DESIGN.plant.I_eq, h_eq, enabled=True)
    assert cal.gains is None and not cal.in_session
    np.testing.assert_allclose(cal.deviations(DESIGN.plant.I_eq, h_eq, out), h_eq - np.array(DESIGN.hall.H1))
    # too short a coil-off (shorter than settle_time) opens no session
    t = 0.5
    for k in range(30):
        cal.add(t, 0.0, hall_nonlinear(X_S, 0, 0, 0.0, truth), enabled=False)
        t += 1e-3
    assert not cal.in_session
    # a real one: the fit, then the lift-off current ends the session and the fit stays
    t = _session(cal, truth, t0=t + 0.1, n_off=100)
    assert cal.in_session and cal.fits == 1
    g = cal.gains.copy()
    cal.add(t, 0.8 * cal.I_support, hall_nonlinear(0.0, 0, 0, 0.8 * cal.I_support, truth), enabled=True)
    assert not cal.in_session
    cal.add(t + 1e-3, 0.5 * cal.I_support, hall_nonlinear(-1e-3, 0, 0, 0.5 * cal.I_support, truth),
                enabled=True)
    np.testing.assert_array_equal(cal.gains, g)    # samples in flight are not fitted



def _gain_after_rest(n_off, seed, n_ramp=150):
    """Fitted gain a_n / a - 1 of sensor 1 after ``n_off`` ms on the support and the pre-charge's
    ``n_ramp`` ms, every current sample carrying the ADC's noise (config/sim.yaml: 5e-6 A^2)."""
    sigma = np.sqrt(5.0e-6)
    rng_off, rng_ramp = np.random.default_rng([seed, 1]), np.random.default_rng([seed, 2])
    cal = SupportCalibration(DESIGN, SupportConfig())
    for k in range(n_off + n_ramp):
        off = k < n_off
        i = 0.0 if off else 0.7 * cal.I_support * (k - n_off + 1) / n_ramp
        cal.add(k * 1e-3, i + sigma * (rng_off if off else rng_ramp).standard_normal(),
                hall_nonlinear(X_S, 0.0, 0.0, i, DESIGN), enabled=not off)
    assert cal.fits == 1
    return float(cal.gains[0, 0] / DESIGN.hall.a - 1.0)


def test_a_long_rest_does_not_bias_the_fit():
    """20 s on the support before the pre-charge: fitted at their noisy measured current, the
    20 000 coil-off samples would dilute the slope by n sigma^2 / S_ii = 0.42 % (enough to leave an
    LQG ball on the support); fitted at i = 0 the gain has no bias (mean of three noise seeds)."""
    errors = [_gain_after_rest(20000, seed) for seed in range(3)]
    assert abs(np.mean(errors)) < 0.1e-2, errors
    assert max(abs(e) for e in errors) < 0.2e-2, errors


def test_an_lqg_lift_off_after_a_long_rest_leaves_the_support():
    """The thesis' LQG, nominal plant, lift-off requested after 14 s with the coil off: the ball
    leaves the support during the ramp, and the law reaches LEVITATE (a graph test's lift-off that
    ended its ramp at 0.921 A against the 0.924 A needed, before the fit ignored the ADC noise)."""
    from maglev_bringup import offline
    t_req = 14.0
    sc = offline.OfflineScenario(name="rest", duration=t_req + 1.6, initial="support",
                                 controller={"levitation_law": "lqg"},
                                 events=[offline.Event(t_req, "levitate")])
    res = offline.run(sc, params=DESIGN, metrics=False)
    t, x = np.asarray(res.t), np.asarray(res.truth)[:, 0]
    lifted = t[(t > t_req) & (x < X_S - 0.1e-3)]
    assert lifted.size and lifted[0] - t_req < 0.5, lifted[:1]
    assert offline.MODE_LEVITATE in set(np.asarray(res.mode)[t > t_req].tolist())

def test_a_sensor_without_a_plausible_fit_keeps_the_plant_voltage():
    """h3 stuck at 0.9 V through the session: rejected, it keeps H13; the others are fitted."""
    truth = _truth(a=1.02)
    cal = SupportCalibration(DESIGN, SupportConfig())
    for k in range(400):
        i = 0.0 if k < 100 else 0.7 * cal.I_support * (k - 99) / 300
        h = hall_nonlinear(X_S, 0.0, 0.0, i, truth)
        h[2] = 0.9
        cal.add(k * 1e-3, i, h, enabled=k >= 100)
    assert cal.accepted.tolist() == [True, True, False, True]
    out = np.zeros(4)
    h = hall_nonlinear(0.0, 0.0, 0.0, DESIGN.plant.I_eq, truth)
    cal.deviations(DESIGN.plant.I_eq, h, out)
    assert out[2] == pytest.approx(h[2] - DESIGN.hall.H1[2], abs=1e-12)
    assert "h3" in cal.summary() and "rejected" in cal.summary()


@pytest.mark.parametrize("name, value, rule", [
    ("current_fraction", 1.2, "<= 0.95"), ("settle_time", 0.0, "> 0"), ("support_x", -1e-3, ">= 0.0"),
    ("min_off_samples", 1.5, "an integer"), ("enabled", "yes", "true or false")])
def test_bad_settings_name_the_value_and_the_rule(name, value, rule):
    with pytest.raises((ValueError, TypeError), match=rf"support_calibration\.{name} = .*expected .*{re.escape(rule)}"):
        ObserverConfig.from_mapping({f"support_calibration.{name}": value})


def test_the_observer_reads_its_settings_and_refuses_the_per_sensor_model():
    cfg = ObserverConfig.from_mapping({"support_calibration.current_fraction": 0.6,
                                       "support_calibration.enabled": True})
    assert cfg.support.current_fraction == 0.6
    with pytest.raises(ValueError, match="hall_model 'nonlinear_linearised'"):
        Observer(DESIGN, replace(cfg, hall_model="per_sensor"))
    assert Observer(DESIGN, replace(cfg, hall_model="per_sensor",
                                    support=replace(cfg.support, enabled=False))).support is None


def test_the_support_is_where_the_controller_and_the_simulator_put_it():
    """support_x is the rig's geometry: the estimator's equals the controller's and the sim's."""
    est = load_ros_parameters(config_path("estimator.yaml", "maglev_estimator"))
    ctl = load_ros_parameters(config_path("controller.yaml", "maglev_control"))
    sim = load_ros_parameters(config_path("sim.yaml", "maglev_sim"))
    assert est["support_calibration.support_x"] == ctl["support_x"] == sim["support_x"] == X_S


def _held_gap_offset(truth, enabled):
    from maglev_bringup import offline
    sc = offline.load_scenario("liftoff_landing")
    res = offline.run(sc, params=DESIGN, truth=truth, duration=4.0, controller={"levitation_law": "gap_integral"},
                      estimator={"support_calibration.enabled": enabled})
    t, x = np.asarray(res.t), np.asarray(res.truth)[:, 0]
    window = (t > 3.0) & (t < 4.0)
    return float(np.mean(x[window]))


def test_the_held_gap_survives_a_hall_gain_error_through_the_offline_loop():
    """Hall a +2 %: read through the design model the ball is held ~0.2 mm off its point; with
    the fit at the support it is held within 10 um (the thesis' sensors, SPEC section 3)."""
    truth = _truth(a=1.02)
    assert abs(_held_gap_offset(truth, False)) > 150e-6
    assert abs(_held_gap_offset(truth, True)) < 10e-6
