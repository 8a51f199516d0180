"""Fidelity: the thesis's results, the product's linear predictions, the non-linear measurements (pure).

One :class:`Row` per quantity the product reproduces (``./maglev fidelity``):

- ``thesis``: the value the source prints (or a qualitative statement where
  it prints none), with its conditions (Table 2.1 and 4.1: continuous designs
  at the source's 10 kHz loop; Figs 4.9/4.10: the LQR, 10 ms pulses);
- ``predicted``: the product's own prediction for its own configuration,
  derived from the **linear** model and designs only: formulas of SPEC
  sections 4-5 from ``config/plant.yaml``, the continuous designs of
  Table 4.1, the discrete closed loop at the loop period with the one-sample
  delay simulated by :func:`scipy.signal.dlsim` (the LQG impulse response),
  the trajectory's spectrum at the natural frequency (the residual swing of
  an open-loop move), the per-axis servo loop on the linear axis model
  (:func:`maglev_control.servo.simulate_axis`);
- ``measured``: the non-linear model or the non-linear simulation through
  the offline loop (``maglev_bringup.offline``, a callable handed in: this
  module does not import ROS or the loop);
- ``tolerance``: relative (of ``|predicted|``) and absolute parts, the larger
  applies; a relative part above 15 % (:data:`WIDE_TOLERANCE`) needs a reason;
- ``passed``: ``|measured - predicted| <= tolerance`` and no rule broken (a
  missing reason fails the row, ``problems`` says which);
- ``deviation_from_thesis``: ``(measured - thesis) / |thesis|``; above 10 %
  (:data:`THESIS_DEVIATION_LIMIT`) the row must name the cause (the 1 kHz loop
  against 10 kHz, the LQG against the LQR, the saturating horizontal model...).

Every row that reproduces a closed-loop result names its levitation law
(``law``) and runs a scenario that sets it explicitly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

__all__ = ["Row", "RowError", "THESIS_DEVIATION_LIMIT", "WIDE_TOLERANCE", "FidelityContext",
           "build_rows", "format_table", "format_markdown", "summary", "plot_histories", "GROUPS"]

#: Deviation from the thesis above which a row must say why (fraction).
THESIS_DEVIATION_LIMIT = 0.10
#: Relative tolerance above which a row must say why (fraction).
WIDE_TOLERANCE = 0.15


class RowError(ValueError):
    """A row that cannot be built as the module docstring says (a scenario without its law...)."""


@dataclass
class Row:
    """One quantity: thesis, prediction, measurement, tolerance, verdict (module docstring)."""

    source: str
    quantity: str
    unit: str
    thesis: float | None
    thesis_conditions: str
    predicted: float
    measured: float
    rel_tol: float
    abs_tol: float = 0.0
    tolerance_reason: str = ""
    deviation_reason: str = ""
    law: str = ""
    predicted_by: str = ""
    measured_by: str = ""
    note: str = ""


    @property
    def tolerance(self) -> float:
        """The allowed ``|measured - predicted|`` (units of the row)."""
        return max(self.rel_tol * abs(self.predicted), self.abs_tol)

    @property
    def passed(self) -> bool:
        """Within the tolerance, and no rule broken (:meth:`problems`: a missing reason fails)."""
        return bool(math.isfinite(self.measured) and math.isfinite(self.predicted)
                    and abs(self.measured - self.predicted) <= self.tolerance and not self.problems())

    @property
    def deviation(self) -> float | None:
        """``(measured - thesis) / |thesis|``; None without a thesis number."""
        if self.thesis is None or self.thesis == 0 or not math.isfinite(self.measured):
            return None
        return (self.measured - self.thesis) / abs(self.thesis)

    def problems(self) -> list[str]:
        """What breaks the rules: a wide tolerance or a large deviation without a reason."""
        out = []
        if not (self.rel_tol >= 0 and self.abs_tol >= 0):
            out.append(f"tolerance = ({self.rel_tol!r}, {self.abs_tol!r}): expected >= 0")
        wide = self.rel_tol > WIDE_TOLERANCE or (
            self.abs_tol > WIDE_TOLERANCE * abs(self.predicted) and self.abs_tol > 0)
        if wide and not self.tolerance_reason:
            out.append(f"tolerance {self.tolerance:.3g} {self.unit} is more than "
                       f"{WIDE_TOLERANCE:.0%} of the prediction: expected a tolerance_reason")
        dev = self.deviation
        if dev is not None and abs(dev) > THESIS_DEVIATION_LIMIT and not self.deviation_reason:
            out.append(f"deviation from the thesis {dev:+.1%}: expected a deviation_reason "
                       f"(more than {THESIS_DEVIATION_LIMIT:.0%})")
        return out

    def as_dict(self) -> dict:
        """The JSON row (strict JSON: non-finite values are None)."""
        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)

        dev = self.deviation
        return {
            "source": self.source, "quantity": self.quantity, "unit": self.unit, "law": self.law or None,
            "thesis": {"value": num(self.thesis) if self.thesis is not None else None,
                       "conditions": self.thesis_conditions},
            "predicted": num(self.predicted), "predicted_by": self.predicted_by,
            "measured": num(self.measured), "measured_by": self.measured_by,
            "tolerance": {"value": num(self.tolerance), "relative": self.rel_tol, "absolute": self.abs_tol,
                          "reason": self.tolerance_reason or None},
            "passed": self.passed,
            "deviation_from_thesis": {"relative": num(dev) if dev is not None else None,
                                      "reason": self.deviation_reason or None},
            "note": self.note or None,
            "problems": self.problems(),
        }


# ----------------------------------------------------------------------------
# context: the product's configuration and the measured runs


@dataclass
class FidelityContext:
    """What the rows are built from.

    Parameters
    ----------
    params : ``maglev_model.params.ModelParams`` (config/plant.yaml).
    controller : flat controller parameters (config/controller.yaml).
    estimator : flat estimator parameters as the offline loop runs them.
    run : ``run(scenario_name, **overrides) -> OfflineResult`` (``maglev_bringup.offline.run``).
    scenario : ``scenario(name) -> OfflineScenario`` (``maglev_bringup.offline.load_scenario``).
    """

    params: Any
    controller: Mapping[str, Any]
    estimator: Mapping[str, Any]
    run: Callable[..., Any]
    scenario: Callable[[str], Any]
    sim_options: Callable[..., Any] | None = None  #: ``sim_options(overrides) -> SimOptions``
    _runs: dict = field(default_factory=dict)
    #: ``{(scenario, sim overrides): (t, y)}``: the predicted y histories, for the plots
    curves: dict = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float(self.controller.get("loop_period", 1.0e-3))

    def measured(self, name: str, controller: Mapping[str, Any] | None = None,
                 duration: float | None = None, **sim: Any) -> Any:
        """The offline run of scenario ``name`` with simulator overrides ``sim``, controller
        overrides and duration (each combination runs once)."""
        key = (name, tuple(sorted(sim.items())))
        if controller or duration is not None:
            key += (tuple(sorted(dict(controller or {}).items())), duration)
        if key not in self._runs:
            kw: dict = {}
            if sim:
                kw["sim"] = sim
            if controller:
                kw["controller"] = dict(controller)
            if duration is not None:
                kw["duration"] = duration
            self._runs[key] = self.run(name, **kw)
        return self._runs[key]

    def law(self, name: str) -> str:
        """The levitation law the scenario sets (every thesis scenario names one)."""
        law = dict(self.scenario(name).controller).get("levitation_law")
        if not law:
            raise RowError(f"scenario {name}: expected an explicit controller.levitation_law "
                           "(the default law may change)")
        return str(law)


# ----------------------------------------------------------------------------
# linear predictions


def _weights(ctx: FidelityContext):
    from maglev_control.design import controller_weights_from_dict

    return controller_weights_from_dict(ctx.controller)


def _observer_config(ctx: FidelityContext):
    from maglev_estimator.observer import ObserverConfig

    return ObserverConfig.from_mapping(dict(ctx.estimator))


def lqg_closed_loop(params: Any, weights: Any, observer_config: Any, dt: float,
                    vibration_control: bool = True, q_integral: float | None = None,
                    disturbances: bool = False) -> tuple:
    """The discrete LQG loop with the one-sample delay, force input (linear, SPEC sections 5, 7).

    Plant ``x+ = Ad x + Bd a + Ed f``, latched command ``a+ = c``, controller
    :func:`maglev_control.margins.controller_lqg` (the filter and LQR the
    nodes run); ``vibration_control=False`` zeroes the slider commands (and
    the controller's memory of them, as the reported command is 0).

    ``q_integral``: the LQI (6.2)-(6.7) with that integral weight instead of
    the LQG (the integral of the measured current's error is a controller state).

    Returns
    -------
    Acl : (n, n) closed-loop matrix; Bcl : (n, 3) force input (N on x, y, z);
    n_plant : 9, the plant deviations come first (``maglev_model.signals.State``);
    with ``disturbances``: also ``Bb`` (n, 7), an offset on each output (the
    Hall biases are columns 1-4, V), and ``Be`` (n,), a coil-voltage error (V).
    """
    from maglev_control.design import design_discrete_lqr
    from maglev_control.margins import controller_lqg
    from maglev_estimator.observer import design_filter
    from maglev_model.linear import discretize_matrices, linear_model
    from maglev_model.signals import State

    lm = linear_model(params)
    A, B = np.asarray(lm.A), np.asarray(lm.B)
    E = np.zeros((9, 3))
    m = params.plant.m
    E[State.X_DOT, 0] = E[State.Y_DOT, 1] = E[State.Z_DOT, 2] = 1.0 / m
    Ad, BEd = discretize_matrices(A, np.hstack([B, E]), dt)
    Bd, Ed = BEd[:, :3], BEd[:, 3:]
    f = design_filter(params, observer_config, dt)
    if q_integral is None:
        lqr = design_discrete_lqr(params, weights, dt, delay=1)
        ctrl = controller_lqg(f.Ad, f.Bd, f.C, f.M, lqr.Kx, lqr.Ku, dt)
    else:
        from maglev_control.lqi import design_discrete_lqi

        lqi = design_discrete_lqi(params, weights, q_integral, dt)
        ctrl = controller_lqg(f.Ad, f.Bd, f.C, f.M, lqi.Kx, lqi.Ku, dt, Kw=lqi.Kw)
    Ak, Bk, Ck, Dk = (np.array(a, dtype=float) for a in ctrl)
    if not vibration_control:
        memory = f.Ad.shape[0] + 3 + np.array([1, 2])   # the c_{k-1} rows of uy, uz
        Ak[memory] = 0.0
        Bk[memory] = 0.0
        Ck[1:] = 0.0
        Dk[1:] = 0.0
    C = np.asarray(f.C)[:, :9]
    nk = Ak.shape[0]
    n = 9 + 3 + nk
    Acl = np.zeros((n, n))
    Acl[:9, :9] = Ad
    Acl[:9, 9:12] = Bd
    Acl[9:12, :9] = Dk @ C
    Acl[9:12, 12:] = Ck
    Acl[12:, :9] = Bk @ C
    Acl[12:, 12:] = Ak
    Bcl = np.zeros((n, 3))
    Bcl[:9] = Ed
    if not disturbances:
        return Acl, Bcl, 9
    Bb = np.zeros((n, C.shape[0]))
    Bb[9:12] = Dk
    Bb[12:] = Bk
    Be = np.zeros(n)
    Be[:9] = Bd[:, 0]
    return Acl, Bcl, 9, Bb, Be


def _force_sequence(t: np.ndarray, events: Iterable[Any]) -> np.ndarray:
    """External force per sample (N), held over each period, from the scenario's force events."""
    f = np.zeros((t.size, 3))
    for e in events:
        if e.action != "force":
            continue
        force = np.asarray(e.args.get("force", (0.0, 0.0, 0.0)), dtype=float)
        kind = e.args.get("kind", "impulse")
        if kind == "impulse":
            on = (t >= e.t - 1e-9) & (t < e.t + float(e.args.get("duration", 0.0)) - 1e-9)
        elif kind == "step":
            on = t >= e.t - 1e-9
        else:
            continue
        f[on] += force
    return f


def linear_truth(params: Any, t: np.ndarray, xp: np.ndarray) -> np.ndarray:
    """The (N, 11) non-linear-state layout of linear deviations ``xp`` (N, 9) (metrics input).

    Slider positions are the integrals of the slider velocities (trapezoid).
    """
    from maglev_model.dynamics import equilibrium_state
    from maglev_model.signals import NLState, State

    out = np.tile(np.asarray(equilibrium_state(params), dtype=float), (t.size, 1))
    for nl, lin in ((NLState.X, State.X), (NLState.X_DOT, State.X_DOT), (NLState.Y, State.Y),
                    (NLState.Y_DOT, State.Y_DOT), (NLState.Z, State.Z), (NLState.Z_DOT, State.Z_DOT),
                    (NLState.YS_DOT, State.YS_DOT), (NLState.ZS_DOT, State.ZS_DOT)):
        out[:, nl] = out[:, nl] + xp[:, lin]
    out[:, NLState.I] = out[:, NLState.I] + xp[:, State.I]
    for pos, vel in ((NLState.YS, NLState.YS_DOT), (NLState.ZS, NLState.ZS_DOT)):
        v = xp[:, State.YS_DOT if vel == NLState.YS_DOT else State.ZS_DOT]
        out[:, pos] = out[0, pos] + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return out


def predict_impulses(ctx: FidelityContext, name: str) -> dict:
    """Linear prediction of an impulse scenario: ``run_summary`` of the dlsim histories.

    The same metric code as the measured run (:func:`maglev_analysis.metrics.run_summary`)
    on the linear discrete LQG loop's response to the scenario's force events.
    """
    import scipy.signal

    from .metrics import run_summary

    sc = ctx.scenario(name)
    vc = bool(dict(sc.controller).get("vibration_control", True))
    Acl, Bcl, _ = lqg_closed_loop(ctx.params, _weights(ctx), _observer_config(ctx), ctx.dt, vc)
    n = int(round(sc.duration / ctx.dt)) + 1
    t = np.arange(n) * ctx.dt
    u = _force_sequence(t, sc.events)
    Csel = np.eye(Acl.shape[0])[:9]
    _, y, _ = scipy.signal.dlsim((Acl, Bcl, Csel, np.zeros((9, 3)), ctx.dt), u, t=t)
    truth = linear_truth(ctx.params, t, np.asarray(y))
    mode = np.full(n, 2)  # LEVITATE throughout
    m = run_summary(t, truth, None, mode, None, sc.events, [], [])
    return {"t": t, "truth": truth, "metrics": m}


def residual_swing_from_spectrum(params: Any, move: Any, settle_from: float = 0.5) -> float:
    """Residual swing of an open-loop move from the trajectory's spectrum at the natural frequency.

    The ball relative to the magnet obeys ``y'' + 2 zeta w y' + w^2 y = -a_s(t)``
    (2.15) with the slider acceleration ``a_s``; after the move (planned end
    ``T``) its free swing has the complex amplitude
    ``|int_0^T a_s(tau) exp(-s (T - tau)) dtau| / w_d`` with ``s = zeta w - j w_d``.
    The residual-swing metric (max about the mean from ``T + settle_from``)
    then reads that amplitude damped over ``settle_from`` seconds. The slider
    lag ``1/(T_s s + 1)`` (2.23) scales it by ``|1/(1 + j w T_s)|``.

    Parameters
    ----------
    params : ModelParams; move : ``maglev_control.trajectory.PlanarMove`` (y axis used).
    settle_from : start of the metric's window after the planned end (s).

    Returns
    -------
    float : predicted residual swing (m).
    """
    pl = params.plant
    w = math.sqrt(pl.k_y / pl.m)
    zeta = pl.c_y / (2.0 * math.sqrt(pl.m * pl.k_y))
    wd = w * math.sqrt(1.0 - zeta ** 2)
    T = float(move.duration)
    tau = np.linspace(0.0, T, 200001)
    a = move.path.acceleration(tau) * float(move.direction[0])
    kern = np.exp(-(zeta * w - 1j * wd) * (T - tau))
    amp = abs(np.trapezoid(a * kern, tau)) / wd
    lag = 1.0 / abs(1.0 + 1j * w * pl.T)
    return float(amp * lag * math.exp(-zeta * w * settle_from))


def _planned(ctx: FidelityContext, name: str):
    """The scenario's (first) move as planned by the product: ``(start, PlanarMove)``."""
    from maglev_control.trajectory import plan_move

    sc = ctx.scenario(name)
    (mv,) = [e for e in sc.events if e.action == "move"][:1]
    period = float(mv.args.get("period", 0.0)) or float(ctx.params.plant.natural_period)
    return mv.t, plan_move(mv.args["distance_y"], mv.args["distance_z"], mv.args["max_speed"], period)


def predict_servo_move(ctx: FidelityContext, name: str, mode: str, plant_period: float | None = None) -> dict:
    """Linear per-axis prediction of a conveyance scenario with a servo (y axis).

    :func:`maglev_control.servo.simulate_axis` on the linear axis model with the
    delay: the planned velocity as the reference, the scenario's y forces.
    Returns the residual swing and the creep / final error the metrics define.
    """
    from maglev_control.servo import ServoWeights, design_servo, simulate_axis

    from .metrics import residual_swing

    c = ctx.controller
    weights = ServoWeights(tuple(c.get("conveyor.servo_q", (50.0, 50.0, 200.0))),
                           float(c.get("conveyor.servo_r", 200.0)),
                           float(dict(ctx.scenario(name).controller).get(
                               "servo_W", c.get("conveyor.servo_w", 1000.0))))
    design = design_servo(ctx.params, ctx.dt, weights, "y")
    sc = ctx.scenario(name)
    start, move = _planned(ctx, name)
    n = int(round(sc.duration / ctx.dt)) + 1
    t = np.arange(n) * ctx.dt
    r = np.where(t >= start - 1e-9, move.path.velocity(np.clip(t - start, 0.0, None)) * move.direction[0], 0.0)
    force = _force_sequence(t, sc.events)[:, 1]
    out = simulate_axis(design, mode, r, force=force)
    ctx.curves[(name, ())] = (t, out["y"])
    end = start + move.duration
    rs = residual_swing(t, out["y"], end, (float(c.get("conveyor.swing_window_start", 0.5)),
                                           float(c.get("conveyor.swing_window_end", 2.5))))
    win = (t >= end + 0.5) & (t <= end + 2.5)
    creep = float(np.mean(out["ys_dot"][win])) if win.any() else math.nan
    return {"t": t, "y": out["y"], "ys": out["ys"], "ys_dot": out["ys_dot"], "residual_swing": float(rs),
            "creep": creep, "final_error": float(abs(np.mean(out["ys"][win]) - move.distance[0])),
            "bracket": out["bracket"], "end": end}


# ----------------------------------------------------------------------------
# measured quantities from the non-linear runs


def free_swing(t: np.ndarray, y: np.ndarray, t0: float, t1: float) -> tuple[float, float]:
    """Period (s) and damping ratio of a free swing in ``[t0, t1]``.

    Period: the mean spacing of the upward zero crossings (interpolated) about
    the window's mean; damping: the log decrement of the successive peaks,
    ``zeta = delta / sqrt(4 pi^2 + delta^2)`` with ``delta`` the least-squares
    slope of ``log |peak|`` per period.
    """
    sel = (t >= t0) & (t <= t1)
    tt, yy = t[sel], y[sel] - np.mean(y[sel])
    up = np.nonzero((yy[:-1] < 0) & (yy[1:] >= 0))[0]
    tc = tt[up] - yy[up] * (tt[up + 1] - tt[up]) / (yy[up + 1] - yy[up])
    period = float(np.mean(np.diff(tc)))
    peaks = np.array([np.max(yy[a:b]) for a, b in zip(up[:-1], up[1:])])
    k = np.arange(peaks.size)
    delta = -np.polyfit(k, np.log(peaks), 1)[0]
    return period, float(delta / math.sqrt(4 * math.pi ** 2 + delta ** 2))


def _metric(res: Any, *keys: str) -> float:
    v: Any = res.metrics
    for k in keys:
        v = v[k] if isinstance(v, Mapping) else v[int(k)]
    return math.nan if v is None else float(v)


# ----------------------------------------------------------------------------
# the rows, by group

#: The thesis' conveyance simulations (Figs 5.9-5.18) drive the linear horizontal model (5.23):
#: their scenario files set ``sim.horizontal_model: linear`` (the simulator's default
#: ``saturating`` restoring force softens beyond +-3 mm, an assumption); checked per row.
LINEAR_HORIZONTAL = "; simulator horizontal_model: linear, the thesis' (5.23), as the scenario sets"


def _thesis_run(ctx: FidelityContext, name: str) -> Any:
    """The offline run of a thesis conveyance scenario, which must set the linear horizontal model."""
    if dict(ctx.scenario(name).sim).get("horizontal_model") != "linear":
        raise RowError(f"scenario {name}: expected sim.horizontal_model: linear (the thesis' (5.23))")
    return ctx.measured(name)

REASON_1KHZ = ("the product runs the LQG at 1 kHz with the one-sample delay (docs/architecture.md); "
               "the thesis' value is the continuous LQR at its 10 kHz loop")


def rows_table_2_1(ctx: FidelityContext) -> list[Row]:
    """Table 2.1's derived constants: formula from the plant file against the non-linear model's Jacobian."""
    from maglev_model.dynamics import numerical_jacobian
    from maglev_model.signals import Input, State

    p = ctx.params.plant
    A, B = numerical_jacobian(ctx.params)
    X = p.X0 + p.X1
    I = p.I_eq
    L1_meas = 1.0 / B[State.I, Input.E]
    rows = []
    by = "formulas below Table 2.1 from config/plant.yaml at I_eq"
    mb = "central-difference Jacobian of the non-linear model (2.21)-(2.22) at the equilibrium"
    dev_i = ("the product holds the ball with I_eq = X sqrt(m g / k) = 0.7650 A from the fitted k, X0; "
             "the thesis prints I1 = 0.764 A")
    for q, unit, th, pred, meas in (
            ("k_x = 2 k I^2 / X^3", "N/m", 172.0, 2 * p.k * I ** 2 / X ** 3, A[State.X_DOT, State.X] * p.m),
            ("k_i = -2 k I / X^2", "N/A", -1.63, -2 * p.k * I / X ** 2, A[State.X_DOT, State.I] * p.m),
            ("k_v = Q I / X^2", "N s/m", 1.25, p.Q * I / X ** 2, A[State.I, State.X_DOT] * L1_meas),
            ("L1 = Q / X + L0", "H", 0.131, p.Q / X + p.L0, L1_meas),
            ("R / L1 (coil pole)", "1/s", 4.57 / 0.131, p.R / (p.Q / X + p.L0), -A[State.I, State.I])):
        rows.append(Row("Table 2.1", q, unit, th, "printed (rounded to 3 digits)", float(pred), float(meas),
                        rel_tol=1e-3, predicted_by=by, measured_by=mb, deviation_reason=dev_i))
    return rows


def _pole_rows(source: str, kind: str, thesis: Sequence[complex], predicted: np.ndarray,
               measured: np.ndarray, conditions: str, by: str, mb: str, reason: str = "") -> list[Row]:
    rows = []
    for th in thesis:
        ip = int(np.argmin(np.abs(predicted - th)))
        im = int(np.argmin(np.abs(measured - th)))
        parts = [("real part", th.real, predicted[ip].real, measured[im].real)]
        if abs(th.imag) > 0:
            parts.append(("imaginary part", abs(th.imag), abs(predicted[ip].imag), abs(measured[im].imag)))
        for what, tv, pv, mv in parts:
            rows.append(Row(source, f"{kind} pole {th:.4g} ({what})".replace("(", "(", 1), "rad/s", float(tv),
                            conditions, float(pv), float(mv), rel_tol=0.01, predicted_by=by, measured_by=mb,
                            deviation_reason=reason))
    return rows


def rows_table_4_1(ctx: FidelityContext) -> list[Row]:
    """Table 4.1: the continuous LQR and observer poles of the product's design.

    Predicted: the design on the linear model (2.39) with the weights of
    config/controller.yaml and estimator.yaml; measured: the same design on
    the Jacobian of the non-linear model (what the linear model stands for).
    """
    from maglev_control.design import design_lqr
    from maglev_estimator.observer import design_filter
    from maglev_model import synthesis
    from maglev_model.dynamics import numerical_jacobian

    w = _weights(ctx)
    lqr = design_lqr(ctx.params, w)
    A, B = numerical_jacobian(ctx.params)
    lqr_meas = synthesis.lqr_continuous(A, B, np.diag(w.q_diag), np.diag(w.r_diag))[2]
    f = design_filter(ctx.params, replace(_observer_config(ctx), augmented=False), ctx.dt)
    obs_pred = f.continuous_poles()
    obs_meas = synthesis.kalman_continuous(A, f.C, f.Qc, f.Rd)[2]
    cond = "continuous design (the thesis' 10 kHz loop)"
    rows = _pole_rows("Table 4.1", "LQR", [-1.50e3, complex(-62.9, 16.5), -41.2, complex(-2.58, 15.0)],
                      np.asarray(lqr.poles), lqr_meas, cond, "control.lqr on (A_p, B_p) of (2.39)",
                      "the same weights on the non-linear model's Jacobian")
    rows += _pole_rows("Table 4.1", "observer", [-1.50e4, -4.58e3, -1.00e3, -954.0, -76.1, -31.6],
                       np.asarray(obs_pred), obs_meas, cond + "; Q_k, R_k of config/estimator.yaml",
                       "continuous Kalman (4.2)-(4.5) on (A_p, C_p)",
                       "the same weights on the non-linear model's Jacobian",
                       reason="")
    return rows


def rows_free_swing(ctx: FidelityContext) -> list[Row]:
    """T_y and the damping ratio: from the plant file against the non-linear run's free swing."""
    name = "impulse_no_vibration_control"
    res = ctx.measured(name)
    from maglev_model.signals import NLState

    period, zeta = free_swing(res.t, res.truth[:, NLState.Y], 1.2, 4.45)
    p = ctx.params.plant
    law = ctx.law(name)
    mb = f"zero crossings / log decrement of y after the 1.0 s impulse, offline {name}"
    return [
        Row("Sec. 2.4 / 5.1", "natural period T_y = 2 pi sqrt(m / k_y)", "s", 0.400, "k_y = 15.7 N/m, m = 63.7 g",
            2 * math.pi * math.sqrt(p.m / p.k_y), period, rel_tol=0.02, law=law,
            tolerance_reason=("the horizontal restoring force is linear only within +-3 mm and softens "
                              "with the amplitude (SPEC section 3): the 1.5 mm swing runs ~1 % slower"),
            predicted_by="config/plant.yaml", measured_by=mb),
        Row("Sec. 2.4", "horizontal damping ratio zeta = c_y / (2 sqrt(m k_y))", "-", 3.99e-3,
            "c_y = 7.97e-3 N s/m", p.c_y / (2 * math.sqrt(p.m * p.k_y)), zeta, rel_tol=0.10,
            law=law, predicted_by="config/plant.yaml", measured_by=mb),
    ]


def rows_impulses(ctx: FidelityContext) -> list[Row]:
    """Figs 4.9/4.10: peaks and ring-down, linear discrete LQG loop against the non-linear run."""
    rows = []
    for name, fig, vc in (("impulse_vibration_control", "Fig. 4.10", True),
                          ("impulse_no_vibration_control", "Fig. 4.9", False)):
        res = ctx.measured(name)
        law = ctx.law(name)
        lin = predict_impulses(ctx, name)
        pred, mm = lin["metrics"], res.metrics
        ctx.curves[(name, ())] = (lin["t"], lin["truth"][:, 2])
        by = f"scipy.signal.dlsim of the discrete {law.upper()} loop at {ctx.dt * 1e3:g} ms with the delay"
        mb = f"offline {name} (non-linear rig, observer, controller)"
        cond = "LQR, 10 kHz, 10 ms pulses 0.10/0.15/0.20 N (SPEC section 7)"
        rows.append(Row(fig, "peak |x|", "m", 0.23e-3 if vc else None, cond if vc else "not printed",
                        pred["max_abs_x_m"], mm["max_abs_x_m"], rel_tol=0.10, law=law, predicted_by=by,
                        tolerance_reason=("the linear loop has neither the sensor noise (the run's x carries "
                                          "its noise-driven motion) nor the force's curvature at 0.6 mm "
                                          "(k (i/(X + x))^2, x/X = 8 %)"),
                        measured_by=mb, deviation_reason=REASON_1KHZ + ": the vertical loop's delay and "
                        "the observer's filtering double the LQR's peak" if vc else ""))
        for ax, th in (("y", 1.1e-3), ("z", 1.5e-3)):
            r0p, r0m = pred["ring_down"][0], mm["ring_down"][0]
            rows.append(Row(fig, f"peak |{ax}| after the 1.0 s impulse", "m", th if vc else None,
                            cond if vc else "not printed: rings (zeta = 0.004)",
                            r0p[f"peak_{ax}_m"], r0m[f"peak_{ax}_m"], rel_tol=0.05, law=law,
                            predicted_by=by, measured_by=mb))
            if vc:
                rows.append(Row(fig, f"{ax} swing to 10 % after the 1.0 s impulse", "s", 0.9,
                                "LQR horizontal poles -2.58 +- 15.0j", r0p[ax], r0m[ax], rel_tol=0.05,
                                law=law, predicted_by=by + " (the same ring_down_time)", measured_by=mb,
                                deviation_reason=""))
            else:
                from maglev_model.signals import NLState

                col = NLState.Y if ax == "y" else NLState.Z
                frac_p = _remaining(lin["t"], lin["truth"][:, col])
                frac_m = _remaining(res.t, res.truth[:, col])
                rows.append(Row(fig, f"{ax} swing 3 s after the impulse / its peak", "-",
                                math.exp(-3.99e-3 * 15.70 * 3.0), "free swing, zeta = 3.99e-3: exp(-zeta w_n 3 s)",
                                frac_p, frac_m, rel_tol=0.05, law=law, predicted_by=by, measured_by=mb))
    return rows


def _remaining(t: np.ndarray, y: np.ndarray, t0: float = 1.0, after: float = 3.0) -> float:
    """Swing amplitude ``after`` s past ``t0`` (one period's max) over the peak after ``t0``."""
    base = float(np.mean(y[(t >= t0 - 0.2) & (t < t0)]))
    peak = float(np.max(np.abs(y[(t >= t0) & (t < t0 + 1.0)] - base)))
    late = float(np.max(np.abs(y[(t >= t0 + after) & (t < t0 + after + 0.41)] - base)))
    return late / peak


def rows_moves(ctx: FidelityContext) -> list[Row]:
    """Figs 5.9-5.13 open loop: residual swing, from the trajectory's spectrum and measured."""
    from maglev_model.signals import NLState

    rows = []
    for name, fig, th_text in (
            ("conveyance_250mm_225mms", "Fig. 5.9", "no swing after the move (250 mm, 225 mm/s)"),
            ("conveyance_150mm_225mms", "Fig. 5.10", "no swing after the move (150 mm, V_m 187.5 mm/s)"),
            ("conveyance_250mm_150mms", "Fig. 5.11", "no swing after the move (250 mm, 150 mm/s)"),
            ("conveyance_period_0p3_open", "Fig. 5.12", "swings after the move (Ty assumed 0.3 s)"),
            ("conveyance_period_0p5_open", "Fig. 5.13", "swings after the move (Ty assumed 0.5 s)")):
        res = _thesis_run(ctx, name)
        law = ctx.law(name)
        _, move = _planned(ctx, name)
        pred = predict_servo_move(ctx, name, "none")["residual_swing"]
        meas = _metric(res, "residual_swing_m", "y")
        matched = "0p" not in name
        note = (f"the trajectory's spectrum at w_n gives a free-swing amplitude of "
                f"{residual_swing_from_spectrum(ctx.params, move) * 1e6:.3g} um")
        if not matched:
            sat = _metric(ctx.measured(name, horizontal_model="saturating"), "residual_swing_m", "y")
            note += f"; with the simulator's default saturating horizontal force the run measures {sat * 1e3:.3g} mm"
        rows.append(Row(fig, "residual swing y after the move (open loop)", "m", None, th_text, pred, meas,
                        rel_tol=0.05, abs_tol=2e-6 if matched else 0.0,
                        tolerance_reason=("the matched trajectory leaves ~0 swing: 2 um absolute covers the "
                                          "slider's sampled command and the vertical loop's coupling")
                        if matched else "",
                        law=law, predicted_by="simulate_axis 'none' (the slider follows the planned velocity, "
                                              "linear axis (2.15), (2.23), delay)",
                        measured_by=f"offline {name}: residual_swing metric" + LINEAR_HORIZONTAL, note=note))
        if name == "conveyance_150mm_225mms":
            rows.append(Row(fig, "effective V_m = y_ref / (2 Ty)", "m/s", 0.1875, "Ty = 0.4 s",
                            float(move.params.max_speed), float(np.max(res.truth[:, NLState.YS_DOT])),
                            rel_tol=0.01, law=law, predicted_by="maglev_control.trajectory.plan_move",
                            measured_by=f"offline {name}: peak slider speed"))
    return rows


def rows_mismatch(ctx: FidelityContext) -> list[Row]:
    """Figs 5.12-5.16: open loop against the 2-DOF servo for Ty errors of 0.3 and 0.5 s, and their ratio."""
    rows = []
    for ty in ("0p3", "0p4", "0p5"):
        name_o, name_s = f"conveyance_period_{ty}_open", f"conveyance_2dof_period_{ty}"
        if ty == "0p4":   # Fig. 5.15: the natural period, the smallest swing
            law = ctx.law(name_s)
            rows.append(Row("Fig. 5.15", "residual swing y, 2-DOF servo, Ty assumed 0.4 s", "m", None,
                            "the smallest swing of Figs 5.14-5.16", predict_servo_move(ctx, name_s, "2dof")[
                                "residual_swing"],
                            _metric(_thesis_run(ctx, name_s), "residual_swing_m", "y"),
                            rel_tol=0.10, abs_tol=5e-6, law=law,
                            predicted_by="maglev_control.servo.simulate_axis (linear axis, delay)",
                            measured_by=f"offline {name_s}" + LINEAR_HORIZONTAL))
            continue
        law = ctx.law(name_s)
        _, move = _planned(ctx, name_o)
        pred_o = predict_servo_move(ctx, name_o, "none")["residual_swing"]
        pred_s = predict_servo_move(ctx, name_s, "2dof")["residual_swing"]
        meas_o = _metric(_thesis_run(ctx, name_o), "residual_swing_m", "y")
        meas_s = _metric(_thesis_run(ctx, name_s), "residual_swing_m", "y")
        fig = {"0p3": "Fig. 5.14", "0p5": "Fig. 5.16"}[ty]
        rows.append(Row(fig, f"residual swing y, 2-DOF servo, Ty assumed {ty.replace('p', '.')} s", "m", None,
                        "the servo suppresses the swing", pred_s, meas_s, rel_tol=0.10, abs_tol=5e-6,
                        law=law, predicted_by="maglev_control.servo.simulate_axis (linear axis, delay)",
                        measured_by=f"offline {name_s}" + LINEAR_HORIZONTAL))
        rows.append(Row("Figs 5.12-5.16", f"swing reduction open / 2-DOF, Ty assumed {ty.replace('p', '.')} s",
                        "-", None, "2-DOF much smaller than open loop", pred_o / pred_s, meas_o / meas_s,
                        rel_tol=0.15, law=law, predicted_by="the two predictions above",
                        measured_by="the two measurements above"))
    return rows


def _after_move(t: np.ndarray, ys: np.ndarray, ys_dot: np.ndarray, start: float, end: float,
                distance: float, travel: Sequence[float], window: tuple[float, float] = (0.5, 2.5),
                stop_tolerance: float = 1.0e-3) -> tuple[float, float]:
    """Creep speed (mean slider speed, m/s) and offset (|travel - distance|, m) in the settle window.

    The window ends where the slider comes within ``stop_tolerance`` of a travel stop
    (``travel`` = (min, max), m): a creeping servo reads 0 there (as the creep metric of
    ``./maglev simulate`` leaves those samples out).
    """
    at_stop = (ys <= travel[0] + stop_tolerance) | (ys >= travel[1] - stop_tolerance)
    stop_t = float(t[np.argmax(at_stop)]) if at_stop.any() else math.inf
    sel = (t >= end + window[0]) & (t <= min(end + window[1], stop_t))
    base = float(np.interp(start, t, ys))
    return float(np.mean(ys_dot[sel])), float(abs(np.mean(ys[sel]) - base - distance))


def rows_servos(ctx: FidelityContext) -> list[Row]:
    """Figs 5.17/5.18: the four servos under the 0.05 N step: creep speed and steady offset.

    Both over the settle window up to the slider's travel stop (the optimal servo
    creeps into the +0.3 m stop within the window).
    """
    from maglev_model.signals import NLState

    rows = []
    for name, fig, mode, text in (
            ("conveyance_step_disturbance_none", "Fig. 5.17", "none", "no vibration control: oscillates"),
            ("conveyance_step_disturbance_optimal", "Fig. 5.17", "optimal", "optimal servo: an offset remains"),
            ("conveyance_step_disturbance_integral", "Fig. 5.18", "integral",
             "integral servo (F1 = 0): tracks, damps worse"),
            ("conveyance_step_disturbance_two_dof", "Fig. 5.18", "2dof", "2-DOF: damps and nearly tracks")):
        res = _thesis_run(ctx, name)
        law = ctx.law(name)
        pred = predict_servo_move(ctx, name, mode)
        start, move = _planned(ctx, name)
        travel = tuple(ctx.sim_options(dict(ctx.scenario(name).sim)).slider_travel_y)
        creep_m, off_m = _after_move(res.t, res.truth[:, NLState.YS], res.truth[:, NLState.YS_DOT], start,
                                     pred["end"], float(move.distance[0]), travel)
        creep_p, off_p = _after_move(pred["t"], pred["ys"] + float(res.truth[0, NLState.YS]), pred["ys_dot"],
                                     start, pred["end"], float(move.distance[0]), travel)
        by = f"maglev_control.servo.simulate_axis ({mode}, linear axis, delay, 0.05 N from 2.5 s)"
        mb = f"offline {name}" + LINEAR_HORIZONTAL
        why = ""
        rows.append(Row(fig, f"creep speed after the move, servo {mode}", "m/s", None, text, creep_p, creep_m,
                        rel_tol=0.10, abs_tol=0.2e-3,
                        tolerance_reason="0.2 mm/s absolute: the encoder-quantised speed averaged over 2 s" + why,
                        law=law, predicted_by=by, measured_by=mb))
        rows.append(Row(fig, f"steady offset of the slider, servo {mode}", "m", None, text, off_p, off_m,
                        rel_tol=0.10, abs_tol=0.2e-3,
                        tolerance_reason=("0.2 mm absolute: the servos that track leave ~0; what remains is "
                                          "the estimate's noise through the servo and the encoder quantum"),
                        law=law, predicted_by=by, measured_by=mb))
    return rows


def rows_w0(ctx: FidelityContext) -> list[Row]:
    """The nominal 2-DOF servo equals W = 0 (the integral stays idle), on the path that ships.

    Predicted: the bracket of the linear loop stays 0 (exactly, to rounding), so
    W = 1000 and W = 0 give one slider trajectory. Measured: the largest
    difference of the slider position between the non-linear runs at W = 1000
    and W = 0 (``integrate_encoder_travel`` and ``bracket_from_rest`` as
    config/controller.yaml ships them), and the 2-DOF bracket's size.
    """
    from maglev_model.signals import NLState

    name = "conveyance_2dof_period_0p4"
    c = ctx.controller
    law = ctx.law(name)
    a = _thesis_run(ctx, name)
    b = ctx.measured(name, controller={"servo_W": 0.0})
    p1000 = predict_servo_move(ctx, name, "2dof")
    p0 = predict_servo_move(ctx, name, "optimal")
    diff_p = float(np.max(np.abs(p1000["ys"] - p0["ys"])))
    diff_m = float(np.max(np.abs(a.truth[:, NLState.YS] - b.truth[:, NLState.YS])))
    shipped = (f"integrate_encoder_travel: {c.get('conveyor.integrate_encoder_travel')}, "
               f"bracket_from_rest: {c.get('conveyor.bracket_from_rest')}")
    return [Row("Sec. 5.3 (5.37)", "max |ys(W = 1000) - ys(W = 0)| over the move", "m", 0.0,
                "exact model, no disturbance: the bracket stays 0 and 2-DOF = optimal servo",
                diff_p, diff_m, rel_tol=0.0, abs_tol=0.1e-3,
                tolerance_reason=("approximate on the shipped path (" + shipped + "): the bracket is fed by "
                                  "the estimate (31 um noise) and the encoder's travel, not the model's "
                                  "state, so the integral sees noise (0.05 mm measured); 0.1 mm bounds what it makes of it"),
                law=law, predicted_by="simulate_axis 2dof (W = 1000) against optimal (W = 0): 0 to rounding",
                measured_by=f"offline {name}, W = 1000 against servo_W = 0")]


def _drift_runs(ctx: FidelityContext, name: str) -> tuple[Any, float]:
    """The 60 min drift scenario compressed 30x: drift time constants 30 s, 120 s simulated.

    The drifts are first order towards their settled values (config/sim.yaml), so
    at 120 s with tau 30 s they have reached exactly what 60 min with 900 s gives
    (1 - e^-4 = 98.2 %); the loop (poles faster than 2.5 rad/s) follows both
    quasi-statically. Returns the run and that fraction.
    """
    opts = ctx.sim_options(dict(ctx.scenario(name).sim))
    tau = float(opts.hall_drift_tau)
    if float(opts.resistance_drift_tau) != tau:
        raise RowError(f"{name}: the compression needs equal drift time constants")
    factor = 30.0
    run = ctx.measured(name, duration=float(ctx.scenario(name).duration) / factor,
                       hall_drift_tau=tau / factor, resistance_drift_tau=tau / factor)
    return run, 1.0 - math.exp(-float(ctx.scenario(name).duration) / tau)


def rows_drift(ctx: FidelityContext) -> list[Row]:
    """Figs 6.9/6.10: LQG against LQI over 60 min of drift: the gap change and the estimate's drift.

    Predicted: the DC gain of the discrete loop (LQG, or LQI with its current
    integral) from the settled Hall biases and the coil-voltage error
    ``-dR I_eq`` of the resistance drift, times the fraction reached at 60 min.
    """
    from maglev_control.design import controller_weights_from_dict
    from maglev_model.signals import NLState, State

    rows = []
    for name, fig in (("drift_lqg_60min", "Fig. 6.9"), ("drift_lqi_60min", "Fig. 6.10")):
        law = ctx.law(name)
        res, frac = _drift_runs(ctx, name)
        opts = ctx.sim_options(dict(ctx.scenario(name).sim))
        qi = float(ctx.controller.get("lqi.q_integral", 50.0)) if law == "lqi" else None
        Acl, _, _, Bb, Be = lqg_closed_loop(ctx.params, controller_weights_from_dict(ctx.controller),
                                            _observer_config(ctx), ctx.dt, True, qi, disturbances=True)
        d = np.zeros(Bb.shape[1])
        d[1:5] = np.asarray(opts.hall_drift, dtype=float)
        dE = -float(opts.resistance_drift) * float(ctx.params.plant.I_eq)
        ss = np.linalg.solve(np.eye(Acl.shape[0]) - Acl, Bb @ d + Be * dE) * frac
        x_true = float(ss[State.X])
        # the estimate: the filter state's x (its first 9 are the posterior of the last sample)
        x_hat = float(ss[12 + State.X])
        t = res.t
        end = t >= t[-1] - 2.0
        x_m = float(np.mean(res.truth[end, NLState.X]))
        err_m = float(np.mean(res.estimate[end, State.X] - res.truth[end, NLState.X]))
        by = f"DC gain of the discrete {law.upper()} loop from the drifts, x {frac:.3f} (60 min, tau 900 s)"
        mb = f"offline {name}, compressed 30x (drift tau 30 s, 120 s): mean of the last 2 s"
        what = ("LQG: the estimate drifts with the Hall voltages and the levitation point moves"
                if law == "lqg" else "LQI: the estimate drifts, the levitation point is kept")
        rows.append(Row(fig, f"gap change after 60 min of drift ({law.upper()})", "m", None, what, x_true, x_m,
                        rel_tol=0.10, abs_tol=5e-6,
                        tolerance_reason="5 um absolute: a 2 s mean of x against the noise (the LQI's is ~0)",
                        law=law, predicted_by=by, measured_by=mb))
        rows.append(Row(fig, f"drift of the x estimate after 60 min ({law.upper()})", "m", None, what,
                        x_hat - x_true, err_m, rel_tol=0.10, abs_tol=5e-6,
                        tolerance_reason="5 um absolute: the 2 s mean of an estimate with 31 um of noise",
                        law=law, predicted_by=by,
                        measured_by=mb))
    return rows


def rows_pwm(ctx: FidelityContext) -> list[Row]:
    """Sec. 6.3: the slider PWM interference in the current samples, with and without G5 (6.8).

    Predicted: the aliased carrier's RMS ``A |G5(j 2 pi f_pwm)| / sqrt(2)``
    (``|G5| = 1`` without the filter) while the slider moves at or above the
    full-interference speed. Measured: ``sqrt(rms_moving^2 - rms_still^2)`` of
    the measured current minus the true current (the white noise and the
    A/D quantum cancel).
    """
    from maglev_model.signals import NLState

    from maglev_sim.sensors import g5_response

    rows = []
    for name, filt in (("pwm_noise_without_filter", False), ("pwm_noise_with_filter", True)):
        res = ctx.measured(name)
        law = ctx.law(name)
        opts = ctx.sim_options(dict(ctx.scenario(name).sim))
        g = abs(complex(g5_response(opts.pwm_frequency))) if filt else 1.0
        pred = float(opts.pwm_amplitude_current) * g / math.sqrt(2.0)
        err = res.current - res.truth[:, NLState.I]
        speed = np.abs(res.truth[:, NLState.YS_DOT])
        moving = speed >= float(opts.pwm_full_speed)
        still = speed < 1e-4
        meas = math.sqrt(max(0.0, float(np.mean(err[moving] ** 2) - np.mean(err[still] ** 2))))
        noise = math.sqrt(float(opts.noise_variance_current))
        rows.append(Row("Sec. 6.3 (6.8)", f"PWM interference RMS in the current, G5 {'on' if filt else 'off'}",
                        "A", None, "aliased broadband noise; G5 (f_c 5 kHz) before the A/D suppresses it",
                        pred, meas, rel_tol=0.10, abs_tol=0.25 * noise if filt else 0.0,
                        tolerance_reason=(f"0.25 x the white noise ({noise * 1e3:.2f} mA): a tone of "
                                          f"{pred * 1e3:.2f} mA read as the difference of two noisy mean "
                                          "squares") if filt else "",
                        law=law, predicted_by="|G5(j 2 pi f_pwm)| of (6.8), the sim's PWM amplitude",
                        measured_by=f"offline {name}: current - true current, moving against still"))
    return rows


GROUPS: dict[str, Callable[[FidelityContext], list[Row]]] = {
    "table_2_1": rows_table_2_1,
    "table_4_1": rows_table_4_1,
    "free_swing": rows_free_swing,
    "impulses": rows_impulses,
    "moves": rows_moves,
    "mismatch": rows_mismatch,
    "servos": rows_servos,
    "w0": rows_w0,
    "drift": rows_drift,
    "pwm": rows_pwm,
}


def build_rows(ctx: FidelityContext, groups: Sequence[str] | None = None) -> list[Row]:
    """The rows of ``groups`` (default all of :data:`GROUPS`), in that order."""
    out: list[Row] = []
    for g in (list(GROUPS) if groups is None else groups):
        if g not in GROUPS:
            raise ValueError(f"group = {g!r}: expected one of {', '.join(GROUPS)}")
        out += GROUPS[g](ctx)
    return out


def plot_histories(ctx: FidelityContext, directory: Any) -> list[str]:
    """PNG per predicted history: y predicted (linear) against y measured (non-linear run).

    Returns the paths written.
    """
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for (name, sim), (t, y) in ctx.curves.items():
        res = ctx._runs.get((name, sim))
        if res is None:
            continue
        fig, ax = plt.subplots(figsize=(8, 3.5))
        ax.plot(res.t, (res.truth[:, 2] - res.truth[0, 2]) * 1e3, label="measured (non-linear, offline)")
        ax.plot(t, (y - y[0]) * 1e3, "--", label="predicted (linear discrete loop)")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("y [mm]")
        ax.set_title(name + (f" ({dict(sim)})" if sim else ""))
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        path = out_dir / f"{name}{'_' + '_'.join(f'{k}-{v}' for k, v in sim) if sim else ''}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(str(path))
    return written


def summary(rows: Sequence[Row]) -> dict:
    """``{"rows": [...], "total", "passed", "failed"}`` (the JSON of ``./maglev fidelity``)."""
    return {"rows": [r.as_dict() for r in rows], "total": len(rows),
            "passed": sum(r.passed for r in rows), "failed": [f"{r.source}: {r.quantity}" for r in rows
                                                              if not r.passed]}


def _g(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.4g}"


def table_lines(rows: Sequence[Row]) -> list[list[str]]:
    """Header and one list of cells per row."""
    out = [["source", "quantity", "law", "thesis", "predicted", "measured", "tol", "ok", "dev", "unit"]]
    for r in rows:
        dev = r.deviation
        out.append([r.source, r.quantity, r.law or "-", _g(r.thesis), _g(r.predicted), _g(r.measured),
                    _g(r.tolerance), "yes" if r.passed else "NO",
                    "-" if dev is None else f"{dev:+.0%}", r.unit])
    return out


def format_table(rows: Sequence[Row]) -> str:
    """Plain-text table, then the reasons (deviations > 10 %, wide tolerances)."""
    lines = table_lines(rows)
    widths = [max(len(line[k]) for line in lines) for k in range(len(lines[0]))]
    text = ["  ".join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in lines]
    notes = _notes(rows)
    return "\n".join(text + ([""] + notes if notes else []))


def _notes(rows: Sequence[Row]) -> list[str]:
    notes = []
    for k, r in enumerate(rows, 1):
        for prob in r.problems():
            notes.append(f"[{k}] {r.source} {r.quantity}: RULE BROKEN: {prob}")
        dev = r.deviation
        if r.deviation_reason and dev is not None and abs(dev) > THESIS_DEVIATION_LIMIT:
            notes.append(f"[{k}] {r.source} {r.quantity}: {dev:+.0%} from the thesis: {r.deviation_reason}")
        if r.note:
            notes.append(f"[{k}] {r.source} {r.quantity}: {r.note}")
        if r.tolerance_reason:
            notes.append(f"[{k}] {r.source} {r.quantity}: tolerance {_g(r.tolerance)} {r.unit}: "
                         f"{r.tolerance_reason}")
    return notes


def format_markdown(rows: Sequence[Row]) -> str:
    """Markdown table and the reasons, for ``--markdown FILE``."""
    lines = table_lines(rows)
    md = ["| " + " | ".join(lines[0]) + " |", "|" + "---|" * len(lines[0])]
    md += ["| " + " | ".join(c.replace("|", "\\|") for c in line) + " |" for line in lines[1:]]
    notes = _notes(rows)
    return "\n".join(md + ([""] + [f"- {n}" for n in notes] if notes else [])) + "\n"


# ----------------------------------------------------------------------------
# scenario expect: blocks (checked by ./maglev simulate)

#: Fields of one ``expect:`` entry; ``predicted`` and ``rel_tol`` (or ``abs_tol``) are required.
EXPECT_FIELDS = ("predicted", "rel_tol", "abs_tol", "thesis", "thesis_conditions", "tolerance_reason",
                 "deviation_reason", "source", "quantity", "unit", "predicted_by")


def _lookup(result: Mapping[str, Any], path: str) -> Any:
    node: Any = result
    parts = path.split(".")
    if parts[0] not in ("metrics", "moves"):
        parts = ["metrics", *parts]
    for p in parts:
        if isinstance(node, Mapping) and p in node:
            node = node[p]
        elif isinstance(node, (list, tuple)) and p.isdigit() and int(p) < len(node):
            node = node[int(p)]
        else:
            raise KeyError(path)
    return node


def parse_expect(expect: Mapping[str, Any], scenario: str) -> list[dict]:
    """Validate a scenario's ``expect:`` block; one spec dict per entry.

    Each key is a dotted path into the run's result (``metrics.`` implied:
    ``max_abs_x_m``, ``ring_down.0.peak_y_m``, ``residual_swing_m.y``,
    ``moves.0.max_speed``); each value a mapping of :data:`EXPECT_FIELDS`.

    Raises
    ------
    maglev_model.validation.ParameterError
        Naming the scenario, the key and the rule.
    """
    from maglev_model.validation import ParameterError

    specs = []
    for key, value in dict(expect or {}).items():
        where = f"scenario {scenario}: expect.{key}"
        if not isinstance(value, Mapping):
            raise ParameterError(f"{where} = {value!r}: expected a mapping with predicted, rel_tol/abs_tol, "
                                 "thesis, ... (the product's prediction for this configuration)")
        unknown = sorted(set(value) - set(EXPECT_FIELDS))
        if unknown:
            raise ParameterError(f"{where}: unknown field(s) {unknown}: expected {', '.join(EXPECT_FIELDS)}")
        pred = value.get("predicted")
        if isinstance(pred, bool) or not isinstance(pred, (int, float)) or not math.isfinite(pred):
            raise ParameterError(f"{where}.predicted = {pred!r}: expected a finite number")
        if "rel_tol" not in value and "abs_tol" not in value:
            raise ParameterError(f"{where}: expected rel_tol and/or abs_tol")
        spec = {"key": key, **value}
        # the tolerance rule holds for the block itself (the deviation needs the measurement)
        probe = Row(str(value.get("source", "")), str(value.get("quantity", key)), str(value.get("unit", "")),
                    None, "", float(pred), float(pred), float(value.get("rel_tol", 0.0)),
                    float(value.get("abs_tol", 0.0)), str(value.get("tolerance_reason", "")))
        if probe.problems():
            raise ParameterError(f"{where}: " + "; ".join(probe.problems()))
        specs.append(spec)
    return specs


def expect_checks(specs: Sequence[Mapping[str, Any]], result: Mapping[str, Any], law: str = "",
                  source: str = "") -> list[Row]:
    """The rows of a scenario's ``expect:`` specs (:func:`parse_expect`) against a run's result dict.

    A quantity the result lacks is measured as ``nan`` (the row fails); so
    does a deviation from the thesis above 10 % without a ``deviation_reason``
    (:meth:`Row.problems`).
    """
    rows = []
    for s in specs:
        try:
            measured = _lookup(result, s["key"])
            measured = math.nan if measured is None else float(measured)
        except (KeyError, TypeError, ValueError):
            measured = math.nan
        kw = dict(source=str(s.get("source", source)), quantity=str(s.get("quantity", s["key"])),
                  unit=str(s.get("unit", "")), thesis=s.get("thesis"),
                  thesis_conditions=str(s.get("thesis_conditions", "")), predicted=float(s["predicted"]),
                  measured=measured, rel_tol=float(s.get("rel_tol", 0.0)), abs_tol=float(s.get("abs_tol", 0.0)),
                  tolerance_reason=str(s.get("tolerance_reason", "")),
                  deviation_reason=str(s.get("deviation_reason", "")), law=law,
                  predicted_by=str(s.get("predicted_by", "the scenario's expect block")),
                  measured_by=f"{result.get('through', 'offline')} run: {s['key']}")
        rows.append(Row(**kw))
    return rows
