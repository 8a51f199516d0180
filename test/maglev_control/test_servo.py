"""2-DOF integral optimal servo (SPEC section 8, (5.23)-(5.44)) in the linear model."""

import dataclasses

import numpy as np
import pytest

from maglev_control.servo import (
    MODES,
    AxisServo,
    ServoWeights,
    axis_matrices,
    design_servo,
    simulate_axis,
)
from maglev_control.trajectory import plan_profile
from maglev_model.params import default_params
from maglev_model.validation import ParameterError

DT = 1e-3
SETTLE = 2.5


@pytest.fixture(scope="module")
def params():
    return default_params()


@pytest.fixture(scope="module")
def design(params):
    return design_servo(params, DT)


def _swing(t, y, end):
    sel = (t >= end + 0.5 - 1e-9) & (t <= end + 2.5 + 1e-9)
    part = y[sel]
    return float(np.max(np.abs(part - part.mean())))


def _run(design, mode, period=0.4, distance=0.25, speed=0.225, **kw):
    prof = plan_profile(distance, speed, period)
    n = int(round((prof.duration + SETTLE) / DT)) + 1
    t = np.arange(n) * DT
    out = simulate_axis(design, mode, prof.velocity(t), **kw)
    return prof, t, out


def test_axis_model_is_spec_section_5(params):
    A, B, C = axis_matrices(params, "y")
    p = params.plant
    assert np.allclose(A, [[0, 1, 0], [-p.k_y / p.m, -p.c_y / p.m, 1 / p.T], [0, 0, -1 / p.T]])
    assert np.allclose(B.ravel(), [0, -1 / p.T, 1 / p.T])
    assert np.allclose(C, [[0, 0, 1]])
    with pytest.raises(ParameterError, match="axis"):
        axis_matrices(params, "x")


def test_continuous_design_matches_source(design):
    c = design.continuous
    A, B, C = c.A, c.B, c.C
    # H0, F1, F2 from F0 exactly as (5.30), (5.35), (5.40) with R_f^-1
    Acl = A - B @ c.F0
    assert c.H0 == pytest.approx(-1.0 / (C @ np.linalg.inv(Acl) @ B)[0, 0])
    assert np.allclose(c.F1, C @ np.linalg.inv(Acl))
    assert c.F2 == pytest.approx(-(B.T @ c.F1.T)[0, 0] / 200.0)
    # horizontal LQR poles as Table 4.1 (-2.58 +- 15.0j)
    slow = sorted(c.poles, key=abs)[0]
    assert abs(slow.real + 2.58) < 0.03 and abs(abs(slow.imag) - 15.0) < 0.15
    # the added closed-loop pole of the 2-DOF servo at W = 1000: about -2.5 rad/s
    assert c.added_pole == pytest.approx(-2.5, rel=0.02)
    # ... and it really is an eigenvalue of the continuous 2-DOF loop [x; w]
    K = np.hstack([-c.F0 + c.F2 * c.W * c.F1, [[c.F2 * c.W]]])
    Aw = np.block([[A, np.zeros((3, 1))], [-C, np.zeros((1, 1))]])
    Bw = np.vstack([B, [[0.0]]])
    eig = np.linalg.eigvals(Aw + Bw @ K)
    assert np.min(np.abs(eig - c.added_pole)) < 1e-6
    for p in c.poles:
        assert np.min(np.abs(eig - p)) < 1e-6 * max(1.0, abs(p))


def test_discrete_design(design):
    d, c = design.discrete, design.continuous
    # discrete optimal-servo slow poles equal the continuous ones mapped (cost sampled exactly)
    slow_d = sorted(d.poles_s, key=abs)[0]
    slow_c = sorted(c.poles, key=abs)[0]
    assert abs(slow_d.real - slow_c.real) < 0.01 and abs(abs(slow_d.imag) - abs(slow_c.imag)) < 0.01
    assert d.added_pole_s == pytest.approx(c.added_pole, rel=1e-9)
    assert np.all(np.abs(d.poles) < 1.0)
    # unit DC gain r -> ys' through the delayed loop
    Acl = d.Phi - d.Gam @ d.F0
    dc = d.Cx @ np.linalg.solve(np.eye(4) - Acl, d.Gam) * d.H0
    assert dc[0, 0] == pytest.approx(1.0, rel=1e-12)
    # F1d (Acl - I) = dt Cx: the identity that keeps the bracket at zero
    assert np.allclose(d.F1 @ (Acl - np.eye(4)), DT * d.Cx, atol=1e-15)
    # the closed 2-DOF loop [xi; w] has the optimal-servo poles plus exp(s_w dt)
    K = np.hstack([-d.F0 + d.Kw * d.F1, [[d.Kw]]])
    Phi = np.block([[d.Phi, np.zeros((4, 1))], [-DT * d.Cx, np.ones((1, 1))]])
    Gam = np.vstack([d.Gam, [[0.0]]])
    eig = np.linalg.eigvals(Phi + Gam @ K)
    assert np.min(np.abs(eig - np.exp(-2.5 * DT))) < 1e-4
    report = design.report()
    assert report["continuous"]["added_pole"] == pytest.approx(-2.5, rel=0.02)
    assert report["discrete"]["dt"] == DT


def test_weights_validation():
    with pytest.raises(ParameterError, match="servo.r"):
        ServoWeights(r=0.0)
    with pytest.raises(ParameterError, match="servo.w"):
        ServoWeights(w=-1.0)
    with pytest.raises(ParameterError, match="servo.q"):
        ServoWeights(q=(1.0, -1.0, 1.0))


def test_mode_validation(design):
    with pytest.raises(ParameterError, match="servo.mode"):
        AxisServo(design, "pid")


def test_matched_period_2dof(design):
    prof, t, out = _run(design, "2dof")
    end = prof.duration
    swing = _swing(t, out["y"], end)
    assert swing <= 1e-4
    assert abs(0.25 - out["ys"][-1]) <= 1e-4
    assert np.max(np.abs(out["ys_dot"][t >= end + 2.0])) < 1e-4


def test_2dof_equals_optimal_in_the_linear_model(design):
    _, _, two = _run(design, "2dof")
    _, _, opt = _run(design, "optimal")
    assert np.max(np.abs(two["bracket"])) < 1e-12  # the integral term stays idle
    assert np.max(np.abs(two["ys"] - opt["ys"])) <= 1e-9
    assert np.max(np.abs(two["y"] - opt["y"])) <= 1e-9
    # also from a non-rest start and for an arbitrary reference
    rng = np.random.default_rng(1)
    r = np.cumsum(rng.normal(0, 1e-3, 3000))
    x0 = [1e-3, -2e-3, 0.01, 0.0]
    a = simulate_axis(design, "2dof", r, x0=x0)
    b = simulate_axis(design, "optimal", r, x0=x0)
    assert np.max(np.abs(a["ys"] - b["ys"])) <= 1e-9
    assert np.max(np.abs(a["y"] - b["y"])) <= 1e-9


def test_continuous_gains_would_not_keep_the_bracket_idle(design):
    """Why the discrete F1: the continuous F1 (and no delay) leaves a bracket."""
    d = design.discrete
    c = design.continuous
    alt = dataclasses.replace(d, F1=np.hstack([c.F1, [[0.0]]]))
    alt_design = dataclasses.replace(design, discrete=alt)
    prof = plan_profile(0.25, 0.225, 0.4)
    t = np.arange(int(prof.duration / DT)) * DT
    out = simulate_axis(alt_design, "2dof", prof.velocity(t))
    assert np.max(np.abs(out["bracket"])) > 1e-6


@pytest.mark.parametrize("period", [0.3, 0.5])
def test_period_mismatch(design, period):
    prof, t, two = _run(design, "2dof", period=period)
    _, _, none = _run(design, "none", period=period)
    s2 = _swing(t, two["y"], prof.duration)
    s0 = _swing(t, none["y"], prof.duration)
    assert s0 > 2e-4  # the trajectory alone leaves the ball swinging
    assert s2 <= 0.25 * s0


def test_integral_servo_swings_more(design):
    prof, t, two = _run(design, "2dof")
    _, _, integ = _run(design, "integral")
    _, _, opt = _run(design, "optimal")
    s2 = _swing(t, two["y"], prof.duration)
    assert _swing(t, integ["y"], prof.duration) > s2
    assert _swing(t, opt["y"], prof.duration) == pytest.approx(s2, rel=1e-6, abs=1e-12)


def test_plant_mismatch_wakes_the_integral(params, design):
    p = params.plant
    heavy = dataclasses.replace(params, plant=dataclasses.replace(p, T=2 * p.T))
    _, _, two = _run(design, "2dof", plant=heavy)
    _, _, opt = _run(design, "optimal", plant=heavy)
    assert np.max(np.abs(two["bracket"])) > 1e-7
    assert np.max(np.abs(two["ys"] - opt["ys"])) > 1e-9


def test_modes_listed():
    assert set(MODES) == {"2dof", "optimal", "integral", "none"}
