"""Linear model (2.39)/(3.24): poles, PBH, discretisation, input delay."""

from pathlib import Path

import control
import numpy as np
import pytest

from maglev_model.linear import (
    augment_input_delay,
    augment_output_delay,
    discretize,
    discretize_matrices,
    linear_model,
    pbh_controllable,
    pbh_observable,
)
from maglev_model.params import load_params
from maglev_model.signals import INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES, Input, Output, State
from maglev_model.validation import ParameterError

PLANT_YAML = Path(__file__).resolve().parents[2] / "config" / "plant.yaml"
HALL_MODELS = ("nonlinear_linearised", "per_sensor")


@pytest.fixture(scope="module")
def params():
    return load_params(PLANT_YAML)


@pytest.fixture(scope="module")
def model(params):
    return linear_model(params)


def test_shapes_names_read_only(model):
    assert model.A.shape == (9, 9) and model.B.shape == (9, 3)
    assert model.C.shape == (7, 9) and model.D.shape == (7, 3)
    assert model.state_names == STATE_NAMES and model.input_names == INPUT_NAMES
    assert model.output_names == OUTPUT_NAMES
    with pytest.raises(ValueError):
        model.A[0, 0] = 1.0


def test_b_p_as_printed(params, model):
    p = params.plant
    B = np.zeros((9, 3))
    B[3, 1], B[5, 2], B[6, 0], B[7, 1], B[8, 2] = -1 / p.T, -1 / p.T, 1 / p.L1, 1 / p.T, 1 / p.T
    np.testing.assert_array_equal(model.B, B)


def test_output_rows(model):
    assert model.C[Output.I, State.I] == 1.0
    assert model.C[Output.YS_DOT, State.YS_DOT] == 1.0
    assert model.C[Output.ZS_DOT, State.ZS_DOT] == 1.0


def test_open_loop_unstable_pole(params, model):
    poles = np.linalg.eigvals(model.A)
    unstable = poles[poles.real > 0]
    assert len(unstable) == 1
    assert unstable[0].real == pytest.approx(50.7, rel=3e-3)  # voltage input, coupled x-x'-i
    # the 3x3 vertical subsystem alone gives the same pole
    v = [State.X, State.X_DOT, State.I]
    sub = np.linalg.eigvals(model.A[np.ix_(v, v)])
    assert max(sub.real) == pytest.approx(unstable[0].real, rel=1e-9)
    # with the current held: exp(sqrt(k_x/m) t), 52.1 (51.97 with the printed k_x = 172)
    p = params.plant
    assert np.sqrt(p.k_x / p.m) == pytest.approx(52.1, rel=3e-3)
    assert np.sqrt(172.0 / p.m) == pytest.approx(51.97, rel=1e-3)


def test_horizontal_and_slider_poles(model):
    poles = np.linalg.eigvals(model.A)
    osc = poles[np.abs(poles.imag) > 10]
    assert len(osc) == 4  # y and z pairs
    np.testing.assert_allclose(osc.real, -0.063, rtol=1e-2)
    np.testing.assert_allclose(np.abs(osc.imag), 15.70, rtol=1e-3)
    assert np.sum(np.isclose(poles, -1000.0)) == 2  # sliders, 1/T


@pytest.mark.parametrize("hall_model", HALL_MODELS)
def test_pbh_full_rank(model, params, hall_model):
    m = linear_model(params, hall_model)
    ok_c, c = pbh_controllable(m.A, m.B)
    ok_o, o = pbh_observable(m.A, m.C)
    assert ok_c and c.rank == 9
    assert ok_o and o.rank == 9
    assert c.min_ratio > 1e-6 and o.min_ratio > 1e-6
    # the naive Kalman rank test fails numerically here (SPEC erratum)
    assert c.kalman_rank < 9


def test_pbh_detects_loss(model):
    ok, res = pbh_controllable(model.A, model.B[:, [Input.E, Input.UZ]])  # no y slider
    assert not ok and res.rank < 9
    C = model.C.copy()
    C[1:5, State.Y] = 0.0  # Hall elements blind to y
    ok, res = pbh_observable(model.A, C)
    assert not ok and res.rank < 9


@pytest.mark.parametrize("dt", [1e-4, 1e-3])
def test_zoh_discretisation(model, dt):
    disc = discretize(model, dt)
    assert disc.dt == dt and disc.C is model.C
    z = np.linalg.eigvals(disc.Ad)
    s = np.linalg.eigvals(model.A)
    for pole in np.exp(s * dt):
        assert np.min(np.abs(z - pole)) < 1e-9
    ref = control.c2d(control.ss(model.A, model.B, model.C, model.D), dt, method="zoh")
    np.testing.assert_allclose(disc.Ad, ref.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(disc.Bd, ref.B, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("kind", ["continuous", "discrete"])
def test_step_of_slider_velocity(params, model, kind):
    """Both forms give ys_dot(t) = 1 - exp(-t/T) for a unit uy step, (2.23)."""
    T = params.plant.T
    t_end = 5e-3
    if kind == "continuous":
        sys = control.ss(model.A, model.B, model.C, model.D)
        t = np.linspace(0, t_end, 51)
        resp = control.forced_response(sys, t, np.vstack([0 * t, 1 + 0 * t, 0 * t]))
        y = resp.outputs[Output.YS_DOT]
    else:
        dt = 1e-4
        disc = discretize(model, dt)
        x = np.zeros(9)
        t = np.arange(51) * dt
        y = []
        for _ in t:
            y.append(model.C[Output.YS_DOT] @ x)
            x = disc.Ad @ x + disc.Bd @ [0.0, 1.0, 0.0]
        y = np.array(y)
    np.testing.assert_allclose(y, 1 - np.exp(-t / T), atol=1e-6)


def test_discretize_rejects_bad_period(model):
    with pytest.raises(ParameterError, match=r"^period = -0\.001: expected a finite value > 0 \(s\)"):
        discretize(model, -1e-3)
    with pytest.raises(ParameterError, match="hall_model"):
        linear_model(load_params(PLANT_YAML), "bogus")


def test_input_delay_one_sample(model):
    Ad, Bd = discretize_matrices(model.A, model.B, 1e-3)
    Aa, Ba = augment_input_delay(Ad, Bd, 1)
    assert Aa.shape == (12, 12) and Ba.shape == (12, 3)
    np.testing.assert_array_equal(Aa[:9, :9], Ad)
    np.testing.assert_array_equal(Aa[:9, 9:], Bd)
    np.testing.assert_array_equal(Aa[9:, :], 0)
    np.testing.assert_array_equal(Ba[9:], np.eye(3))
    np.testing.assert_array_equal(Ba[:9], 0)


@pytest.mark.parametrize("n", [0, 1, 3])
def test_input_delay_shifts_the_response(model, n):
    Ad, Bd = discretize_matrices(model.A, model.B, 1e-3)
    Aa, Ba = augment_input_delay(Ad, Bd, n)
    Ca = augment_output_delay(model.C, 3, n)
    rng = np.random.default_rng(0)
    commands = rng.normal(size=(20, 3))
    x = np.zeros(9)
    undelayed = []
    for k in range(20):
        undelayed.append(model.C @ x)
        x = Ad @ x + Bd @ commands[k]
    z = np.zeros(9 + 3 * n)
    delayed = []
    for k in range(20):
        delayed.append(Ca @ z)
        z = Aa @ z + Ba @ commands[k]
    undelayed, delayed = np.array(undelayed), np.array(delayed)
    np.testing.assert_allclose(delayed[n:], undelayed[: 20 - n], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(delayed[: n + 1], 0)
