"""Natural-period trajectory generator, SPEC section 8, (5.21)-(5.22)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from maglev_control.trajectory import (
    PERIOD_MAX,
    PERIOD_MIN,
    plan_move,
    plan_profile,
)
from maglev_model.validation import ParameterError

TY = 0.4
REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("distance, vmax", [(0.25, 0.225), (0.15, 0.225), (0.25, 0.15),
                                            (-0.25, 0.225), (1e-4, 0.3), (0.4, 0.05)])
def test_distance_is_exact(distance, vmax):
    prof = plan_profile(distance, vmax, TY)
    assert abs(prof.end_position - distance) <= 1e-9 * abs(distance)
    assert abs(prof.position(prof.duration) - distance) <= 1e-9 * abs(distance)
    # the velocity integrates to the closed-form position (fine trapezoid)
    t = np.linspace(0.0, prof.duration, 200001)
    v = prof.velocity(t)
    assert np.trapezoid(v, t) == pytest.approx(distance, rel=1e-8)
    assert prof.velocity(prof.duration) == pytest.approx(0.0, abs=1e-15)
    assert prof.acceleration(prof.duration + 1.0) == 0.0


def test_source_scenarios():
    long = plan_profile(0.25, 0.225, TY).params
    assert long.max_speed == 0.225 and not long.reduced
    assert long.cruise_time == pytest.approx(0.25 / 0.225 - 0.8, rel=1e-12)
    assert long.accel_time == pytest.approx(0.8)
    assert long.duration == pytest.approx(1.6 + long.cruise_time)
    short = plan_profile(0.15, 0.225, TY).params  # Fig. 5.10: V_m reduced to 187.5 mm/s
    assert short.reduced and short.cruise_time == 0.0
    assert short.max_speed == pytest.approx(0.1875, rel=1e-12)
    slow = plan_profile(0.25, 0.15, TY).params
    assert slow.cruise_time == pytest.approx(0.25 / 0.15 - 0.8)


@pytest.mark.parametrize("distance, vmax", [(0.25, 0.225), (0.15, 0.225), (-0.2, 0.1)])
def test_pulse_shape(distance, vmax):
    prof = plan_profile(distance, vmax, TY)
    p = prof.params
    sign = math.copysign(1.0, distance)
    vm = p.max_speed
    # peak acceleration V_m / Ty at t = Ty, decel mirrored
    assert prof.acceleration(TY) == pytest.approx(sign * vm / TY, rel=1e-12)
    t3 = 2 * TY + p.cruise_time
    assert prof.acceleration(t3 + TY) == pytest.approx(-sign * vm / TY, rel=1e-12)
    # acceleration phase exactly [0, 2 Ty], deceleration exactly [t3, t3 + 2 Ty]
    eps = 1e-7
    assert prof.acceleration(eps) * sign > 0 and prof.acceleration(2 * TY - eps) * sign > 0
    assert prof.acceleration(2 * TY + eps) * sign <= 0.0
    assert prof.acceleration(t3 + eps) * sign < 0
    assert prof.acceleration(t3 + 2 * TY - eps) * sign < 0
    assert p.duration == pytest.approx(t3 + 2 * TY)
    if p.cruise_time > 0:
        mid = np.linspace(2 * TY, t3, 50)
        assert np.allclose(prof.acceleration(mid), 0.0, atol=1e-12)
        assert np.allclose(prof.velocity(mid), sign * vm, rtol=1e-12)
    # peak speed
    t = np.linspace(0.0, p.duration, 100001)
    assert np.max(np.abs(prof.velocity(t))) == pytest.approx(vm, rel=1e-9)
    # monotonic position (no overshoot)
    assert np.all(np.diff(prof.position(t)) * sign >= -1e-15)


def test_closed_form_matches_integration():
    prof = plan_profile(0.25, 0.225, TY)
    t = np.linspace(0.0, prof.duration, 400001)
    a = prof.acceleration(t)
    v_num = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * np.diff(t))])
    assert np.max(np.abs(v_num - prof.velocity(t))) < 1e-9
    # position: the integral of that velocity, and the landmarks of (5.21)-(5.22)
    p_num = np.concatenate([[0.0], np.cumsum(0.5 * (v_num[1:] + v_num[:-1]) * np.diff(t))])
    assert np.max(np.abs(p_num - prof.position(t))) < 1e-9
    vm, ta = prof.params.max_speed, prof.params.cruise_time
    assert prof.position(2 * TY) == pytest.approx(vm * TY, rel=1e-12)             # v symmetric about Ty
    assert prof.position(2 * TY + ta) == pytest.approx(vm * (TY + ta), rel=1e-12)
    assert prof.position(prof.duration) == pytest.approx(0.25, rel=1e-12)
    # sample(): the grid k dt plus the end, each column the integrated profile's value there
    s = prof.sample(1e-3)
    assert set(s) == {"t", "a", "v", "p"}
    k = np.arange(int(prof.duration / 1e-3) + 1)
    np.testing.assert_allclose(s["t"][:k.size], k * 1e-3, rtol=0, atol=1e-15)
    assert s["t"][-1] == pytest.approx(prof.duration, abs=1e-15) and s["t"].size == k.size + 1
    # (linear interpolation on the 5 us grid: 1e-5 m/s^2 at the triangle's corners, peak 0.56 m/s^2)
    for key, ref, tol in (("a", a, 1e-5), ("v", v_num, 1e-8), ("p", p_num, 1e-9)):
        np.testing.assert_allclose(s[key], np.interp(s["t"], t, ref), rtol=0, atol=tol, err_msg=key)


@pytest.mark.parametrize("distance, vmax", [(0.25, 0.225), (0.15, 0.225), (-0.25, 0.15), (1e-4, 0.3)])
def test_profile_at_one_time_is_the_array_form(distance, vmax):
    """What the controller evaluates once per sample (a float time) is the array form's value,
    at every corner of the pulses (t_i, t_i + Ty, t_i + 2 Ty: both sides of each branch) and
    before, between and after them; a cancelled profile too."""
    for prof in (plan_profile(distance, vmax, TY), plan_profile(distance, vmax, TY).stopped_at(0.5)):
        corners = [t_i + j * TY for t_i, _ in prof.steps for j in range(3)]
        t = np.concatenate([np.linspace(-0.1, prof.end_time + 0.3, 2001), corners,
                            np.nextafter(corners, -np.inf), np.nextafter(corners, np.inf)])
        for name in ("acceleration", "velocity", "position"):
            f = getattr(prof, name)
            at_once = f(t)
            one_by_one = np.array([f(float(tk)) for tk in t])
            assert all(type(f(float(tk))) is float for tk in t[:5])
            scale = np.max(np.abs(at_once))
            np.testing.assert_allclose(one_by_one, at_once, rtol=0, atol=4 * np.finfo(float).eps * scale,
                                       err_msg=name)
    move = plan_move(0.15, 0.05, 0.225, TY)
    np.testing.assert_array_equal(move.velocity(1.0), move.velocity(np.array(1.0)))


def _oscillator_response(prof, period, t_end):
    """y'' + w^2 y = -a(t), exact-ish integration piecewise between breakpoints."""
    w = 2 * math.pi / period
    breaks = sorted({0.0, t_end} | {b for t_i, _ in prof.steps
                                    for b in (t_i, t_i + prof.period, t_i + 2 * prof.period)
                                    if b < t_end})

    def rhs(t, x):
        return [x[1], -w * w * x[0] - prof.acceleration(t)]

    ts, ys = [], []
    x0 = [0.0, 0.0]
    for lo, hi in zip(breaks[:-1], breaks[1:]):
        sol = solve_ivp(rhs, (lo, hi), x0, rtol=1e-11, atol=1e-14, method="DOP853",
                        dense_output=True)
        tt = np.linspace(lo, hi, 400)
        ts.append(tt)
        ys.append(sol.sol(tt))
        x0 = sol.y[:, -1]
    return np.concatenate(ts), np.concatenate(ys, axis=1), w


@pytest.mark.parametrize("distance, vmax", [(0.25, 0.225), (0.15, 0.225), (-0.25, 0.15)])
def test_oscillator_left_at_rest(distance, vmax):
    prof = plan_profile(distance, vmax, TY)
    t, x, w = _oscillator_response(prof, TY, prof.duration + 2.0)
    amp = np.hypot(x[0], x[1] / w)  # oscillation amplitude
    peak = np.max(amp[t <= prof.duration])
    after = np.max(amp[t >= prof.duration])
    assert peak > 1e-3
    assert after < 1e-3 * peak
    # also at rest after the acceleration pulse alone (during the cruise)
    if prof.params.cruise_time > 0.05:
        mid = (t > 2 * TY + 1e-6) & (t < 2 * TY + prof.params.cruise_time - 1e-6)
        assert np.max(amp[mid]) < 1e-3 * peak


def test_mismatched_period_leaves_swing():
    prof = plan_profile(0.25, 0.225, 0.3)
    t, x, w = _oscillator_response(prof, TY, prof.duration + 1.0)
    amp = np.hypot(x[0], x[1] / w)
    assert np.max(amp[t >= prof.duration]) > 0.05 * np.max(amp)


def test_planar_move_finishes_together():
    move = plan_move(0.12, -0.16, 0.2, TY)
    assert move.params.distance == pytest.approx(0.2)
    assert np.allclose(move.distance, [0.12, -0.16], rtol=1e-12)
    t = np.linspace(0.0, move.duration, 10001)
    v = move.velocity(t)
    # along the path the speed is V_m, per axis proportional
    assert np.max(np.hypot(v[:, 0], v[:, 1])) == pytest.approx(0.2, rel=1e-9)
    assert np.max(np.abs(v[:, 0])) == pytest.approx(0.2 * 0.6, rel=1e-9)
    # straight line: the positions stay proportional, both at rest at the same time
    p = move.position(t)
    assert np.allclose(p[:, 0] * -0.16, p[:, 1] * 0.12, atol=1e-15)
    assert np.allclose(move.velocity(move.duration), 0.0, atol=1e-15)
    ay = move.axis(0)
    assert ay.params.duration == move.duration and ay.end_position == pytest.approx(0.12)
    single = plan_move(0.0, 0.1, 0.2, TY)
    assert np.allclose(single.distance, [0.0, 0.1])
    assert single.axis(0).params.duration == 0.0


def test_stop_is_a_natural_period_pulse():
    prof = plan_profile(0.25, 0.225, TY)
    for t_stop in (0.3, 0.8, 1.0):
        stopped = prof.stopped_at(t_stop)
        assert stopped.end_time == pytest.approx(t_stop + 2 * TY)
        t = np.linspace(0.0, t_stop, 1001)
        assert np.allclose(stopped.velocity(t), prof.velocity(t), atol=1e-15)
        tt = np.linspace(0, stopped.end_time, 20001)
        assert np.all(stopped.velocity(tt) >= -1e-15)
        assert stopped.velocity(stopped.end_time) == pytest.approx(0.0, abs=1e-15)
        assert 0 < stopped.end_position < 0.25
        tr, x, w = _oscillator_response(stopped, TY, stopped.end_time + 1.0)
        amp = np.hypot(x[0], x[1] / w)
        assert np.max(amp[tr >= stopped.end_time]) < 1e-3 * np.max(amp)
    t_dec = 2 * TY + prof.params.cruise_time + 0.1
    assert prof.stopped_at(t_dec) is prof  # already decelerating


@pytest.mark.parametrize("kwargs, words", [
    (dict(distance=float("nan"), max_speed=0.2, period=TY), ["distance", "nan", "finite"]),
    (dict(distance=float("inf"), max_speed=0.2, period=TY), ["distance", "inf"]),
    (dict(distance=0.1, max_speed=0.0, period=TY), ["max_speed", "0.0", "> 0"]),
    (dict(distance=0.1, max_speed=-1.0, period=TY), ["max_speed", "-1.0"]),
    (dict(distance=0.1, max_speed=float("nan"), period=TY), ["max_speed", "nan"]),
    (dict(distance=0.1, max_speed=0.6, period=TY, speed_limit=0.5), ["max_speed", "0.6", "0.5"]),
    (dict(distance=0.1, max_speed=0.2, period=0.0), ["period", "0.0", str(PERIOD_MIN)]),
    (dict(distance=0.1, max_speed=0.2, period=-0.4), ["period", "-0.4"]),
    (dict(distance=0.1, max_speed=0.2, period=6.0), ["period", "6.0", str(PERIOD_MAX)]),
    (dict(distance=0.1, max_speed=0.2, period=float("nan")), ["period", "nan"]),
])
def test_validation_reasons(kwargs, words):
    with pytest.raises(ParameterError) as err:
        plan_profile(**kwargs)
    for word in words:
        assert word in str(err.value)


def test_planar_validation():
    with pytest.raises(ParameterError, match="non-zero move"):
        plan_move(0.0, 0.0, 0.2, TY)
    with pytest.raises(ParameterError, match="distance_z = nan"):
        plan_move(0.1, float("nan"), 0.2, TY)


def _plan_cli(*args):
    env = dict(os.environ)
    paths = [str(REPO / "src" / p) for p in ("maglev_model", "maglev_control", "maglev_bringup")]
    env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "plan", *args],
                          capture_output=True, text=True, env=env, timeout=120)


def test_plan_command_json():
    res = _plan_cli("--distance", "0.15", "--vmax", "0.225", "--period", "0.4", "--dt", "0.01",
                    "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for key in ("cruise_time", "max_speed", "duration", "accel_time"):
        assert key in out["params"]
    assert out["params"]["max_speed"] == pytest.approx(0.1875)
    assert out["params"]["accel_time"] == pytest.approx(0.8)
    s = out["samples"]
    assert set(s) >= {"t", "a", "v", "p"} and len(s["t"]) == len(s["p"]) == 161
    assert s["p"][-1] == pytest.approx(0.15, rel=1e-9)


def test_plan_command_default_period_and_errors():
    res = _plan_cli("--distance", "-0.1", "--vmax", "0.2", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["params"]["period"] == pytest.approx(0.4002, abs=1e-4)  # 2 pi / w_n
    for bad, word in ((["--vmax", "0"], "max_speed"),
                      (["--vmax", "0.2", "--period", "9"], "period"),
                      (["--vmax", "5"], "speed limit")):
        res = _plan_cli("--distance", "0.1", *bad)
        assert res.returncode == 2
        assert word in res.stderr
