"""Plant-error studies: random plants, one-parameter sweeps, success criteria (pure, no ROS).

The estimator and the controller design from ``config/plant.yaml`` (the
design plant); each run of a study simulates, in the offline closed loop
(:mod:`maglev_bringup.offline`), a rig whose own plant differs from it (the
truth plant, :mod:`maglev_bringup.truth_plant`):

- **draws**: ``n`` plants, each parameter of :data:`~maglev_bringup.truth_plant.PLANT_PARAMETERS`
  scaled by an independent factor uniform in ``[1 - spread, 1 + spread]``, each
  Hall parameter (:data:`~maglev_bringup.truth_plant.HALL_PARAMETERS`) in
  ``[1 - hall_spread, 1 + hall_spread]``. Draw ``i`` of seed ``s`` comes from
  ``numpy.random.default_rng([s, i])``: the same seed gives the same plants,
  whatever ``n`` is.
- **sweep**: for each parameter alone, the lowest and the highest factor in
  ``[0.5, 2.0]`` at which every criterion holds, by bisection to 1 % of the
  factor (:class:`Bisection`; it assumes one passing interval around 1).

Each run is judged by :func:`judge` on the scenario (default
``config/scenarios/robustness_default.yaml``: lift-off, the thesis impulses,
250 mm at 225 mm/s, landing), and each draw's linearised truth plant is
closed with the nominal discrete design (:func:`loop_check`: the gains and
filter the run used, :mod:`maglev_control.margins`'s loop construction).
Runs are independent tasks (:func:`run_task`), executed by :func:`execute`
on local processes or a Dask cluster.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from .truth_plant import HALL_PARAMETERS, PARAMETERS, PLANT_PARAMETERS, perturb

__all__ = [
    "CONSTANT_CURRENT_LAWS",
    "CRITERIA",
    "DEFAULT_SCENARIO",
    "LIMITS",
    "SWEEP_RANGE",
    "Bisection",
    "Study",
    "draw_factors",
    "execute",
    "judge",
    "loop_check",
    "run_task",
    "sweep",
    "worst",
]

DEFAULT_SCENARIO = "robustness_default"
#: Sweep interval of a single factor (-) and the bisection's relative resolution.
SWEEP_RANGE = (0.5, 2.0)
SWEEP_TOLERANCE = 0.01
#: Levitation laws that hold the coil current, not the gap (6.2)-(6.7): the levitation
#: point moves by design, so they are judged by the pole-face margin instead.
CONSTANT_CURRENT_LAWS = ("lqi",)
#: the attribute prefix of a law's gains in :class:`maglev_control.levitation.Gains`
GAIN_PREFIX = {"gap_integral": "gap"}

#: The success criteria's limits (SI units).
LIMITS = {
    "lift_off_time_s": 3.0,          # from the levitate request: off the support and LEVITATE
    "point_window_s": 1.0,           # the true gap's mean over the last second before landing ...
    "point_tolerance_m": 50.0e-6,    # ... within this of the reference (laws that hold a point)
    "pole_margin_m": 1.0e-3,         # constant-current laws: closest approach to the pole face
    "residual_swing_m": 0.2e-3,      # after the move, largest of y and z
    "final_error_m": 0.1e-3,         # after the move
}
#: The criteria in the order they are judged (the first failing one is ``failed``).
CRITERIA = ("lift_off", "pole_face_never_touched", "levitating_after_events", "controlled_landing",
            "levitation_point", "pole_face_margin", "residual_swing", "final_error")

_MODE_IDLE, _MODE_LIFTOFF, _MODE_LEVITATE, _MODE_LANDING = 0, 1, 2, 3
_FLAG_POLE_CONTACT, _FLAG_ON_SUPPORT = 2, 4


# ----------------------------------------------------------------------------
# the plants


def draw_factors(n: int, spread: float, hall_spread: float = 0.02, seed: int = 0,
                 start: int = 0) -> list[dict[str, float]]:
    """Factors of ``n`` random plants (draws ``start .. start + n - 1``).

    Parameters
    ----------
    n : int
        Number of draws.
    spread, hall_spread : float
        Half-widths of the uniform factor intervals of the plant and the Hall
        parameters, in [0, 1) (-).
    seed : int
        Draw ``i`` uses ``numpy.random.default_rng([seed, i])``.

    Returns
    -------
    list of dict
        ``{name: factor}`` per draw, every name of :data:`PARAMETERS`.
    """
    out = []
    for i in range(start, start + n):
        rng = np.random.default_rng([int(seed), int(i)])
        f = rng.uniform(1.0 - spread, 1.0 + spread, len(PLANT_PARAMETERS))
        h = rng.uniform(1.0 - hall_spread, 1.0 + hall_spread, len(HALL_PARAMETERS))
        out.append({**dict(zip(PLANT_PARAMETERS, map(float, f))), **dict(zip(HALL_PARAMETERS, map(float, h)))})
    return out


# ----------------------------------------------------------------------------
# judging one run


def _mean_window(t: np.ndarray, v: np.ndarray, t0: float, t1: float) -> float:
    sel = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    return float(np.mean(v[sel])) if np.any(sel) else math.nan


def _finite(v: Any) -> float:
    return float(v) if v is not None and math.isfinite(float(v)) else math.nan


def judge(res: Any, law: str, gap: float, limits: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The success criteria of one offline run (``OfflineResult`` with its metrics).

    Parameters
    ----------
    res : maglev_bringup.offline.OfflineResult
        The run: ``t``, ``truth`` (N, 11), ``mode``, ``flags``, ``requests``,
        ``events`` and ``metrics`` (:func:`maglev_analysis.metrics.run_summary`).
    law : str
        The levitation law that ran (``lqg``, ``lqi``, ...); a law of
        :data:`CONSTANT_CURRENT_LAWS` is judged by ``pole_face_margin``
        instead of ``levitation_point``.
    gap : float
        The nominal gap X1 (m): the pole face is at ``x = -gap``.
    limits : mapping, optional
        Overrides of :data:`LIMITS`.

    Returns
    -------
    dict
        ``passed``; ``failed`` (the first failing criterion of
        :data:`CRITERIA`, None when all hold) and ``failures`` (all of them);
        the figures judged: ``lift_off_time_s`` (s from the levitate request
        to the first sample in LEVITATE with the ball off the support; the
        ball must then stay off it, in LEVITATE, until the landing request:
        ``levitating_after_events``), ``max_abs_x_m``, ``offset_m`` (true gap's mean over the
        ``point_window_s`` before the landing request, m, positive down),
        ``pole_margin_m`` (closest approach to the pole face while
        levitating, ``X1 + min x``, m), ``residual_swing_m`` (max of y, z)
        and ``final_error_m`` (m, None when not computed); and
        ``not_levitating_after`` (the event after which the ball first
        stopped levitating, None if it did not).
    """
    lim = {**LIMITS, **dict(limits or {})}
    t = np.asarray(res.t, dtype=float)
    x = np.asarray(res.truth, dtype=float)[:, 0]
    mode = np.asarray(res.mode)
    flags = np.asarray(res.flags).astype(np.int64)
    m = res.metrics
    on_support = (flags & _FLAG_ON_SUPPORT) != 0
    end = float(t[-1])
    lev_req = [r[0] for r in res.requests if r[1] == "levitate" and r[2]]
    land_req = [r[0] for r in res.requests if r[1] in ("land", "estop") and r[2]]
    t_req = lev_req[0] if lev_req else math.nan
    t_land = min([lt for lt in land_req if lt > t_req] or [end + res.dt])
    fail: list[str] = []
    out: dict[str, Any] = {}

    # lift-off: the first sample that is in LEVITATE with the ball off the support
    window = (t >= t_req) & (t < t_land)
    up = np.nonzero(window & (mode == _MODE_LEVITATE) & ~on_support)[0]
    lift = float(t[up[0]] - t_req) if lev_req and up.size else math.nan
    out["lift_off_time_s"] = lift
    if not (lift <= lim["lift_off_time_s"]):
        fail.append("lift_off")

    touched = bool(np.any(flags & _FLAG_POLE_CONTACT)) or bool(m.get("touched_pole_face"))
    if touched:
        fail.append("pole_face_never_touched")

    # levitating from lift-off to the landing request, through every event
    out["not_levitating_after"] = None
    if math.isfinite(lift):
        hold = (t >= t_req + lift) & (t < t_land)
        bad = np.nonzero(hold & ((mode != _MODE_LEVITATE) | on_support))[0]
        if bad.size:
            t_bad = float(t[bad[0]])
            before = [e for e in res.events if e.t <= t_bad and e.action not in ("levitate",)]
            out["not_levitating_after"] = (f"{before[-1].action} at {before[-1].t:g} s" if before
                                           else f"lift-off (t = {t_bad:g} s)")
            fail.append("levitating_after_events")
    else:
        out["not_levitating_after"] = "lift-off"
        fail.append("levitating_after_events")

    # controlled landing: requested, LANDING then IDLE, never estop/fault, on the support at the end
    landed = False
    if land_req and t_land <= end:
        after = mode[t >= t_land]
        landed = (bool(np.all(np.isin(after, (_MODE_LANDING, _MODE_IDLE, _MODE_LEVITATE))))
                  and int(after[-1]) == _MODE_IDLE and bool(on_support[-1]))
    if not landed:
        fail.append("controlled_landing")

    out["max_abs_x_m"] = _finite(m.get("max_abs_x_m"))
    out["offset_m"] = _mean_window(t, x, t_land - lim["point_window_s"], t_land) if math.isfinite(lift) else math.nan
    lev_span = (t >= t_req + lift) & (t < t_land) if math.isfinite(lift) else np.zeros(t.size, bool)
    out["pole_margin_m"] = (float(gap + np.min(x[lev_span])) if np.any(lev_span) else math.nan)
    if law in CONSTANT_CURRENT_LAWS:
        if not (out["pole_margin_m"] >= lim["pole_margin_m"]):
            fail.append("pole_face_margin")
    elif not (abs(out["offset_m"]) <= lim["point_tolerance_m"]):
        fail.append("levitation_point")

    rs = m.get("residual_swing_m") or {}
    swings = [_finite(rs.get(a)) for a in ("y", "z")]
    out["residual_swing_m"] = max(swings) if all(map(math.isfinite, swings)) else math.nan
    if not (out["residual_swing_m"] <= lim["residual_swing_m"]):
        fail.append("residual_swing")
    out["final_error_m"] = _finite(m.get("final_position_error_m"))
    if not (out["final_error_m"] <= lim["final_error_m"]):
        fail.append("final_error")

    fail = [c for c in CRITERIA if c in fail]
    return {"passed": not fail, "failed": fail[0] if fail else None, "failures": fail, **out}


# ----------------------------------------------------------------------------
# the nominal design on a draw's linearised plant


def loop_check(observer: Any, controller: Any, truth: Any, n_grid: int = 1000) -> dict[str, Any]:
    """The nominal discrete design closed around the linearised truth plant.

    Parameters
    ----------
    observer : maglev_estimator.observer.Observer
        The run's observer (its ``design``: the filter from the design plant).
    controller : maglev_control.levitation.LevitationController
        The run's controller (its ``gains`` of its ``law``, from the design plant).
    truth : ModelParams
        The rig's plant, linearised at its own equilibrium ((2.39), (3.23)) and
        discretised at the loop period with the one-sample delay.
    n_grid : int
        Frequency points of the sensitivity peaks.

    Returns
    -------
    dict
        ``stable`` (all closed-loop poles inside the unit circle),
        ``spectral_radius`` (largest closed-loop |z|) and ``sensitivity_peak``
        ``{e, uy, uz}``: max |S_j| of the loop broken at input j with the
        others closed (:func:`maglev_control.margins.margins_of`).
    """
    from maglev_control import margins as MG
    from maglev_model.linear import discretize, linear_model
    from maglev_model.signals import INPUT_NAMES, N_INPUTS, State

    f, g, law, dt = observer.design, controller.gains, controller.law, controller.dt
    prefix = GAIN_PREFIX.get(law, law)
    Kx, Ku = np.array(getattr(g, f"{prefix}_Kx")), np.array(getattr(g, f"{prefix}_Ku"))
    Kw = getattr(g, f"{prefix}_Kw", None)
    if not controller.vibration_control:  # the slider commands are held at 0
        Kx[1:], Ku[1:] = 0.0, 0.0
    # the gap integral integrates the filtered gap estimate, LQI the measured current
    integrated = State.X if law == "gap_integral" else None
    ctrl = MG.controller_lqg(f.Ad, f.Bd, f.C, f.M, Kx, Ku, dt, Kw=Kw, integrated_state=integrated)
    plant = discretize(linear_model(truth, observer.config.hall_model), dt)
    w = MG.frequency_grid(dt, n_grid)
    peaks, radius = {}, 0.0
    for j in range(N_INPUTS):
        ss = MG.loop_state_space(plant.Ad, plant.Bd, plant.C, ctrl, j)
        if j == 0:  # closing the broken input too: v_j = c_j = -C x
            A, B, C, _ = ss
            radius = float(np.max(np.abs(np.linalg.eigvals(A - B @ C))))
        L = MG.loop_response(ss, w, dt)
        peaks[INPUT_NAMES[j]] = MG.margins_of(L, w)["sensitivity_peak"]
    return {"stable": radius < 1.0, "spectral_radius": radius, "sensitivity_peak": peaks}


# ----------------------------------------------------------------------------
# one task


@dataclass(frozen=True)
class Study:
    """What every run of a study shares.

    ``controller``, ``estimator``, ``sim``: overrides of the scenario's (flat
    names, as ``./maglev simulate``); ``duration`` overrides the scenario's
    (s); ``limits`` overrides :data:`LIMITS`; ``loops``: run :func:`loop_check`.
    """

    scenario: str = DEFAULT_SCENARIO
    controller: Mapping[str, Any] = field(default_factory=dict)
    estimator: Mapping[str, Any] = field(default_factory=dict)
    sim: Mapping[str, Any] = field(default_factory=dict)
    duration: float | None = None
    limits: Mapping[str, float] = field(default_factory=dict)
    loops: bool = True


def run_task(study: Study, factors: Mapping[str, float], loops: bool | None = None) -> dict[str, Any]:
    """One run: the design plant's designs on the truth plant ``perturb(design, factors)``.

    Returns
    -------
    dict
        ``factors``, the :func:`judge` result, ``law``, ``wall_time_s`` and
        (with ``loops``) ``loop`` (:func:`loop_check`). A truth plant the model
        refuses (a factor making a parameter unphysical) is a failed run with
        ``failed`` = ``plant`` and its ``error``.
    """
    from maglev_model.params import load_params
    from maglev_model.validation import ParameterError

    from . import offline

    t0 = time.perf_counter()
    design = load_params()
    try:
        truth = perturb(design, factors)
    except ParameterError as exc:
        return {"factors": dict(factors), "passed": False, "failed": "plant", "failures": ["plant"],
                "error": str(exc), "wall_time_s": time.perf_counter() - t0}
    sc = offline.load_scenario(study.scenario)
    res = offline.run(sc, params=design, truth=truth, duration=study.duration, sim=study.sim,
                      controller=study.controller, estimator=study.estimator)
    # the designs the run used, built again the same way (design plant, same overrides)
    ctl = offline.make_controller(design, sc.dt, {**sc.controller, **dict(study.controller)})
    out = {"factors": dict(factors), "law": ctl.law, **judge(res, ctl.law, design.plant.X1, study.limits)}
    if study.loops if loops is None else loops:
        obs = offline.make_observer(design, sc.dt, {**sc.estimator, **dict(study.estimator)})
        out["loop"] = loop_check(obs, ctl, truth)
    out["wall_time_s"] = time.perf_counter() - t0
    return offline.to_jsonable(out)


# ----------------------------------------------------------------------------
# executing tasks


def execute(fn: Callable, tasks: Sequence[tuple], workers: int | None = None, scheduler: str | None = None,
            progress: Callable[[], None] | None = None, client: Any = None) -> list[Any]:
    """``[fn(*task) for task in tasks]``, in parallel, in the order of ``tasks``.

    Parameters
    ----------
    fn : callable
        A module-level function (picklable).
    tasks : sequence of tuple
        Its argument tuples.
    workers : int, optional
        Local processes (default: the machine's cores; 1: in this process).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``): the tasks run on
        its cluster (``dask.distributed``) instead.
    progress : callable, optional
        Called once per finished task.
    client : dask.distributed.Client, optional
        An open client to use instead of connecting to ``scheduler``.
    """
    import os

    tick = progress or (lambda: None)
    if scheduler or client is not None:
        from dask.distributed import Client, as_completed

        own = client is None
        client = Client(scheduler) if own else client
        try:
            futures = [client.submit(fn, *task, pure=False) for task in tasks]
            for _ in as_completed(futures):
                tick()
            return client.gather(futures)
        finally:
            if own:
                client.close()
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers <= 1 or len(tasks) <= 1:
        out = []
        for task in tasks:
            out.append(fn(*task))
            tick()
        return out
    from concurrent.futures import ProcessPoolExecutor, as_completed as done

    with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
        futures = [pool.submit(fn, *task) for task in tasks]
        for _ in done(futures):
            tick()
        return [f.result() for f in futures]


# ----------------------------------------------------------------------------
# sweep


class Bisection:
    """The passing limit of one factor between a passing and a failing point.

    Parameters
    ----------
    passing : float
        A factor known to pass (the nominal 1.0).
    bound : float
        The end of the searched interval (0.5 or 2.0); tried first.
    tolerance : float
        Stop when the passing and the failing factor are within this
        fraction of the passing one.

    Attributes
    ----------
    limit : float or None
        The last passing factor once :attr:`done` (``bound`` when it passes).
    """

    def __init__(self, passing: float, bound: float, tolerance: float = SWEEP_TOLERANCE):
        self.passing, self.failing = float(passing), None
        self.bound, self.tolerance = float(bound), float(tolerance)
        self.failed_criterion: str | None = None
        self._next: float | None = self.bound

    @property
    def done(self) -> bool:
        return self._next is None

    @property
    def limit(self) -> float | None:
        return self.passing if self.done else None

    def next(self) -> float | None:
        """The factor to try next (None when done)."""
        return self._next

    def update(self, passed: bool, criterion: str | None = None) -> None:
        """Record the outcome at :meth:`next` and choose the next factor (geometric midpoint)."""
        at = self._next
        if at is None:
            raise RuntimeError("bisection is done")
        if passed:
            self.passing = at
        else:
            self.failing, self.failed_criterion = at, criterion
        if self.failing is None or abs(self.failing - self.passing) <= self.tolerance * self.passing:
            self._next = None
        else:
            self._next = math.sqrt(self.passing * self.failing)


def sweep(study: Study, names: Iterable[str] = PARAMETERS, run: Callable[[list[tuple]], list[dict]] | None = None,
          bounds: tuple[float, float] = SWEEP_RANGE, tolerance: float = SWEEP_TOLERANCE) -> dict[str, dict]:
    """Single-parameter limits: for each name, the lowest and highest passing factor.

    Parameters
    ----------
    study : Study
        The scenario and overrides of every run.
    names : iterable of str
        Parameters to sweep (default all of :data:`PARAMETERS`).
    run : callable, optional
        ``run(tasks) -> results`` for a list of ``(study, factors, False)``
        tasks (``execute(run_task, ...)``, so that every round of the
        bisections runs in parallel); default in this process.
    bounds, tolerance
        The interval (-) and the relative resolution of :class:`Bisection`.

    Returns
    -------
    dict
        ``{name: {"low", "high", "low_failed", "high_failed"}}``: the limits
        (-) and the criterion that failed just beyond each (None when the
        bound passes). When the nominal plant itself fails, every limit is
        None and ``nominal_failed`` names the criterion.
    """
    run = run or (lambda tasks: [run_task(*t) for t in tasks])
    names = list(names)
    nominal = run([(study, {}, False)])[0]
    if not nominal["passed"]:
        return {n: {"low": None, "high": None, "nominal_failed": nominal["failed"]} for n in names}
    searches = {(n, side): Bisection(1.0, bound, tolerance)
                for n in names for side, bound in (("low", bounds[0]), ("high", bounds[1]))}
    while True:
        pending = [(key, b.next()) for key, b in searches.items() if not b.done]
        if not pending:
            break
        results = run([(study, {key[0]: f}, False) for key, f in pending])
        for (key, _), r in zip(pending, results):
            searches[key].update(bool(r["passed"]), r.get("failed"))
    out: dict[str, dict] = {}
    for (n, side), b in searches.items():
        out.setdefault(n, {})[side] = b.limit
        out[n][f"{side}_failed"] = b.failed_criterion
    return out


def sweep_evaluations(names: int, bounds: tuple[float, float] = SWEEP_RANGE,
                      tolerance: float = SWEEP_TOLERANCE) -> int:
    """Upper bound of the runs of :func:`sweep` over ``names`` parameters (for a progress bar)."""
    steps = [1 + math.ceil(math.log2(abs(math.log(b)) / math.log1p(tolerance))) for b in bounds]
    return 1 + names * sum(steps)


# ----------------------------------------------------------------------------
# summary


def severity(draw: Mapping[str, Any], limits: Mapping[str, float] | None = None) -> float:
    """How close a draw came to failing: the largest figure/limit ratio of the judged
    figures (offset or pole margin, residual swing, final error); ``inf`` when failed
    or a figure is missing."""
    lim = {**LIMITS, **dict(limits or {})}
    if not draw.get("passed"):
        return math.inf
    ratios = [(draw.get("residual_swing_m"), lim["residual_swing_m"]),
              (draw.get("final_error_m"), lim["final_error_m"])]
    if draw.get("law") in CONSTANT_CURRENT_LAWS:
        pm = draw.get("pole_margin_m")
        ratios.append((lim["pole_margin_m"] / pm if pm else None, 1.0))
    else:
        off = draw.get("offset_m")
        ratios.append((abs(off) if off is not None else None, lim["point_tolerance_m"]))
    vals = [v / l if v is not None and math.isfinite(v) else math.inf for v, l in ratios]
    return max(vals)


def worst(draws: Sequence[Mapping[str, Any]], n: int = 5, limits: Mapping[str, float] | None = None) -> list[dict]:
    """The ``n`` worst draws: failed ones first (in draw order), then by :func:`severity`."""
    ranked = sorted(range(len(draws)), key=lambda i: (bool(draws[i].get("passed")),
                                                       -severity(draws[i], limits), i))
    return [{"index": int(draws[i].get("index", i)), "passed": draws[i].get("passed"),
             "failed": draws[i].get("failed"), "severity": severity(draws[i], limits),
             "factors": draws[i].get("factors")} for i in ranked[:n]]
