"""Pure observer core: design (Table 4.1), filter form, timing convention,
augmented observability, NIS false-alarm design, sensor diagnostics."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from maglev_control.design import design_discrete_lqr, load_controller_weights
from maglev_estimator import design as est_design
from maglev_estimator.health import (FAULT_DISCONNECTED, FAULT_SATURATED, FAULT_STUCK, NisConfig,
                                     NisMonitor, SensorConfig, SensorDiagnostics,
                                     nis_false_alarm_probability, nis_threshold)
from maglev_estimator.ltr import input_sensitivity_peaks, lqr_sensitivity_peaks, ltr_study
from maglev_estimator.observer import (ACCURATE_Q, SOURCE_Q, Observer, ObserverConfig,
                                       augmented_matrices, design_filter, ltr_observer)
from maglev_model.linear import linear_model, pbh_observable
from maglev_model.params import load_params, load_ros_parameters

DT = 1.0e-3


@pytest.fixture(scope="module")
def params(config_dir):
    return load_params(config_dir / "plant.yaml")


@pytest.fixture(scope="module")
def lqr(params, config_dir):
    return design_discrete_lqr(params, load_controller_weights(config_dir / "controller.yaml"), DT)


def sample(k=0, current=None, hall=None, e=None, params=None, enabled=True, sv=(0.0, 0.0), cmd=(0.0, 0.0)):
    return SimpleNamespace(seq=k, t=k * DT, current=current, hall=list(hall), slider_position=[0.0, 0.0],
                           slider_velocity=list(sv), coil_voltage=e, slider_command=list(cmd),
                           enabled=enabled, flags=0)


def test_continuous_poles_reproduce_table_4_1(params):
    poles = np.sort(design_filter(params, ObserverConfig(), DT).continuous_poles().real)
    table = np.sort(np.array(est_design.TABLE_4_1_OBSERVER_POLES))
    # Table 4.1 prints the fastest pole rounded to -1.50e4 (computes to ~-15071)
    np.testing.assert_allclose(poles, table, rtol=0.01)


def test_filter_is_design_py_discrete_filter(params, config_dir):
    """Same Q_d convention and the filter-form gain as maglev_estimator.design."""
    weights = est_design.estimator_weights_from_dict(load_ros_parameters(config_dir / "estimator.yaml"))
    ref = est_design.design_discrete_kalman(params, weights, DT)
    cfg = ObserverConfig.from_mapping(load_ros_parameters(config_dir / "estimator.yaml"))
    mine = Observer(params, cfg, DT)
    np.testing.assert_allclose(mine.M, ref.M, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(mine.Ad, ref.model.Ad, rtol=1e-12)
    # and it is the *filter* gain: the predictor gain (control.dlqe's) is Ad M
    np.testing.assert_allclose(ref.L, mine.Ad @ mine.M, rtol=1e-9, atol=1e-12)
    assert not np.allclose(ref.L, mine.M)


def test_update_is_filter_form_with_reported_input(params):
    """x_k|k = x_prior + M (y - C x_prior), x_prior = Ad x + Bd u_{k-1} (u of sample k-1)."""
    obs = Observer(params, ObserverConfig(isolate_faulty_sensor=False), DT)
    I_eq, E1 = params.plant.I_eq, params.plant.E1
    H1 = np.array(params.hall.H1)
    rng = np.random.default_rng(0)
    x = np.zeros(9)
    u_prev = None
    for k in range(20):
        y = np.concatenate([[rng.normal(0, 2e-3)], rng.normal(0, 2e-3, 4), rng.normal(0, 1e-3, 2)])
        u = np.array([rng.normal(0, 0.5), rng.normal(0, 1e-3), rng.normal(0, 1e-3)])
        smp = sample(k, I_eq + y[0], H1 + y[1:5], E1 + u[0], sv=y[5:], cmd=u[1:])
        est = obs.update(DT, smp)
        prior = obs.Ad @ x + (obs.Bd @ u_prev if u_prev is not None else 0.0)
        x = prior + obs.M @ (y - obs.C @ prior)
        np.testing.assert_allclose(est.state, x, rtol=1e-9, atol=1e-12)
        u_prev = u
    with pytest.raises(ValueError, match="dt"):
        obs.update(2 * DT, smp)


def test_safe_output_flag_makes_the_estimate_invalid_while_it_stays(params):
    """FLAG_LINK_LOSS (the rig's command watchdog tripped): FAULT_SAFE_OUTPUT, over an
    innovation fault too; gone with the flag."""
    from maglev_estimator.health import FAULT_INNOVATION, FAULT_NONE, FAULT_SAFE_OUTPUT, FLAG_LINK_LOSS

    obs = Observer(params, ObserverConfig(), DT)
    I_eq, E1, H1 = params.plant.I_eq, params.plant.E1, np.array(params.hall.H1)
    est = obs.update(DT, sample(0, I_eq, H1, E1))
    assert est.valid and est.fault == FAULT_NONE
    obs.fault, obs.fault_detail = FAULT_INNOVATION, "NIS above ..."   # an innovation fault already
    tripped = sample(1, 0.0, H1, 0.0, enabled=False)
    tripped.flags = FLAG_LINK_LOSS
    est = obs.update(DT, tripped)
    assert not est.valid and est.fault == FAULT_SAFE_OUTPUT
    assert "safe output from seq 1" in est.fault_detail and "not driven" in est.fault_detail
    tripped.seq, tripped.t = 2, 2 * DT
    assert obs.update(DT, tripped).fault_detail == est.fault_detail      # one episode, one text
    est = obs.update(DT, sample(3, I_eq, H1, E1))
    assert est.fault != FAULT_SAFE_OUTPUT and "safe output" not in est.fault_detail


def test_accurate_profile_is_better_and_keeps_margins(params, lqr):
    src = design_filter(params, ObserverConfig(), DT)
    acc = design_filter(params, ObserverConfig(q_diag=ACCURATE_Q), DT)
    assert np.all(acc.sigma_post[[0, 2, 4]] < 0.6 * src.sigma_post[[0, 2, 4]])
    for d in (src, acc):
        assert np.all(input_sensitivity_peaks(d, lqr.Kx, lqr.Ku) < 3.0)


def test_ltr_trend_of_the_source(params, lqr):
    """Figs 4.5-4.7: raising q_i and lowering q_x bring LQG's loop to the LQR's."""
    target = lqr_sensitivity_peaks(lqr.Ad, lqr.Bd, lqr.Kx, lqr.Ku, DT)[0]
    rows = {(r.q_i, r.q_x, r.q_v): r.peak_sensitivity[0] for r in ltr_study(
        params, DT, lqr.Kx, lqr.Ku, grid=((1.0, 1.0, 1.0), (100.0, 1.0, 1.0), (100.0, 1e-3, 1.0),
                                         (100.0, 1.0, 1e-3)))}
    final = rows[(100.0, 1e-3, 1.0)]  # the source's choice, Table 4.1
    assert final < rows[(100.0, 1.0, 1.0)] < rows[(1.0, 1.0, 1.0)]
    assert final == pytest.approx(target, rel=0.02)  # recovered (1.186 against 1.188)
    # lowering q_v instead of q_x helps much less (Fig. 4.7)
    assert rows[(100.0, 1.0, 1e-3)] > 2 * final
    d = ltr_observer(100.0, 1e-3, 1.0, params, DT)
    assert d.Qc[6, 6] == 100.0 and d.Qc[0, 0] == 1e-3 and d.Qc[1, 1] == 1.0


def test_ltr_loops_are_the_margin_report_loops(params, lqr, config_dir):
    """One loop definition: ltr.py's |S| peaks are maglev_control.margins' (within 2 %).

    Both feed the delay memory Ku from the controller's own command; the LQR
    target read 1.07 in ltr.py and 1.19 in margins.py while ltr.py fed it from
    the signal at the break.
    """
    from maglev_control.margins import margin_table

    weights = load_controller_weights(config_dir / "controller.yaml")
    table = {(r["design"], r["loop"]): r["sensitivity_peak"]
             for r in margin_table(params, weights, None, DT, n_grid=2000)}
    w = np.logspace(-2, np.log10(0.999 * np.pi / DT), 2000)
    mine_lqr = lqr_sensitivity_peaks(lqr.Ad, lqr.Bd, lqr.Kx, lqr.Ku, DT, w)
    mine_ltr = input_sensitivity_peaks(ltr_observer(100.0, 1e-3, 1.0, params, DT), lqr.Kx, lqr.Ku, w)
    for j, loop in enumerate(("e", "uy", "uz")):
        assert mine_lqr[j] == pytest.approx(table[("lqr", loop)], rel=0.02)
        assert mine_ltr[j] == pytest.approx(table[("ltr", loop)], rel=0.02)
    assert mine_lqr[0] == pytest.approx(1.19, abs=0.01)


def test_augmented_pair_observable_and_what_breaks_it(params):
    lm = linear_model(params)
    A, B, C = augmented_matrices(np.array(lm.A), np.array(lm.B), np.array(lm.C))
    ok, res = pbh_observable(A, C)
    assert ok and res.rank == 14
    # With constant external forces added as states, the Hall combinations that
    # mimic a displacement become unobservable: common mode <-> x, (-,-,+,+) <-> y,
    # (+,-,+,-) <-> z. Only the twist (-,+,+,-) stays observable.
    n = A.shape[0]
    Af = np.zeros((n + 3, n + 3))
    Af[:n, :n] = A
    m = params.plant.m
    Af[1, n], Af[3, n + 1], Af[5, n + 2] = 1 / m, 1 / m, 1 / m
    Cf = np.hstack([C, np.zeros((7, 3))])
    ok_f, res_f = pbh_observable(Af, Cf)
    assert not ok_f and res_f.rank == n + 3 - 3
    # the unobservable directions at lambda = 0 pair a force with a bias pattern
    null = np.linalg.svd(np.vstack([Af, Cf]))[2][-3:].T  # right null space
    bias = null[9:13]
    patterns = np.array([[1, 1, 1, 1], [-1, -1, 1, 1], [1, -1, 1, -1]], float).T
    proj = patterns @ np.linalg.lstsq(patterns, bias, rcond=None)[0]
    np.testing.assert_allclose(proj, bias, atol=1e-9 * np.abs(bias).max())
    twist = np.array([-1.0, 1.0, 1.0, -1.0])
    assert np.allclose(twist @ bias, 0.0, atol=1e-9 * np.abs(bias).max())


def test_nis_false_alarm_design():
    cfg = NisConfig()
    mon = NisMonitor(cfg, dof=7, dt=DT)
    assert mon.threshold == pytest.approx(24.32, abs=0.01)  # chi2.isf(1e-3, 7)
    p10 = mon.false_alarm_probability(600.0, DT)
    assert p10 < 1e-9
    # and the union bound is the sum over the windows
    assert p10 == pytest.approx(600.0 / DT * nis_false_alarm_probability(1e-3, 40, 10, DT, DT), rel=1e-9)
    # a sustained excess trips within the count, a single outlier never does
    mon.reset()
    assert not any(mon.update(1e6) for _ in range(1)) and not mon.tripped
    for _ in range(mon.window):  # the outlier leaves the window
        assert not mon.update(1.0)
    for _ in range(cfg.count - 1):
        assert not mon.update(100.0)
    assert mon.update(100.0)


def test_nis_chi_square_under_h0():
    """Simulated chi2(7) NIS over 10 min of samples never trips the monitor."""
    rng = np.random.default_rng(3)
    mon = NisMonitor(NisConfig(), dof=7, dt=DT)
    nis = rng.chisquare(7, size=600_000)
    assert np.mean(nis > nis_threshold(1e-3, 7)) == pytest.approx(1e-3, rel=0.15)
    assert not any(mon.update(v) for v in nis)


def test_nis_of_a_gated_sample_is_judged_with_its_own_dof(params):
    """A sample with one Hall channel gated out has 6 measurements: chi2(6), not chi2(7)."""
    mon = NisMonitor(NisConfig(window=DT, count=1, recover=DT), dof=7, dt=DT)
    th6, th7 = nis_threshold(1e-3, 6), nis_threshold(1e-3, 7)
    assert mon.threshold_for(6) == th6 and mon.threshold == th7 and th6 < th7 - 1.5
    between = 0.5 * (th6 + th7)
    assert not mon.update(between) and mon.update(between, 6)
    # under H0 the gated samples exceed at alpha with the 6-dof threshold (at 0.44 alpha with 7)
    rng = np.random.default_rng(4)
    nis = rng.chisquare(6, size=400_000)
    assert np.mean(nis > mon.threshold_for(6)) == pytest.approx(1e-3, rel=0.15)
    assert np.mean(nis > th7) < 0.6e-3
    # the observer hands the monitor the gated sample's dof
    obs = Observer(params, ObserverConfig(), DT)
    seen = []
    update = obs.nis_monitor.update
    obs.nis_monitor.update = lambda v, dof=None: seen.append(dof) or update(v, dof)
    I_eq, E1, H1 = params.plant.I_eq, params.plant.E1, np.array(params.hall.H1)
    obs.update(DT, sample(0, I_eq, H1, E1))
    obs.update(DT, sample(1, I_eq, [H1[0], H1[1], 10.0, H1[3]], E1))   # h3 at the A/D limit
    assert seen == [None, 6]
    assert mon.threshold == th7 and obs.nis_monitor.threshold == th7  # the monitor's own dof kept


@pytest.mark.parametrize("kind, value, code", [
    ("stuck", None, FAULT_STUCK), ("saturated", 9.9997, FAULT_SATURATED), ("open", 0.0, FAULT_DISCONNECTED)])
def test_sensor_diagnostics_tell_faults_apart(kind, value, code):
    diag = SensorDiagnostics(SensorConfig(), load_params().scales, DT)   # A/D limit 32767/32768 * 10 V
    rng = np.random.default_rng(1)
    hall = 1.25 + rng.normal(0, 2.2e-3, (100, 4))
    cur = 0.765 + rng.normal(0, 2.2e-3, 100)
    for k in range(100):
        h = hall[k].copy()
        if k >= 50:
            h[2] = hall[49, 2] if kind == "stuck" else value + rng.normal(0, 1e-3 if kind == "open" else 0)
        faults = diag.update(cur[k], h, 0.76, True, k * DT)
        if faults:
            break
    assert len(faults) == 1 and faults[0].code == code and faults[0].name == "h3"
    assert (k - 50) * DT <= {"stuck": 0.010, "saturated": 0.003, "open": 0.005}[kind]


def test_current_zero_only_a_fault_while_driven():
    diag = SensorDiagnostics(SensorConfig(), load_params().scales, DT)
    rng = np.random.default_rng(2)
    for k in range(200):  # coil off: 0 A is right (the Hall elements still read b (p/X1 + s))
        assert not diag.update(rng.normal(0, 2e-3), 0.05 + rng.normal(0, 2e-3, 4), 0.0, False, k * DT)
    for k in range(200, 210):
        faults = diag.update(rng.normal(0, 2e-3), 1.2 + rng.normal(0, 2e-3, 4), 0.7, True, k * DT)
    assert faults and faults[0].name == "current" and faults[0].code == FAULT_DISCONNECTED


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="kalman.q_diag"):
        ObserverConfig(q_diag=(1.0,) * 8)
    with pytest.raises(ValueError, match="kalman.r_diag"):
        ObserverConfig(r_diag=(0.0,) * 7)
    with pytest.raises(ValueError, match="weights_profile"):
        ObserverConfig.from_mapping({"weights_profile": "fast"})
    with pytest.raises(ValueError, match="output_model"):
        ObserverConfig(output_model="spline")
    with pytest.raises(ValueError, match="nis.count"):
        NisMonitor(NisConfig(window=0.005, count=10), 7, DT)
    with pytest.raises(ValueError, match="sensors.range_tol"):
        SensorConfig(range_tol=-1.0)


def test_config_file_profiles(config_dir, params):
    flat = load_ros_parameters(config_dir / "estimator.yaml")
    src = ObserverConfig.from_mapping(flat)
    assert src.q_diag == SOURCE_Q
    acc = ObserverConfig.from_mapping({**flat, "weights_profile": "accurate"})
    assert acc.q_diag == ACCURATE_Q and acc.profile == "accurate"


def test_update_cost_is_small(params):
    """Steady-state update: a few small mat-vec products, no design work per sample."""
    obs = Observer(params, ObserverConfig(output_model="linear"), DT)
    calls = []
    import maglev_estimator.observer as mod
    orig = mod.design_filter
    mod.design_filter = lambda *a, **k: calls.append(1) or orig(*a, **k)
    try:
        smp = sample(0, params.plant.I_eq, params.hall.H1, params.plant.E1)
        for k in range(100):
            smp.seq, smp.t = k, k * DT
            obs.update(DT, smp)
    finally:
        mod.design_filter = orig
    assert not calls


def test_time_varying_filter_converges_to_the_steady_state(params):
    obs = Observer(params, ObserverConfig(q_diag=ACCURATE_Q, steady_state=False), DT)
    rng = np.random.default_rng(4)
    for k in range(3000):
        smp = sample(k, params.plant.I_eq + rng.normal(0, 2e-3), np.array(params.hall.H1) + rng.normal(0, 2e-3, 4),
                     params.plant.E1, sv=rng.normal(0, 2e-3, 2))
        est = obs.update(DT, smp)
    assert est.valid and obs.outputs == tuple(range(7))
    np.testing.assert_allclose(np.sqrt(np.diag(obs.P)), obs.design.sigma_post, rtol=1e-3)
