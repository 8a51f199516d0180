"""Hall models: (3.16), its linearisation (3.23), per-sensor (6.1)."""

import dataclasses
from pathlib import Path

import math

import numpy as np
import pytest

from maglev_model.hall import (
    SIGN_Y,
    SIGN_Z,
    hall_gains,
    hall_nonlinear,
    hall_per_sensor,
    hall_rows,
    hall_steady_voltages,
    hall_voltages,
)
from maglev_model.dynamics import equilibrium_state
from maglev_model.params import load_params
from maglev_model.signals import State
from maglev_model.validation import ParameterError

PLANT_YAML = Path(__file__).resolve().parents[2] / "config" / "plant.yaml"


@pytest.fixture(scope="module")
def params():
    return load_params(PLANT_YAML)


def test_gains_match_table_3_3(params):
    k1, k2, k3, k4 = hall_gains(params)
    assert k1 == pytest.approx(-119.6, rel=2e-3)
    assert k2 == pytest.approx(33.87, rel=2e-3)
    assert k3 == pytest.approx(33.87, rel=2e-3)  # erratum: Table 3.3 prints 338.7
    assert k3 == k2  # q = r
    assert k4 == pytest.approx(1.568, rel=1e-3)


def test_gains_at_table_current(params):
    k1, k2, _, _ = hall_gains(params, current=params.plant.I1)
    assert k1 == pytest.approx(-119.52, abs=0.01)
    assert k2 == pytest.approx(33.86, abs=0.01)


def test_signs_of_3_16(params):
    s = equilibrium_state(params)
    base = hall_voltages(s, params)
    s[2] = 1e-3  # y
    dy = hall_voltages(s, params) - base
    np.testing.assert_array_equal(np.sign(dy), [-1, -1, 1, 1])
    s[2], s[4] = 0.0, 1e-3  # z
    dz = hall_voltages(s, params) - base
    np.testing.assert_array_equal(np.sign(dz), [1, -1, 1, -1])


def test_rows_are_the_jacobian_of_the_nonlinear_model(params):
    I = params.plant.I_eq
    h = 1e-7
    J = np.zeros((4, 4))
    for col, (dx, dy, dz, di) in enumerate(np.eye(4) * h):
        plus = hall_nonlinear(dx, dy, dz, I + di, params)
        minus = hall_nonlinear(-dx, -dy, -dz, I - di, params)
        J[:, col] = (plus - minus) / (2 * h)
    rows = hall_rows(params)
    assert rows.shape == (4, 9)
    np.testing.assert_allclose(rows[:, [State.X, State.Y, State.Z, State.I]], J, rtol=1e-6)
    assert not np.allclose(rows[2], rows[3])  # h3 differs from h4 (erratum of (3.24))


def test_steady_voltage_of_the_model(params):
    H = hall_steady_voltages(params, "model")
    hp, pl = params.hall, params.plant
    # (3.21) by hand at the equilibrium current I_eq = X sqrt(m g / k) (not the printed I1)
    I_eq = (pl.X0 + pl.X1) * math.sqrt(pl.m * pl.g / pl.k)
    assert pl.I_eq == pytest.approx(I_eq, rel=1e-12)
    by_hand = (hp.a * I_eq + hp.b) * (hp.p / pl.X1 + hp.s)
    np.testing.assert_allclose(H, by_hand, rtol=1e-12)
    assert by_hand == pytest.approx(1.2487, abs=1e-4)
    # I1 = 0.764 A would give 1.2471 V: 1.6 mV lower, 20 times the tolerance above
    at_i1 = (hp.a * 0.764 + hp.b) * (hp.p / pl.X1 + hp.s)
    assert abs(by_hand - at_i1) > 1.5e-3
    # (3.21) is within 0.7 % of the measured Table 3.3 voltages (1.247-1.257 V: h1 is 0.66 % off)
    np.testing.assert_allclose(H, hall_steady_voltages(params, "table_3_3"), rtol=7e-3)
    np.testing.assert_array_equal(hall_steady_voltages(params, "table_6_3"), [1.2398, 1.3017, 1.2507, 1.2320])


def test_per_sensor_model(params):
    np.testing.assert_array_equal(hall_per_sensor(0, 0, 0, 0, params), [1.2398, 1.3017, 1.2507, 1.2320])
    np.testing.assert_array_equal(hall_per_sensor(0, 0, 0, 0, params, "table_6_2"), [1.1766, 1.2339, 1.1971, 1.1767])
    rows = hall_rows(params, "per_sensor")
    h = hall_per_sensor(1e-3, 2e-3, -1e-3, 0.01, params) - hall_per_sensor(0, 0, 0, 0, params)
    np.testing.assert_allclose(h, rows[:, [State.X, State.Y, State.Z, State.I]] @ [1e-3, 2e-3, -1e-3, 0.01])
    # mapped to this frame, Table 6.1 has the y/z signs of (3.23) for every sensor
    np.testing.assert_array_equal(np.sign(rows[:, State.Y]), SIGN_Y)
    np.testing.assert_array_equal(np.sign(rows[:, State.Z]), SIGN_Z)
    np.testing.assert_allclose(rows[:, State.X], [-113.67, -124.86, -103.01, -112.80])
    np.testing.assert_allclose(rows[:, State.I], [1.5283, 1.5403, 1.5186, 1.5251])
    # the per-sensor gains are the same size as the Chapter 3 ones
    np.testing.assert_allclose(np.abs(rows), np.abs(hall_rows(params)), rtol=0.4)


def test_per_sensor_as_printed(params):
    printed = dataclasses.replace(params, hall=dataclasses.replace(params.hall, per_sensor_yz_sign=1.0))
    rows = hall_rows(printed, "per_sensor")
    np.testing.assert_allclose(rows[:, State.Y], [21.337, 24.774, -33.994, -33.926])
    np.testing.assert_allclose(rows[:, State.Z], [-37.622, 24.310, -32.987, 23.538])


def test_vectorised(params):
    x = np.linspace(-1e-3, 1e-3, 7)
    out = hall_nonlinear(x, 0 * x, 0 * x, 0 * x + 0.7, params)
    assert out.shape == (4, 7)
    assert np.all(np.diff(out[0]) < 0)  # larger gap (x down) -> lower flux


def test_unknown_model(params):
    with pytest.raises(ParameterError, match="hall_model = 'three_sensor'"):
        hall_rows(params, "three_sensor")
