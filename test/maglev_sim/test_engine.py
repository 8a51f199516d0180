"""maglev_sim engine physics: equilibrium, growth rates, free vibration, contacts, limits.

Every expected number comes from the source (SPEC sections 3-5) or from
maglev_model's linear model, never from the simulator itself.
"""

import math

import numpy as np
import pytest

from maglev_model import dynamics, hall
from maglev_model.params import MechanicsOptions, default_params
from maglev_model.signals import STATE_NAMES
from maglev_sim import kernel as K
from maglev_sim.options import SimOptions
from maglev_sim.reference import Command, TruthStateFeedback
from maglev_sim.rig import FLAG_LATE_COMMAND, FLAG_ON_SUPPORT, FLAG_POLE_CONTACT, Rig

DT = 1.0e-3
#: no thermal drift: the linear model has a constant R
QUIET = dict(resistance_drift=0.0, hall_drift=(0.0, 0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def params():
    return default_params()


def levitating(params, x=0.0, y=0.0, z=0.0):
    s = dynamics.equilibrium_state(params)
    s[0], s[2], s[4] = x, y, z
    return s


def run_closed_loop(rig, ctl, n, slider=(0.0, 0.0)):
    states = [rig.state.copy()]
    for _ in range(n):
        rig.step(ctl.for_rig(rig, slider), DT)
        states.append(rig.state.copy())
    return np.array(states)


# --- compiled mirrors equal the model ------------------------------------------------------

@pytest.mark.parametrize("horizontal_model", ["linear", "saturating"])
@pytest.mark.parametrize("coupling", [False, True])
def test_compiled_derivative_equals_model(params, horizontal_model, coupling):
    pytest.importorskip("numba")
    mech = MechanicsOptions(horizontal_model=horizontal_model, magnetic_coupling=coupling)
    opts = SimOptions(horizontal_model=horizontal_model, magnetic_coupling=coupling)
    rig = Rig(params, opts)
    k = K.kernels("numba")
    rng = np.random.default_rng(7)
    scale = np.array([3e-3, 0.1, 8e-3, 0.2, 8e-3, 0.2, 1.0, 0.3, 0.3, 0.3, 0.3])
    out = np.zeros(11)
    for _ in range(500):
        s = rng.uniform(-1, 1, 11) * scale
        s[6] += 0.8
        u = rng.uniform(-1, 1, 3) * [10.0, 0.3, 0.3] + [3.5, 0, 0]
        f = rng.uniform(-0.3, 0.3, 3)
        k.plant_derivative(s, u[0], u[1], u[2], f[0], f[1], f[2], rig.b.c, out)
        ref = dynamics.derivative(0.0, s, u, params, force=f, options=mech)
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("kind, model", [(0, "nonlinear"), (1, "per_sensor")])
def test_compiled_hall_equals_model(params, kind, model):
    pytest.importorskip("numba")
    rig = Rig(params, SimOptions(hall_model=model))
    k = K.kernels("numba")
    rng = np.random.default_rng(8)
    out = np.zeros(4)
    for _ in range(300):
        x, y, z = rng.uniform(-3e-3, 3e-3, 3)
        i = rng.uniform(0.0, 1.5)
        k.hall_voltages(kind, rig.b.hc, x, y, z, i, out)
        if kind == 0:
            ref = hall.hall_nonlinear(x, y, z, i, params)
        else:
            ref = hall.hall_per_sensor(x, y, z, i - params.plant.I_eq, params, "table_6_3")
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-14)


def test_numba_and_python_bindings_agree(params):
    """The compiled path equals the interpreted one on maglev_model's own functions,
    through lift-off, pole contact, slider motion, filter, drift, PWM and faults."""
    pytest.importorskip("numba")
    common = dict(anti_alias_filter=True, thermal_drive="time", hall_drift_tau=0.05,
                  resistance_drift_tau=0.05, hall_model="nonlinear", magnetic_coupling=True)
    runs = []
    for use_numba in (True, False):
        rig = Rig(params, SimOptions(use_numba=use_numba, **common), seed=5)
        assert rig.engine.binding == ("numba" if use_numba else "python")
        rig.schedule_force("impulse", [0.0, 0.1, -0.1], 0.005, 0.01)
        samples, states = [], []
        for k in range(150):
            if k == 30:
                rig.set_sensor_fault("h2", "stuck")
            cmd = Command(8.0 if k < 120 else 0.0, (0.05, -0.03), True)
            rig.step(cmd, DT)
            smp = rig.sample()
            samples.append(np.r_[smp.current, smp.hall, smp.slider_position, smp.slider_velocity])
            states.append(rig.state.copy())
        runs.append((np.array(samples), np.array(states), rig.events()))
    (s1, x1, e1), (s2, x2, e2) = runs
    assert e1 == e2 and e1.pole_contacts == 1
    np.testing.assert_allclose(x1, x2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(s1, s2, rtol=0, atol=1e-9)


# --- equilibrium and vertical instability (SPEC section 3, 4) ---------------------------------

def test_equilibrium_stays_put(params):
    rig = Rig(params, SimOptions(**QUIET))
    cmd = Command(params.plant.E1, (0.0, 0.0), True)
    rig.reset(levitating(params), command=cmd)
    for _ in range(300):
        rig.step(cmd, DT)
    assert abs(rig.state[0]) < 1e-9 and abs(rig.state[1]) < 1e-8
    assert abs(rig.state[6] - params.plant.I_eq) < 1e-9
    assert not rig.truth().on_support and not rig.truth().pole_contact


def _growth_rate(params, amplifier_mode):
    rig = Rig(params, SimOptions(amplifier_mode=amplifier_mode, **QUIET))
    cmd = Command(params.plant.E1, (0.0, 0.0), True)
    rig.reset(levitating(params, x=1e-9), command=cmd)
    t, x = [], []
    for _ in range(200):
        rig.step(cmd, DT)
        t.append(rig.t)
        x.append(rig.state[0])
    t, x = np.array(t), np.array(x)
    window = t >= 0.1
    assert np.all(x[window] > 0) and x[-1] < 2e-5  # grows downward, still small-signal
    return np.polyfit(t[window], np.log(x[window]), 1)[0]


def test_growth_rate_with_voltage_held(params):
    """e held at E1 = R I1: the unstable pole of (2.39) with the coil dynamics, 50.7 1/s."""
    rate = _growth_rate(params, "voltage")
    assert rate == pytest.approx(50.7, rel=0.01)


def test_growth_rate_with_current_held(params):
    """i held at I1: sqrt(k_x/m) = 52.1 1/s."""
    rate = _growth_rate(params, "current")
    assert rate == pytest.approx(52.1, rel=0.01)
    assert rate == pytest.approx(math.sqrt(params.plant.k_x / params.plant.m), rel=0.005)


# --- horizontal free vibration (Table 2.1: Ty = 0.400 s, zeta = 0.004) ---------------------------

def test_horizontal_free_vibration_period_and_damping(params):
    rig = Rig(params, SimOptions(**QUIET))
    ctl = TruthStateFeedback(params, DT, horizontal=False)
    rig.reset(levitating(params, y=1.0e-3), command=Command(params.plant.E1, (0.0, 0.0), True))
    states = run_closed_loop(rig, ctl, 10000)
    t = np.arange(len(states)) * DT
    y = states[:, 2]
    assert np.abs(states[:, 7:11]).max() == 0.0  # the slider did not move
    up = np.where((y[:-1] < 0) & (y[1:] >= 0))[0]
    crossings = t[up] - y[up] * DT / (y[up + 1] - y[up])
    period = np.mean(np.diff(crossings))
    assert period == pytest.approx(0.400, rel=0.05)
    assert period == pytest.approx(2 * np.pi / params.plant.w_n, rel=0.005)
    peaks = [np.argmax(y[a:b]) + a for a, b in zip(up[:-1], up[1:])]
    slope = np.polyfit(t[peaks], np.log(y[peaks]), 1)[0]
    zeta = -slope / (2 * np.pi / period)
    assert zeta == pytest.approx(0.004, rel=0.05)


# --- linearised response equals A_p, B_p ------------------------------------------------------------

@pytest.mark.parametrize("scale, mechanics", [
    (0.1, {}),                                                      # the sim's defaults
    (1.0, dict(horizontal_model="linear", magnetic_coupling=False)),  # (2.14)-(2.23) only
])
def test_small_signal_response_matches_linear_model(params, scale, mechanics):
    """Closed loop (truth LQR with the one-sample delay) on the engine vs the same loop on
    the ZOH-discretised (A_p, B_p) of maglev_model.linear simulated by python-control.

    The saturation/coupling extras are of second order: their share of the error
    scales with the amplitude, hence the smaller signals with them on.
    """
    control = pytest.importorskip("control")
    ctl = TruthStateFeedback(params, DT)
    rig = Rig(params, SimOptions(**QUIET, **mechanics))
    x0 = np.array([20e-6, 0.0, 0.2e-3, 0.0, -0.15e-3, 0.0, 0.0, 0.0, 0.0]) * scale
    s0 = dynamics.from_linear_state(x0, params)
    rig.reset(s0, command=Command(params.plant.E1, (0.0, 0.0), True))
    slider = (2e-3 * scale, -1e-3 * scale)
    n = 500
    states = run_closed_loop(rig, ctl, n, slider=slider)
    xp_nl = np.array([dynamics.to_linear_state(s, params) for s in states])

    # the same loop, linear: z = [xp, applied], c_k = u_ref - K (z_k - z_ref)
    Aa, Ba, Kg = ctl.Aa, ctl.Ba, ctl.K
    z_ref = np.zeros(12)
    z_ref[7:9] = slider
    z_ref[10:] = slider
    u_ref = np.array([0.0, *slider])
    Acl = Aa - Ba @ Kg
    Bcl = Ba
    w = u_ref + Kg @ z_ref                     # constant input of the closed loop
    sys = control.ss(Acl, Bcl, np.eye(12), np.zeros((12, 3)), DT)
    z0 = np.r_[x0, 0.0, 0.0, 0.0]
    resp = control.forced_response(sys, T=np.arange(n + 1) * DT, U=np.tile(w, (n + 1, 1)).T, X0=z0)
    xp_lin = resp.outputs[:9].T
    for j in (0, 1, 2, 3, 4, 5, 6, 7, 8):
        scale = np.abs(xp_lin[:, j]).max()
        err = np.abs(xp_nl[:, j] - xp_lin[:, j]).max() / scale
        assert err < 0.01, (STATE_NAMES[j], err)


# --- support, lift-off, pole contact ------------------------------------------------------------------

def test_support_holds_the_ball_at_zero_current(params):
    rig = Rig(params, SimOptions())
    assert rig.truth().on_support and rig.state[0] == pytest.approx(1.5e-3)
    assert rig.sample().flags & FLAG_ON_SUPPORT
    for _ in range(1000):
        rig.step(Command(0.0, (0.0, 0.0), True), DT)
    tr = rig.truth()
    assert tr.on_support and tr.state[0] == 1.5e-3 and tr.state[1] == 0.0 and tr.state[6] == 0.0
    # gap 6.5 mm: lift-off needs i > sqrt(m g / k) (X + support_x) (2.40)
    p = params.plant
    i_lift = math.sqrt(p.m * p.g / p.k) * (p.X + 1.5e-3)
    for _ in range(500):   # 5 % below lift-off: stays
        rig.step(Command(0.95 * i_lift * p.R, (0.0, 0.0), True), DT)
    assert rig.truth().on_support and rig.state[6] == pytest.approx(0.95 * i_lift, rel=1e-3)


def test_lift_off_pole_contact_sticks_and_falls_back(params):
    rig = Rig(params, SimOptions())
    for _ in range(400):
        rig.step(Command(6.0, (0.0, 0.0), True), DT)
    tr = rig.truth()
    assert tr.pole_contact and not tr.on_support
    assert tr.state[0] == pytest.approx(-params.plant.X1) and tr.state[1] == 0.0
    assert rig.sample().flags & FLAG_POLE_CONTACT
    assert any("pole contact" in f for f in tr.faults)
    for _ in range(200):      # still pulled: stays stuck
        rig.step(Command(6.0, (0.0, 0.0), True), DT)
    assert rig.truth().pole_contact
    for _ in range(500):      # coil off: the pull decays below the weight, the ball falls
        rig.step(Command(0.0, (0.0, 0.0), False), DT)
    tr = rig.truth()
    assert tr.on_support and not tr.pole_contact
    assert rig.events().pole_contacts == 1 and rig.events().landings == 1
    assert any("pole contact occurred" in f for f in tr.faults)


# --- disturbances -----------------------------------------------------------------------------------------

def test_impulse_gives_the_momentum_j_over_m(params):
    rig = Rig(params, SimOptions(**QUIET))
    ctl = TruthStateFeedback(params, DT, horizontal=False)
    rig.reset(levitating(params), command=Command(params.plant.E1, (0.0, 0.0), True))
    rig.schedule_force("impulse", [0.0, 0.15, -0.20], 0.100, 0.010)
    states = run_closed_loop(rig, ctl, 111)
    m = params.plant.m
    assert np.abs(states[100, 3]) < 1e-12
    assert states[110, 3] == pytest.approx(0.15 * 0.010 / m, rel=0.02)
    assert states[110, 5] == pytest.approx(-0.20 * 0.010 / m, rel=0.02)
    np.testing.assert_allclose(rig.truth().force, 0.0)


def test_step_force_and_clear(params):
    rig = Rig(params, SimOptions())
    rig.schedule_force("step", [0.0, 0.05, 0.0], 0.002, 0.0)
    for _ in range(5):
        rig.step(None, DT)
    np.testing.assert_allclose(rig.truth().force, [0.0, 0.05, 0.0])
    rig.schedule_force(2, [0, 0, 0], 0.0, 0.0)  # KIND_CLEAR
    np.testing.assert_allclose(rig.truth().force, 0.0)
    with pytest.raises(ValueError, match="duration"):
        rig.schedule_force("impulse", [0.1, 0, 0], 1.0, 0.0)
    with pytest.raises(ValueError, match="force"):
        rig.schedule_force("step", [0.1, 0], 1.0, 0.0)


def test_a_requested_force_is_on_the_callers_clock_and_never_in_the_rigs_past(params):
    """``Rig.request_force`` (sim/inject_disturbance, the board's truth file): the start is on
    the caller's clock (rig time + offset); a start the rig has passed is refused by name."""
    rig = Rig(params, SimOptions())
    for _ in range(10):
        rig.step(None, DT)                       # rig time 10 ms, the caller's 100.010 s
    with pytest.raises(ValueError, match=r"^start_time = 100\.005: expected a finite value >= 100\.01 \(s\)$"):
        rig.request_force("impulse", [0.1, 0.0, 0.0], 100.005, 0.01, offset=100.0)
    np.testing.assert_array_equal(rig.engine.forces.at(rig.t + 0.1), 0.0)     # nothing scheduled
    rig.request_force(0, [0.1, 0.0, 0.0], 100.0155, 0.01, offset=100.0)      # KIND_IMPULSE
    np.testing.assert_allclose(rig.engine.forces.at(0.016), [0.1, 0.0, 0.0])
    np.testing.assert_array_equal(rig.engine.forces.at(0.0265), 0.0)
    rig.request_force("step", [0.0, 0.05, 0.0], -1.0, 0.0, offset=100.0)     # negative: now
    np.testing.assert_allclose(rig.engine.forces.at(rig.t), [0.0, 0.05, 0.0])
    rig.request_force(2, [0, 0, 0], 0.0, 0.0, offset=100.0)                 # a clear has no start
    np.testing.assert_array_equal(rig.engine.forces.at(rig.t), 0.0)


# --- actuators and timing ------------------------------------------------------------------------------------

def test_command_is_latched_for_the_next_period_and_reported(params):
    rig = Rig(params, SimOptions())
    rig.step(Command(5.0, (0.0, 0.0), True), DT)
    # the period just integrated applied the safe output; 5 V applies from now on
    assert rig.state[6] == 0.0
    assert rig.sample().coil_voltage == 5.0 and rig.sample().enabled
    rig.step(Command(5.0, (0.0, 0.0), True), DT)
    p = params.plant
    L = p.Q / (p.X + 1.5e-3) + p.L0  # (2.19) at the support, ball at rest
    assert rig.state[6] == pytest.approx(5.0 / p.R * -math.expm1(-p.R * DT / L), rel=1e-6)
    rig.step(None, DT)               # missing answer: hold, count, flag
    assert rig.missing_commands == 1 and rig.sample().flags & FLAG_LATE_COMMAND
    assert rig.sample().coil_voltage == 5.0


def test_actuator_limits(params):
    opts = SimOptions()
    rig = Rig(params, opts)
    rig.step(Command(100.0, (2.0, -2.0), True), DT)
    smp = rig.sample()
    assert smp.coil_voltage == opts.coil_voltage_limits[1]
    np.testing.assert_allclose(smp.slider_command, [0.5, -0.5])
    for _ in range(200):
        rig.step(Command(100.0, (2.0, -2.0), True), DT)
    assert abs(rig.state[6]) <= opts.current_limit + 1e-12
    assert rig.state[6] == pytest.approx(opts.current_limit)
    # acceleration limit 10 m/s^2: 0.5 m/s is reached after 50 ms, not after ~5 T
    rig2 = Rig(params, opts)
    speeds = []
    for _ in range(60):
        rig2.step(Command(0.0, (0.5, 0.0), True), DT)
        speeds.append(rig2.state[8])
    assert np.max(np.diff(speeds)) <= 10.0 * DT * (1 + 1e-9)
    assert speeds[40] < 0.45 and speeds[-1] == pytest.approx(0.5, rel=1e-3)
    for _ in range(700):   # runs into the travel stop at +0.3 m
        rig2.step(Command(0.0, (0.5, 0.0), True), DT)
    assert rig2.state[7] == 0.3 and rig2.state[8] == 0.0
    assert any("travel stop" in f for f in rig2.truth().faults)
    rig2.step(Command(0.0, (0.5, 0.0), False), DT)   # disabled: safe output
    assert rig2.sample().coil_voltage == 0.0 and not rig2.sample().enabled
    np.testing.assert_allclose(rig2.sample().slider_command, 0.0)


def test_invalid_command_gives_the_safe_output(params):
    rig = Rig(params, SimOptions())
    rig.step(Command(float("nan"), (0.0, 0.0), True), DT)
    assert rig.invalid_commands == 1 and rig.sample().coil_voltage == 0.0


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="internal_step"):
        SimOptions(internal_step=0.0)
    with pytest.raises(ValueError, match="hall_model"):
        SimOptions(hall_model="magic")
    with pytest.raises(ValueError, match="coil_voltage_limits"):
        SimOptions(coil_voltage_limits=(5.0, 1.0))
    with pytest.raises(ValueError, match="no such key"):
        SimOptions().replace(supportx=1.0)


def test_rk4_matches_a_tight_reference_solver(params):
    """80 ms open loop (unstable: kept short) with a varying held input: the 0.1 ms RK4 agrees
    with DOP853 (rtol 1e-10) to 1e-5 of each state's range (RK4's error on the 1 ms slider lag
    is ~5e-7 per period)."""
    from scipy.integrate import solve_ivp
    opts = SimOptions(slider_accel_limit=1000.0, **QUIET)   # the model has no actuator limits
    rig = Rig(params, opts)
    s0 = levitating(params, x=2e-6, y=0.5e-3, z=-0.3e-3)
    n = 80
    cmds = [Command(params.plant.E1 + 0.05 * math.sin(k / 9.0), (0.02 * math.cos(k / 13.0), 0.01), True)
            for k in range(n + 1)]
    rig.reset(s0, command=cmds[0])
    x = s0.copy()
    ref, sim = [], []
    for k in range(n):
        c = cmds[k]
        u = (c.coil_voltage, *c.slider_velocity)
        sol = solve_ivp(lambda t, s: dynamics.derivative(t, s, u, params, options=opts.mechanics),
                        (0.0, DT), x, method="DOP853", rtol=1e-10, atol=1e-14)
        x = sol.y[:, -1]
        ref.append(x)
        rig.step(cmds[k + 1], DT)
        sim.append(rig.state.copy())
    ref, sim = np.array(ref), np.array(sim)
    assert np.abs(ref[:, 0]).max() < 0.5e-3 and not rig.truth().on_support
    scale = np.abs(ref).max(axis=0)
    assert np.all(np.abs(sim - ref).max(axis=0) <= 1e-5 * scale), np.abs(sim - ref).max(axis=0) / scale
