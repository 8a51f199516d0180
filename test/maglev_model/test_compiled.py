"""The compiled per-sample arithmetic (``maglev_model.compiled``) against numpy: the kernels
against their closed forms, the observer and the controller with ``compiled`` on against
off on the same samples (sensor fault, reduced filter and both laws included), and the
nodes' run-time parameter."""

from dataclasses import replace

import numpy as np
import pytest

from maglev_model import compiled
from maglev_model.params import default_params_path, load_params

BINDINGS = ["numba", "python"]


def _binding(name, which):
    return compiled.kernel(name) if which == "numba" else getattr(compiled, name)


@pytest.mark.parametrize("binding", BINDINGS)
@pytest.mark.parametrize("p,have_u", [(7, True), (7, False), (6, True)])
def test_kalman_step_is_the_prior_innovation_nis_and_posterior(binding, p, have_u):
    rng = np.random.default_rng(p + have_u)
    n, m = 9, 3
    Ad, Bd, C, M = (rng.normal(size=s) for s in ((n, n), (n, m), (p, n), (n, p)))
    A = rng.normal(size=(p, p))
    S_inv = A @ A.T + p * np.eye(p)
    x0, u, y = rng.normal(size=n), rng.normal(size=m), rng.normal(size=p)
    x, xp, nu = x0.copy(), np.zeros(n), np.zeros(p)
    nis = _binding("kalman_step", binding)(Ad, Bd, C, M, S_inv, x, xp, u, have_u, y, nu)
    prior = Ad @ x0 + (Bd @ u if have_u else 0.0)
    innovation = y - C @ prior
    np.testing.assert_allclose(xp, prior, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(nu, innovation, rtol=1e-13, atol=1e-13)
    assert nis == pytest.approx(innovation @ S_inv @ innovation, rel=1e-13)
    np.testing.assert_allclose(x, prior + M @ innovation, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("binding", BINDINGS)
@pytest.mark.parametrize("law", ["lqg", "lqi"])
def test_feedback_is_the_state_feedback_law(binding, law):
    rng = np.random.default_rng(7)
    Kx, Ku = rng.normal(size=(3, 9)), rng.normal(size=(3, 3))
    kw = rng.normal(size=3) if law == "lqi" else np.zeros(3)
    w = 0.3 if law == "lqi" else 0.0
    x, xr, ur, d = rng.normal(size=9), rng.normal(size=9), rng.normal(size=3), rng.normal(size=3)
    c = np.full(3, np.nan)
    _binding("feedback", binding)(Kx, Ku, kw, w, x, xr, ur, d, c)
    np.testing.assert_allclose(c, ur - Kx @ (x - xr) - Ku @ d - kw * w, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("binding", BINDINGS)
def test_all_finite_is_numpys_isfinite_all(binding):
    check = _binding("all_finite", binding)
    x = np.linspace(-1.0, 1.0, 9)
    assert check(x)
    for bad in (np.nan, np.inf, -np.inf):
        y = x.copy()
        y[4] = bad
        assert not check(y) and not np.isfinite(y).all()


def test_a_non_finite_estimate_cuts_the_coil_on_both_paths():
    from types import SimpleNamespace

    from maglev_control.levitation import LevitationConfig, LevitationController

    params = load_params(default_params_path())
    for on in (True, False):
        ctl = LevitationController(params, replace(LevitationConfig(), compiled=on))
        ctl.start_levitating()
        state = np.zeros(9)
        state[3] = np.nan
        cmd = ctl.update(1e-3, SimpleNamespace(state=state, t=0.001, seq=1, valid=True), ctl.I_eq)
        assert not cmd.enable and ctl.mode_name == "fault", (on, ctl.mode_name)
        assert any("estimate not finite" in str(f) for f in ctl.status().faults), ctl.status().faults


def test_kernel_names_the_rule():
    with pytest.raises(ValueError, match="name = 'solve': expected one of kalman_step, feedback, all_finite"):
        compiled.kernel("solve")


def _closed_loop(law: str, fault=None, n: int = 2600):
    """One rig in closed loop under the numpy path; a compiled observer and controller fed
    the same samples and estimates beside it. Yields both answers per sample."""
    from maglev_control.levitation import LevitationConfig, LevitationController
    from maglev_estimator.observer import Observer, ObserverConfig
    from maglev_sim.rig import Rig

    params = load_params(default_params_path())
    rig = Rig(params)
    rig.reset(seed=5)
    pairs = []
    for on in (False, True):
        obs = Observer(params, ObserverConfig(hall_steady="model", compiled=on))
        ctl = LevitationController(params, replace(LevitationConfig(), levitation_law=law, compiled=on))
        assert (obs.compiled, ctl.compiled) == (on, on)
        assert ctl.request("levitate", "") == (True, "")
        pairs.append((obs, ctl))
    (obs_a, ctl_a), (obs_b, ctl_b) = pairs
    for k in range(n):
        if fault is not None and k == fault[0]:
            rig.set_sensor_fault(fault[1], fault[2])
        s = rig.sample()
        est_a, est_b = obs_a.update(1e-3, s), obs_b.update(1e-3, s)
        cmd_a = ctl_a.update(1e-3, est_a, est_a.current)
        cmd_b = ctl_b.update(1e-3, est_a, est_a.current)   # the same estimate: the law alone
        yield k, (obs_a, est_a, ctl_a, cmd_a), (obs_b, est_b, ctl_b, cmd_b)
        rig.step(cmd_a, 1e-3)


@pytest.mark.parametrize("law", ["lqg", "lqi"])
def test_compiled_observer_and_law_answer_as_numpy_in_closed_loop(law):
    """Lift-off, levitation, then a Hall channel opens: the filter gates it, then goes on with
    the reduced design; every estimate and command agrees with numpy to rounding."""
    worst_x = worst_c = 0.0
    modes, outputs = set(), set()
    for k, (obs_a, est_a, ctl_a, cmd_a), (obs_b, est_b, ctl_b, cmd_b) in _closed_loop(law, (2000, "h2", "open")):
        worst_x = max(worst_x, float(np.max(np.abs(est_a.state - est_b.state))))
        assert est_b.nis == pytest.approx(est_a.nis, rel=1e-9, abs=1e-12), k
        assert (est_a.valid, est_a.fault) == (est_b.valid, est_b.fault), k
        assert cmd_b.enable == cmd_a.enable, k
        worst_c = max(worst_c, abs(cmd_b.coil_voltage - cmd_a.coil_voltage),
                      *(abs(b - a) for a, b in zip(cmd_a.slider_velocity, cmd_b.slider_velocity)))
        modes.add(ctl_a.mode_name)
        outputs.add(len(obs_b.outputs))
    assert {"liftoff", "levitate"} <= modes, modes
    assert outputs == {6, 7}, outputs            # the reduced filter ran, compiled
    assert worst_x < 1e-13 and worst_c < 1e-12, (worst_x, worst_c)   # (measured: 4e-16, 9e-16)


def test_compiled_must_be_a_bool_in_both_cores():
    from maglev_control.levitation import LevitationConfig
    from maglev_estimator.observer import Observer, ObserverConfig
    from maglev_model.validation import ParameterTypeError

    with pytest.raises(ParameterTypeError, match="compiled = 'no': expected true or false"):
        ObserverConfig(compiled="no")
    with pytest.raises(ParameterTypeError, match="compiled = 1: expected true or false"):
        LevitationConfig(compiled=1)
    obs = Observer(load_params(default_params_path()))
    with pytest.raises(ParameterTypeError, match="compiled = 'off': expected true or false"):
        obs.compiled = "off"
    assert obs.compiled                      # unchanged


def test_compiled_falls_back_where_there_is_no_steady_linear_filter():
    from maglev_estimator.observer import Observer, ObserverConfig

    params = load_params(default_params_path())
    for cfg in (ObserverConfig(steady_state=False), ObserverConfig(output_model="nonlinear")):
        obs = Observer(params, cfg)
        assert cfg.compiled and not obs.compiled   # the numpy path: the only one for these


def test_compiled_is_a_run_time_parameter_of_both_nodes(ros_env, config_dir):
    import rclpy
    from rclpy.parameter import Parameter
    from maglev_control.controller_node import ControllerNode
    from maglev_estimator.estimator_node import EstimatorNode

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    nodes = []
    try:
        est = EstimatorNode(context=ctx, namespace="/compiled_param", cli_args=[
            "--ros-args", "--params-file", str(config_dir / "estimator.yaml")])
        ctl = ControllerNode(context=ctx, namespace="/compiled_param", cli_args=[
            "--ros-args", "--params-file", str(config_dir / "controller.yaml")])
        nodes += [est, ctl]
        assert est.observer.compiled and ctl.core.compiled          # the YAML's default
        for node, get in ((est, lambda: est.observer.compiled), (ctl, lambda: ctl.core.compiled)):
            [r] = node.set_parameters([Parameter("compiled", value=False)])
            assert r.successful and get() is False
            [r] = node.set_parameters([Parameter("compiled", value="yes")])
            assert not r.successful and "expected 'Type.BOOL'" in r.reason and get() is False
            [r] = node.set_parameters([Parameter("compiled", value=True)])
            assert r.successful and get() is True
        assert est.config.compiled       # a filter rebuilt for another period keeps it
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
