"""Kalman design: Table 4.1 observer poles, discrete filter vs predictor gain."""

from pathlib import Path

import control
import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from maglev_estimator.design import (
    TABLE_4_1_OBSERVER_POLES,
    EstimatorWeights,
    design_discrete_kalman,
    design_observer,
    estimator_weights_from_dict,
    load_estimator_weights,
    process_noise_covariance,
)
from maglev_model import synthesis
from maglev_model.linear import linear_model
from maglev_model.params import load_params
from maglev_model.signals import State
from maglev_model.validation import ParameterError

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def params():
    return load_params(REPO / "config" / "plant.yaml")


@pytest.fixture(scope="module")
def weights():
    return load_estimator_weights(REPO / "config" / "estimator.yaml")


def test_weights_from_estimator_yaml(weights):
    assert weights.q_diag == (1e-3, 1.0, 1e-3, 1.0, 1e-3, 1.0, 100.0, 100.0, 100.0)
    assert weights.r_diag == (5e-6,) * 7
    assert weights.hall_model == "nonlinear_linearised"
    assert weights.q_discretisation == "van_loan"
    assert weights.loop_period == 1e-3


def test_table_4_1_observer_poles(params, weights):
    design = design_observer(params, weights)
    matches = synthesis.match_poles(design.poles, TABLE_4_1_OBSERVER_POLES)
    for ref, got, rel in matches:
        assert rel < 1e-2, f"{got} vs Table 4.1 {ref}"
    fastest = min(design.poles.real)
    assert fastest == pytest.approx(-15071, rel=2e-3)  # printed -1.50e4 (SPEC section 7)


def test_observer_poles_need_noise_on_every_state(params, weights):
    """G = I is what reproduces Table 4.1; noise only through B_p does not."""
    model = linear_model(params)
    _, _, poles_b = synthesis.kalman_continuous(model.A, model.C, np.eye(3), weights.R, G=model.B)
    matches = synthesis.match_poles(poles_b, TABLE_4_1_OBSERVER_POLES)
    assert max(rel for *_, rel in matches) > 0.05


def test_observer_gain_formula(params, weights):
    d = design_observer(params, weights)
    model = linear_model(params)
    np.testing.assert_allclose(d.K, d.P @ model.C.T @ np.linalg.inv(weights.R), rtol=1e-8)
    residual = model.A @ d.P + d.P @ model.A.T - d.K @ weights.R @ d.K.T + weights.Q
    assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(weights.Q))


def test_filter_gain_vs_predictor_gain(params, weights):
    d = design_discrete_kalman(params, weights, 1e-3)
    Ad, C = d.model.Ad, d.model.C
    L, P, E = control.dlqe(Ad, np.eye(9), C, d.kalman.Qd, d.kalman.Rd)
    np.testing.assert_allclose(Ad @ d.M, L, rtol=1e-6, atol=1e-9 * np.max(np.abs(L)))
    np.testing.assert_allclose(d.L, L, rtol=1e-6, atol=1e-9 * np.max(np.abs(L)))
    np.testing.assert_allclose(d.kalman.P_prior, P, rtol=1e-6, atol=1e-12 * np.max(np.abs(P)))
    # the filter gain is NOT the predictor gain
    assert not np.allclose(d.M, L, rtol=1e-2)
    # a-posteriori covariance (I - M C) P
    np.testing.assert_allclose(d.kalman.P_post, (np.eye(9) - d.M @ C) @ d.kalman.P_prior,
                               rtol=1e-6, atol=1e-9 * np.max(np.abs(d.kalman.P_post)))
    assert np.all(np.abs(d.poles) < 1)


def test_predicted_errors_at_1khz(params, weights):
    d = design_discrete_kalman(params, weights, 1e-3)
    sigma = d.sigma_post
    assert sigma[State.X] == pytest.approx(31e-6, rel=3e-2)
    assert sigma[State.Y] == pytest.approx(33e-6, rel=3e-2)
    assert sigma[State.Z] == pytest.approx(33e-6, rel=3e-2)
    assert np.all(d.sigma_prior >= sigma - 1e-15)


def test_slowest_discrete_pole_matches_continuous(params, weights):
    d = design_discrete_kalman(params, weights, 1e-3)
    slow = max(abs(d.poles))
    assert slow == pytest.approx(np.exp(-31.6e-3), rel=1e-3)


def test_van_loan_is_the_integral(params, weights):
    model = linear_model(params)
    dt = 1e-3
    Qd = process_noise_covariance(model.A, weights.Q, dt, "van_loan")
    ref, _ = quad_vec(lambda s: expm(model.A * s) @ weights.Q @ expm(model.A.T * s), 0, dt, epsrel=1e-10)
    np.testing.assert_allclose(Qd, ref, rtol=1e-7, atol=1e-12 * np.max(np.abs(ref)))
    euler = process_noise_covariance(model.A, weights.Q, dt, "euler")
    # Q dt is close for the slow states, but not where 1/T = 1000 ~ 1/dt: the slider
    # velocities decay within the period and their noise drives y_dot, z_dot
    slow = [State.X, State.X_DOT, State.Y, State.Z]
    np.testing.assert_allclose(np.diag(Qd)[slow], np.diag(euler)[slow], rtol=5e-2)
    assert Qd[State.Y_DOT, State.Y_DOT] > 10 * euler[State.Y_DOT, State.Y_DOT]


@pytest.mark.parametrize("method", ["van_loan", "euler"])
def test_discretisations_predict_similar_errors(params, weights, method):
    w = EstimatorWeights(q_diag=weights.q_diag, r_diag=weights.r_diag, q_discretisation=method)
    sigma = design_discrete_kalman(params, w, 1e-3).sigma_post
    assert sigma[State.X] == pytest.approx(31e-6, rel=3e-2)


def test_per_sensor_hall_model(params, weights):
    w = EstimatorWeights(q_diag=weights.q_diag, r_diag=weights.r_diag, hall_model="per_sensor")
    assert np.all(design_observer(params, w).poles.real < 0)
    assert np.all(np.abs(design_discrete_kalman(params, w).poles) < 1)


def test_weight_validation():
    with pytest.raises(ParameterError, match=r"^kalman\.r_diag = .*shape \(7\)"):
        estimator_weights_from_dict({"kalman.q_diag": [1.0] * 9, "kalman.r_diag": [5e-6] * 5})
    with pytest.raises(ParameterError, match=r"^kalman\.q_discretisation = 'exact'"):
        EstimatorWeights(q_diag=[1.0] * 9, r_diag=[1.0] * 7, q_discretisation="exact")
    with pytest.raises(ParameterError, match=r"^kalman\.q_diag = .*>= 0"):
        EstimatorWeights(q_diag=[-1.0] + [1.0] * 8, r_diag=[1.0] * 7)
