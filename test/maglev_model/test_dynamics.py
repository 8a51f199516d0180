"""Non-linear dynamics (2.14)-(2.23): equilibrium, Jacobian = A_p/B_p, extras."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from maglev_model.dynamics import (
    constants,
    derivative,
    equilibrium_input,
    equilibrium_state,
    from_linear_state,
    horizontal_forces,
    magnetic_force,
    numerical_jacobian,
    to_linear_state,
)
from maglev_model.linear import input_matrix, state_matrix
from maglev_model.params import MechanicsOptions, load_params
from maglev_model.signals import N_NL_STATES, NLState, State

PLANT_YAML = Path(__file__).resolve().parents[2] / "config" / "plant.yaml"

OPTIONS = [
    MechanicsOptions(),
    MechanicsOptions(horizontal_model="saturating"),
    MechanicsOptions(magnetic_coupling=True),
    MechanicsOptions(horizontal_model="saturating", saturation_length=5e-3, magnetic_coupling=True),
]


@pytest.fixture(scope="module")
def params():
    return load_params(PLANT_YAML)


@pytest.mark.parametrize("options", OPTIONS)
def test_equilibrium_is_exact(params, options):
    ds = derivative(0.0, equilibrium_state(params), equilibrium_input(params), params, options=options)
    assert ds.shape == (N_NL_STATES,)
    assert np.max(np.abs(ds)) < 1e-12


def test_magnetic_force_at_equilibrium_is_weight(params):
    assert magnetic_force(0.0, params.plant.I_eq, params) == pytest.approx(params.plant.m * params.plant.g, rel=1e-12)


@pytest.mark.parametrize("options", OPTIONS)
def test_jacobian_equals_linear_model(params, options):
    A_num, B_num = numerical_jacobian(params, options)
    A, B = state_matrix(params), input_matrix(params)
    scale_a = np.maximum(np.abs(A), 1.0)
    assert np.max(np.abs(A_num - A) / scale_a) < 1e-6
    assert np.max(np.abs(B_num - B) / np.maximum(np.abs(B), 1.0)) < 1e-6
    # the coupling entries the thesis neglects really are zero at the equilibrium
    assert A_num[State.X_DOT, State.Y] == pytest.approx(0.0, abs=1e-6)
    assert A_num[State.Y_DOT, State.X] == pytest.approx(0.0, abs=1e-6)


def test_jacobian_sign_conventions(params):
    A_num, _ = numerical_jacobian(params)
    # x down: more gap -> less pull -> accelerates further down (unstable)
    assert A_num[State.X_DOT, State.X] > 0
    # more current -> more upward pull -> negative (downward-positive) acceleration
    assert A_num[State.X_DOT, State.I] == pytest.approx(params.plant.k_i / params.plant.m, rel=1e-6)
    # resistance term is -R/L1 (SPEC erratum of (2.34))
    assert A_num[State.I, State.I] == pytest.approx(-params.plant.R / params.plant.L1, rel=1e-6)


def test_vectorised_matches_columns(params):
    rng = np.random.default_rng(1)
    s0 = equilibrium_state(params)[:, None]
    states = s0 + rng.normal(scale=[1e-3, 1e-2, 2e-3, 1e-2, 2e-3, 1e-2, 0.05, 1e-2, 1e-2, 1e-2, 1e-2], size=(5, 11)).T
    inputs = equilibrium_input(params)[:, None] + rng.normal(scale=0.1, size=(3, 5))
    force = rng.normal(scale=0.05, size=(3, 5))
    opt = OPTIONS[-1]
    batch = derivative(0.0, states, inputs, params, force, options=opt)
    assert batch.shape == (11, 5)
    for n in range(5):
        single = derivative(0.0, states[:, n], inputs[:, n], params, force[:, n], options=opt)
        np.testing.assert_allclose(batch[:, n], single, rtol=1e-13, atol=1e-15)


def test_free_fall_without_current(params):
    s = equilibrium_state(params)
    s[NLState.I] = 0.0
    ds = derivative(0.0, s, [0.0, 0.0, 0.0], params)
    assert ds[NLState.X_DOT] == pytest.approx(params.plant.g)  # falls downward (+x)


def test_external_force_and_slider(params):
    p = params.plant
    ds = derivative(0.0, equilibrium_state(params), equilibrium_input(params) + [0, 0.1, 0], params,
                    force=(0.01, 0.0, 0.02))
    assert ds[NLState.X_DOT] == pytest.approx(0.01 / p.m)
    assert ds[NLState.YS_DOT] == pytest.approx(0.1 / p.T)  # first-order lag (2.23)
    assert ds[NLState.Y_DOT] == pytest.approx(-0.1 / p.T)  # reaction of the slider acceleration (2.15)
    assert ds[NLState.Z_DOT] == pytest.approx(0.02 / p.m)
    assert ds[NLState.YS] == 0.0


def test_motional_emf(params):
    p = params.plant
    s = equilibrium_state(params)
    s[NLState.X_DOT] = 0.01
    ds = derivative(0.0, s, equilibrium_input(params), params)
    assert ds[NLState.I] == pytest.approx(p.k_v * 0.01 / p.L1, rel=1e-12)


def test_saturating_horizontal_force(params):
    k_y = params.plant.k_y
    sat = MechanicsOptions(horizontal_model="saturating", saturation_length=10e-3)
    for y in (1e-5, 3e-3, 6e-3):
        f_lin = horizontal_forces(y, 0.0, params)[0]
        f_sat = horizontal_forces(y, 0.0, params, sat)[0]
        assert f_lin == pytest.approx(-k_y * y)
        assert -k_y * y <= f_sat < 0  # restoring and softer
    assert horizontal_forces(3e-3, 0.0, params, sat)[0] / (-k_y * 3e-3) == pytest.approx(np.exp(-0.045))
    ys = np.linspace(0, 30e-3, 3001)
    f = horizontal_forces(ys, 0.0 * ys, params, sat)[0]
    assert ys[np.argmin(f)] == pytest.approx(10e-3, abs=2e-5)  # peak at y = w
    # conservative: F_y = -dV/dy with V = W (1 - exp(-q/2W))
    c = constants(params, sat)
    V = c.W * (1 - np.exp(-(c.k_y * ys**2) / (2 * c.W)))
    np.testing.assert_allclose(f[1:-1], -np.gradient(V, ys)[1:-1], rtol=1e-3, atol=1e-9)


def test_magnetic_coupling_is_small_and_consistent(params):
    p = params.plant
    coup = MechanicsOptions(magnetic_coupling=True)
    f_y, _, f_c = horizontal_forces(3e-3, 0.0, params, coup)
    assert f_y == pytest.approx(-p.k_y * 3e-3)  # unchanged at the operating point
    assert 0 < f_c < 0.02 * p.m * p.g  # lift loss below 2 % of the weight at 3 mm
    assert f_c == pytest.approx(0.5 * p.k_y * 9e-6 / p.X)
    # stiffness scales with the magnetic energy: double the current, 4x the force
    f_y2 = horizontal_forces(3e-3, 0.0, params, coup, i=2 * p.I_eq)[0]
    assert f_y2 == pytest.approx(4 * f_y)


def test_linear_state_round_trip(params):
    xp = np.arange(1.0, 10.0) * 1e-3
    s = from_linear_state(xp, params, ys=0.1, zs=-0.2)
    assert s[NLState.I] == pytest.approx(params.plant.I_eq + xp[State.I])
    assert (s[NLState.YS], s[NLState.ZS]) == (0.1, -0.2)
    np.testing.assert_allclose(to_linear_state(s, params), xp)


def test_params_mechanics_used_by_default(params):
    sat = dataclasses.replace(params, mechanics=MechanicsOptions(horizontal_model="saturating"))
    s = equilibrium_state(params)
    s[NLState.Y] = 5e-3
    u = equilibrium_input(params)
    assert derivative(0, s, u, sat)[NLState.Y_DOT] > derivative(0, s, u, params)[NLState.Y_DOT]
