"""LQR design: Table 4.1 poles, discrete design with the one-sample delay."""

from pathlib import Path

import control
import numpy as np
import pytest

from maglev_control.design import (
    TABLE_4_1_LQR_POLES,
    ControllerWeights,
    controller_weights_from_dict,
    design_discrete_lqr,
    design_lqr,
    load_controller_weights,
)
from maglev_model import synthesis
from maglev_model.linear import linear_model
from maglev_model.params import load_params
from maglev_model.validation import ParameterError

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def params():
    return load_params(REPO / "config" / "plant.yaml")


@pytest.fixture(scope="module")
def weights():
    return load_controller_weights(REPO / "config" / "controller.yaml")


def test_weights_from_controller_yaml(weights):
    assert weights.q_diag == (50.0,) * 7 + (200.0, 200.0)  # (4.22), Table 4.1
    assert weights.r_diag == (1.0, 200.0, 200.0)
    assert weights.loop_period == 1e-3
    assert weights.plant_file == ""


def test_table_4_1_lqr_poles(params, weights):
    design = design_lqr(params, weights)
    matches = synthesis.match_poles(design.poles, TABLE_4_1_LQR_POLES)
    for ref, got, rel in matches:
        assert rel < 1e-2, f"{got} vs Table 4.1 {ref}"
    assert max(rel for *_, rel in matches) < 5e-3


def test_lqr_gain_formula(params, weights):
    design = design_lqr(params, weights)
    model = linear_model(params)
    np.testing.assert_allclose(design.K, np.linalg.solve(weights.R, model.B.T @ design.P), rtol=1e-9)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(model.A - model.B @ design.K)),
                               np.sort_complex(design.poles), rtol=1e-9)
    assert design.K.shape == (3, 9)


def test_discrete_lqr_with_delay(params, weights):
    d = design_discrete_lqr(params, weights, 1e-3, delay=1)
    assert d.K.shape == (3, 12) and d.Kx.shape == (3, 9) and d.Ku.shape == (3, 3)
    assert np.max(np.abs(d.poles)) < 1.0
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(d.Aa - d.Ba @ d.K)),
                               np.sort_complex(d.poles), atol=1e-9)
    # the slow (levitation/vibration) poles are those of the continuous design
    cont = design_lqr(params, weights).poles
    slow = [p for p in cont if abs(p) < 200]
    for ref, got, rel in synthesis.match_poles(d.poles_s, slow):
        assert rel < 2e-2, (ref, got)


def test_discrete_law_stabilises_the_delayed_plant(params, weights):
    """Simulate x_{k+1} = Ad x_k + Bd c_{k-1}, c_k = -Kx x_k - Ku c_{k-1}."""
    d = design_discrete_lqr(params, weights, 1e-3, delay=1)
    x = np.zeros(9)
    x[0] = 1e-3  # 1 mm off
    c_prev = np.zeros(3)
    for _ in range(3000):
        c = -d.Kx @ x - d.Ku @ c_prev
        x = d.Ad @ x + d.Bd @ c_prev
        c_prev = c
    assert abs(x[0]) < 1e-8


def test_no_delay_equals_dlqr(params, weights):
    d = design_discrete_lqr(params, weights, 1e-3, delay=0, cost="euler")
    K, _, _ = control.dlqr(d.Ad, d.Bd, weights.Q * 1e-3, weights.R * 1e-3)
    np.testing.assert_allclose(d.K, K, rtol=1e-8)


@pytest.mark.parametrize("dt", [1e-4, 1e-3])
def test_sampled_and_euler_costs_agree_for_small_periods(params, weights, dt):
    a = design_discrete_lqr(params, weights, dt, cost="sampled")
    b = design_discrete_lqr(params, weights, dt, cost="euler")
    slow_a = sorted(p for p in a.poles_s if abs(p) < 200)
    for ref, got, rel in synthesis.match_poles(b.poles_s, slow_a):
        assert rel < 1e-2


@pytest.mark.parametrize("kind", ["continuous", "discrete"])
def test_design_is_stable(params, weights, kind):
    if kind == "continuous":
        assert np.all(design_lqr(params, weights).poles.real < 0)
    else:
        assert np.all(np.abs(design_discrete_lqr(params, weights).poles) < 1)


def test_sampled_state_cost_is_the_integral(params, weights):
    model = linear_model(params)
    dt = 1e-3
    Qa = synthesis.sampled_state_cost(model.A, model.B, weights.Q, dt, delay=1)
    rng = np.random.default_rng(3)
    xi = rng.normal(size=12) * [1e-3, 1e-2, 1e-3, 1e-2, 1e-3, 1e-2, 1e-2, 1e-2, 1e-2, 0.1, 0.01, 0.01]
    from scipy.integrate import solve_ivp

    def rhs(t, s):
        x = s[:9]
        return np.concatenate([model.A @ x + model.B @ xi[9:], [x @ weights.Q @ x]])

    sol = solve_ivp(rhs, (0, dt), np.concatenate([xi[:9], [0.0]]), rtol=1e-11, atol=1e-16)
    assert xi @ Qa @ xi == pytest.approx(sol.y[-1, -1], rel=1e-6)


def test_weight_validation():
    with pytest.raises(ParameterError, match=r"^lqr\.q_diag = .*: expected an array of shape \(9\)"):
        controller_weights_from_dict({"lqr.q_diag": [1.0] * 8, "lqr.r_diag": [1.0] * 3})
    with pytest.raises(ParameterError, match=r"^lqr\.r_diag = .*> 0"):
        ControllerWeights(q_diag=[1.0] * 9, r_diag=[1.0, 0.0, 1.0])
    with pytest.raises(ParameterError, match=r"^lqr\.r_diag = <missing>"):
        controller_weights_from_dict({"lqr.q_diag": [1.0] * 9})
    with pytest.raises(ParameterError, match=r"^loop_period = 0\.0"):
        ControllerWeights(q_diag=[1.0] * 9, r_diag=[1.0] * 3, loop_period=0.0)
