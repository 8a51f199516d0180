"""Scenarios through the real nodes: a scenario file driven against the lockstep graph.

The offline loop (:mod:`maglev_bringup.offline`) wires the cores in one
process; this module runs the *same* scenario file through the processes of
``sim_rig`` (``sim``, ``estimator``, ``controller``, lockstep, in a namespace
of their own) and computes the *same* metrics from the ``ground_truth`` the
client recorded (:func:`maglev_analysis.metrics.run_summary`, through
:func:`maglev_bringup.commands.demo.summarise`), so ``./maglev simulate
--scenario NAME --graph`` and ``./maglev simulate --scenario NAME`` print
the same keys and can be compared number by number.

How a scenario becomes a graph run
----------------------------------
- The scenario's ``controller`` mapping (its vocabulary: ``levitation_law``,
  ``vibration_control``, ``servo_law``, ``servo_W``, or flat names of
  ``config/controller.yaml``) becomes ``-p`` parameters of the ``controller``
  process (:func:`controller_parameters`: ``servo_law`` ->
  ``conveyor.servo_mode``, ``servo_W`` -> ``conveyor.servo_w``); its ``sim``
  mapping and seed those of the ``sim`` process (:func:`sim_parameters`).
  Both are checked before anything starts (``ValueError`` naming the value).
- ``initial: levitating``: the controller node has no way to start
  levitating, so the run lifts the ball off the support first
  (``controller/set_mode`` levitate, wait for LEVITATE, then ``settle`` s) and
  the scenario's clock starts there: an event at scenario time ``t`` happens
  at graph time ``t0 + t``. ``initial: support``: ``t0`` is the first sample
  seen.
- ``move`` events call ``controller/move`` (distance, max speed, the planned
  natural period ``Ty``) once the sim clock reaches them; the move's start and
  planned end are taken from the controller's own ``move_progress`` reports
  (as ``./maglev demo`` and ``./maglev analyze`` do). The service round trip
  lets the sim run a few samples on, so the scenario clock is shifted by that
  lag after each move: a force "1 s after the move started" stays 1 s after it.
- ``force`` events go to ``sim/inject_disturbance`` ahead of time with their
  exact sim start time (impulses and steps; a step of duration 0 lasts for ever).
  A force right after a move is due relative to the move's start, which the
  client learns only from the move's first progress report: from the move's
  time until the force is scheduled the sim runs at :data:`HANDOFF_RATE`
  periods per wall second (its ``lockstep_max_rate``), so that a slow client
  still schedules it before its time (the sim refuses a start it has passed).
- ``levitate``/``land``/``estop``/``reset`` call ``controller/set_mode``,
  ``cancel_move`` calls ``controller/cancel_move``. ``sensor_fault`` events are
  not supported here (they are ``sim`` parameters, not a service): refused
  before the start.
- The run ends at ``t0 + duration``; ground truth past that is dropped, so the
  metric windows are those of the offline run, and an event after the duration
  is not applied (as offline: :func:`events_within`).

Extra metric (both paths)
-------------------------
:func:`creep_speed` adds ``creep_speed_m_s`` (norm over y, z) and
``creep_speed_axes_m_s`` (signed, per axis): the mean true slider velocity
over the residual-swing window (0.5 s to 2.5 s after the planned end of the
last move, cut at the end of the run), leaving out the samples where the
slider stands at a travel stop (the optimal servo under a constant force
creeps into the stop; at the stop it would read zero); ``slider_at_travel_stop``
says whether it reached one. With no move they are ``nan``.

Figure sets
-----------
:data:`FIGURE_SETS` names the scenario files of the source's conveyance
figures: ``moves`` (Figs 5.9-5.11), ``mismatch`` (Figs 5.12-5.16, Ty = 0.3,
0.4, 0.5 s on the 0.4 s plant, without and with the 2-DOF servo),
``disturbance`` (Figs 5.17-5.18, 0.05 N step; the four controllers);
:data:`FIGURE_SCENARIOS` is all of them in that order.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

__all__ = [
    "FIGURE_SCENARIOS",
    "FIGURE_SETS",
    "GraphScenarioError",
    "GraphScenarioResult",
    "SUPPORTED_ACTIONS",
    "controller_parameters",
    "creep_speed",
    "Plan",
    "prepare",
    "run",
    "scenario_names",
    "sim_parameters",
    "travel_limits",
]

#: Scenario files of the source's conveyance figures (config/scenarios/).
FIGURE_SETS: dict[str, tuple[str, ...]] = {
    # Figs 5.9-5.11: the three moves of SPEC section 8, trajectory generation alone
    "moves": ("conveyance_250mm_225mms", "conveyance_150mm_225mms", "conveyance_250mm_150mms"),
    # Figs 5.12-5.16: Ty planned 0.3 / 0.4 / 0.5 s on the 0.4 s plant, without and with the servo
    "mismatch": ("conveyance_period_0p3_open", "conveyance_period_0p4_open", "conveyance_period_0p5_open",
                 "conveyance_2dof_period_0p3", "conveyance_2dof_period_0p4", "conveyance_2dof_period_0p5"),
    # Figs 5.17-5.18: 0.05 N constant force during conveyance, the four controllers
    "disturbance": ("conveyance_step_disturbance_none", "conveyance_step_disturbance_optimal",
                    "conveyance_step_disturbance_integral", "conveyance_step_disturbance_two_dof"),
}
#: Every scenario of :data:`FIGURE_SETS`, in figure order.
FIGURE_SCENARIOS: tuple[str, ...] = tuple(itertools.chain.from_iterable(FIGURE_SETS.values()))

#: Scenario event actions the graph run can apply.
SUPPORTED_ACTIONS = ("levitate", "land", "estop", "reset", "move", "cancel_move", "force")

#: m: a slider this close to a travel limit stands at the stop (:func:`creep_speed`)
STOP_TOLERANCE = 1.0e-5

_COUNT = itertools.count(1)


class GraphScenarioError(RuntimeError):
    """The graph could not be brought up, a node died, or a service refused a step."""


# ----------------------------------------------------------------------------
# parameters (pure)


#: ground truth every n-th sample in a graph scenario (unless the scenario sets it)
TRUTH_DECIMATION = 10


def scenario_names(names: Sequence[str] = (), sets: Sequence[str] = (), all_figures: bool = False,
                   known: Sequence[str] | None = None) -> list[str]:
    """The scenario names asked for: ``names`` (each may be a comma list), then the
    :data:`FIGURE_SETS` named in ``sets``, then (``all_figures``) :data:`FIGURE_SCENARIOS`;
    duplicates dropped, order kept.

    Raises
    ------
    ValueError
        a set name not in :data:`FIGURE_SETS`, or (with ``known``) a scenario not in ``known``.
    """
    out: list[str] = []
    for item in names:
        out += [n.strip() for n in str(item).split(",") if n.strip()]
    for s in sets:
        if s not in FIGURE_SETS:
            raise ValueError(f"set = {s!r}: expected one of {', '.join(FIGURE_SETS)}")
        out += list(FIGURE_SETS[s])
    if all_figures:
        out += list(FIGURE_SCENARIOS)
    out = list(dict.fromkeys(out))
    if known is not None:
        bad = [n for n in out if n not in known]
        if bad:
            raise ValueError(f"scenario = {bad[0]!r}: expected one of {', '.join(known)}")
    return out


def _ros(value: Any) -> Any:
    """A value as a ROS parameter takes it (tuples -> lists, numpy -> Python)."""
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_ros(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def controller_parameters(overrides: Mapping[str, Any] | None) -> dict[str, Any]:
    """``controller`` node parameters for a scenario's controller mapping.

    Parameters
    ----------
    overrides : mapping
        The scenario vocabulary (``levitation_law``, ``vibration_control``,
        ``servo_law`` none/optimal/integral/two_dof, ``servo_W``) and/or flat
        names of ``config/controller.yaml`` (``conveyor.servo_mode``, ...).

    Returns
    -------
    dict
        Declared parameter names of the node (``maglev_control.node_config.SPECS``)
        to their values: ``servo_law`` becomes ``conveyor.servo_mode``
        (``two_dof`` -> ``2dof``), ``servo_W`` becomes ``conveyor.servo_w``.

    Raises
    ------
    ValueError
        a name the node does not declare, or a value the controller's own
        configuration refuses (``LevitationConfig.from_mapping`` on
        config/controller.yaml plus these overrides).
    """
    from maglev_control.levitation import SERVO_LAWS, LevitationConfig
    from maglev_control.node_config import SPECS

    from .offline import _node_parameters

    declared = {s.name for s in SPECS}
    out: dict[str, Any] = {}
    for key, value in dict(overrides or {}).items():
        if key == "servo_law":
            law = str(value)
            if law not in SERVO_LAWS:
                raise ValueError(f"servo_law = {law!r}: expected one of {list(SERVO_LAWS)}")
            out["conveyor.servo_mode"] = SERVO_LAWS[law]
        elif key == "servo_W":
            out["conveyor.servo_w"] = float(value)
        elif key in declared:
            out[key] = _ros(value)
        else:
            raise ValueError(f"controller parameter = {key!r}: expected servo_law, servo_W or a "
                             f"parameter of the controller node ({', '.join(sorted(declared))})")
    # the controller's own checks, on what the node will see
    LevitationConfig.from_mapping({**_node_parameters("controller", {}), **out})
    return out


def sim_parameters(overrides: Mapping[str, Any] | None, seed: int | None = None) -> dict[str, Any]:
    """``sim`` node parameters: the scenario's SimOptions overrides (checked with
    :func:`maglev_bringup.offline.sim_options`, ``ValueError`` naming a bad one) plus
    ``seed``; the ball starts on the support (``initial`` is the run's business)."""
    from .offline import sim_options

    over = dict(overrides or {})
    for key in ("mode", "initial"):
        if key in over:
            raise ValueError(f"sim parameter = {key!r}: expected a SimOptions name (the graph run "
                             "sets mode and initial itself)")
    sim_options(over)  # raises on an unknown name or a bad value
    out = {k: _ros(v) for k, v in over.items()}
    out["initial"] = "support"
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**31:
            raise ValueError(f"seed = {seed!r}: expected an integer 0 .. 2**31-1")
        out["seed"] = int(seed)
    return out


def travel_limits(overrides: Mapping[str, Any] | None = None) -> tuple[tuple[float, float], tuple[float, float]]:
    """The simulated slider's travel stops ``((y_min, y_max), (z_min, z_max))`` (m), from
    config/sim.yaml plus the scenario's ``sim`` overrides."""
    from .offline import sim_options

    opt = sim_options(dict(overrides or {}))
    return (tuple(float(v) for v in opt.slider_travel_y), tuple(float(v) for v in opt.slider_travel_z))


# ----------------------------------------------------------------------------
# the creep metric (pure)


def creep_speed(t: Any, truth: Any, moves: Sequence[Mapping[str, Any]],
                travel: Sequence[Sequence[float]] | None = None,
                window: Sequence[float] = (0.5, 2.5), tolerance: float = STOP_TOLERANCE) -> dict:
    """Creep of the slider after the last move (see the module docstring).

    Parameters
    ----------
    t : (N,) array
        Sample times (s).
    truth : (N, 11) array
        True states (``ys_dot``, ``zs_dot`` at columns 8 and 10).
    moves : sequence of dict
        Move records (``accepted``, ``planned_end``), as in ``OfflineResult.moves``.
    travel : ((y_min, y_max), (z_min, z_max)), optional
        Travel stops (m); samples within ``tolerance`` of one are left out.
    window : (start, end)
        Seconds after the planned end of the last accepted move.

    Returns
    -------
    dict
        ``creep_speed_m_s`` (norm of the mean velocity), ``creep_speed_axes_m_s``
        (``{y, z}``, signed, m/s), ``slider_at_travel_stop`` (bool). ``nan``
        without a move or without samples.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(truth, dtype=float)
    if x.ndim != 2 or x.shape[1] != 11 or x.shape[0] != t.shape[0]:
        raise ValueError(f"truth shape = {x.shape}: expected ({t.shape[0]}, 11)")
    if len(window) != 2 or not window[1] > window[0]:
        raise ValueError(f"window = {tuple(window)!r}: expected (start, end) with end > start")
    nan = {"creep_speed_m_s": math.nan, "creep_speed_axes_m_s": {"y": math.nan, "z": math.nan},
           "slider_at_travel_stop": False}
    done = [m for m in moves if m.get("accepted") and "planned_end" in m]
    if not done or t.size == 0:
        return nan
    end = float(done[-1]["planned_end"])
    sel = (t >= end + window[0] - 1e-9) & (t <= end + window[1] + 1e-9)
    at_stop = np.zeros(t.shape, dtype=bool)
    if travel is not None:
        for col, (lo, hi) in ((7, travel[0]), (9, travel[1])):
            at_stop |= (x[:, col] <= float(lo) + tolerance) | (x[:, col] >= float(hi) - tolerance)
    use = sel & ~at_stop
    out = dict(nan)
    out["slider_at_travel_stop"] = bool(np.any(sel & at_stop))
    if not use.any():
        return out
    vy, vz = float(np.mean(x[use, 8])), float(np.mean(x[use, 10]))
    out["creep_speed_axes_m_s"] = {"y": vy, "z": vz}
    out["creep_speed_m_s"] = float(math.hypot(vy, vz))
    return out


def add_creep(metrics: dict, t: Any, truth: Any, moves: Sequence[Mapping[str, Any]],
              travel=None) -> dict:
    """``metrics`` with the :func:`creep_speed` keys added (strict-JSON values)."""
    from .offline import to_jsonable

    out = dict(metrics)
    out.update(to_jsonable(creep_speed(t, truth, moves, travel)))
    return out


# ----------------------------------------------------------------------------
# the graph run


@dataclass
class GraphScenarioResult:
    """One scenario run through the graph: its metrics and what was done."""

    scenario: str
    dt: float
    metrics: dict
    moves: list
    events: list  #: [{t, action, ...}] as applied (graph sim time)
    requests: list  #: [(t, request, accepted, reason)]
    steps: int
    wall_time: float  #: s, from the first sample to the end of the run
    t0: float  #: graph sim time of scenario time 0 (s)
    samples: int
    namespace: str
    log_dir: str | None = None
    exit_codes: dict = field(default_factory=dict)
    total_wall_time: float = math.nan  #: s, graph start to stop
    #: the recorded ground truth up to the end of the run, RigClient rows
    #: ``[t, seq, state(11), force(3), pole_contact, on_support, stamp]`` (not in :meth:`as_dict`)
    truth: np.ndarray | None = field(default=None, repr=False)

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.wall_time if self.wall_time > 0 else math.nan

    def as_dict(self) -> dict:
        """The keys of ``OfflineResult.as_dict`` plus ``through: graph`` and the run's facts."""
        from .offline import to_jsonable

        return to_jsonable({
            "scenario": self.scenario, "through": "graph", "dt": self.dt, "steps": self.steps,
            "wall_time_s": self.wall_time, "steps_per_second": self.steps_per_second,
            "metrics": self.metrics, "moves": self.moves, "requests": [list(r) for r in self.requests],
            "events": self.events, "scenario_t0_s": self.t0, "samples": self.samples,
            "namespace": self.namespace, "log_dir": self.log_dir, "exit_codes": self.exit_codes,
            "total_wall_time_s": self.total_wall_time})


def events_within(events: Sequence[Any], duration: float, dt: float) -> list:
    """The events a run of ``duration`` s applies: those at a scenario time up to the end,
    on the sample grid (the offline run applies an event at tick ``round(t / dt)`` of its
    ``round(duration / dt)``; a later one never happens)."""
    last = int(round(duration / dt))
    return [e for e in events if int(round(float(e.t) / dt)) <= last]


def _check_events(events, sc) -> None:
    for e in events:
        if e.action not in SUPPORTED_ACTIONS:
            raise ValueError(f"scenario {sc.name}: event action = {e.action!r} at t = {e.t:g} s: "
                             f"expected one of {', '.join(SUPPORTED_ACTIONS)} through the graph")


@dataclass(frozen=True)
class Plan:
    """What a graph run of one scenario needs, checked (:func:`prepare`)."""

    scenario: Any  #: OfflineScenario
    duration: float  #: s of scenario time
    events: list  #: the scenario's events within the duration (:func:`events_within`), in order
    controller: dict  #: controller node parameters
    sim: dict  #: sim node parameters
    estimator: dict  #: estimator node parameters
    travel: tuple  #: slider travel stops ((y_min, y_max), (z_min, z_max)), m


def prepare(scenario: Any, *, duration: float | None = None, seed: int | None = None,
            sim: Mapping[str, Any] | None = None, controller: Mapping[str, Any] | None = None,
            estimator: Mapping[str, Any] | None = None) -> Plan:
    """Load ``scenario`` and check it and the overrides for a graph run (nothing starts).

    Raises
    ------
    ValueError
        an unknown scenario, an event the graph cannot apply, a bad duration,
        seed or parameter (the message names it).
    """
    from . import offline

    sc = offline.load_scenario(scenario) if isinstance(scenario, str) else offline.offline_scenario(scenario)
    T = float(sc.duration if duration is None else duration)
    if not (T > 0 and math.isfinite(T)):
        raise ValueError(f"duration = {duration!r}: expected a finite value > 0 (s)")
    events = events_within(sc.events, T, float(sc.dt))
    _check_events(events, sc)
    sim_over = {**dict(sc.sim), **dict(sim or {})}
    return Plan(
        scenario=sc, duration=T, events=events,
        controller=controller_parameters({**dict(sc.controller), **dict(controller or {})}),
        sim=sim_parameters(sim_over, sc.seed if seed is None else seed),
        estimator={k: _ros(v) for k, v in {**dict(sc.estimator), **dict(estimator or {})}.items()},
        travel=travel_limits(sim_over))


def _unique_namespace() -> str:
    return f"scenario_{os.getpid()}_{next(_COUNT)}"


def run(scenario: Any, *, duration: float | None = None, seed: int | None = None,
        sim: Mapping[str, Any] | None = None, controller: Mapping[str, Any] | None = None,
        estimator: Mapping[str, Any] | None = None, root: Path | None = None,
        env: Mapping[str, str] | None = None, namespace: str | None = None,
        log_dir: Path | str | None = None, timeout: float = 600.0, settle: float = 1.0,
        progress: Callable[[str], None] | None = None, compose: str | None = None,
        truth_plant: Any = None) -> GraphScenarioResult:
    """Run ``scenario`` (a name or an ``OfflineScenario``) through the lockstep graph.

    Parameters
    ----------
    scenario : str or OfflineScenario
        ``config/scenarios/<name>.yaml`` or a loaded scenario.
    duration, seed : optional
        Override the scenario's (s; noise seed of the ``sim`` node).
    sim, controller, estimator : mapping, optional
        Overrides on top of the scenario's (SimOptions names; the scenario
        vocabulary or flat names of config/controller.yaml; flat names of
        config/estimator.yaml).
    root, env : optional
        Workspace root and environment of the processes (default: this process').
    namespace : str, optional
        ROS namespace of the rig (default: a new unique one, so runs never share topics).
    log_dir : path, optional
        Node logs (default ``log/simulate/<ns>-<time>-<pid>``).
    timeout : float
        Wall-clock budget of the run (s) once the graph is up.
    settle : float
        Sim seconds after LEVITATE before scenario time 0 (``initial: levitating``).
    progress : callable, optional
        ``progress(text)`` at each step of the run.
    compose : str, optional
        How the nodes are hosted (:data:`maglev_bringup.graph.COMPOSE`); default the
        entry scripts' (``all``: one process, the control path by calls; ``separate``:
        one process per node).
    truth_plant : maglev_bringup.truth_plant.TruthPlant, optional
        The simulated rig's plant apart from the design plant: the ``sim`` node's
        ``plant_file`` (a perturbed plant is written to ``truth_plant.yaml`` in the
        run's log directory); the estimator and controller keep theirs.

    Returns
    -------
    GraphScenarioResult

    Raises
    ------
    ValueError
        bad scenario, override or argument (nothing started).
    GraphScenarioError
        the graph failed (a node did not start or died, a service refused, time-out);
        the graph is stopped in every case.
    """
    from .commands.demo import DemoError, Session, summarise
    from .graph import Graph, GraphError, RigClient, repo_root, sim_graph, validate_namespace

    plan = prepare(scenario, duration=duration, seed=seed, sim=sim, controller=controller,
                   estimator=estimator)
    sc, T = plan.scenario, plan.duration
    if not (timeout > 0 and math.isfinite(timeout)):
        raise ValueError(f"timeout = {timeout!r}: expected a finite value > 0 (s)")
    if not (settle >= 0 and math.isfinite(settle)):
        raise ValueError(f"settle = {settle!r}: expected a finite value >= 0 (s)")
    cparams, sparams, eparams, travel = plan.controller, plan.sim, plan.estimator, plan.travel
    root = repo_root() if root is None else Path(root)
    ns = validate_namespace(namespace if namespace else _unique_namespace())
    if log_dir is None:
        from .sim_rig import default_log_dir

        log_dir = default_log_dir(root, "simulate", ns)
    from .sim_rig import DEFAULT_COMPOSE, DEFAULT_EXECUTOR

    # the shipped composition (sim_rig's defaults); ground truth at 100 Hz unless the
    # scenario says otherwise: enough for every metric, and the client keeps up with it
    sparams = {"truth_decimation": TRUTH_DECIMATION, "lockstep_max_rate": SCENARIO_MAX_RATE, **sparams}
    if truth_plant is not None:
        sparams["plant_file"] = truth_plant.file_for(log_dir)
    specs = sim_graph("lockstep", "sim", root=root, sim_parameters=sparams,
                      compose=compose or DEFAULT_COMPOSE, executor=DEFAULT_EXECUTOR,
                      node_parameters={"controller": cparams, "estimator": eparams})
    say = progress or (lambda _text: None)

    graph = Graph(specs, namespace=ns, env=env, root=root, log_dir=log_dir)
    client = None
    started = time.monotonic()
    events: list[dict] = []
    moves: list[dict] = []
    try:
        try:
            graph.start()
        except GraphError as exc:
            raise GraphScenarioError(str(exc)) from exc
        client = RigClient(ns, use_sim_time=True)
        ses = Session(client, graph, timeout=timeout)
        try:
            ses.connect(services=("set_mode", "move", "inject_disturbance"))
            if sc.initial == "levitating":
                t0 = ses.levitate(settle=settle)
                say(f"{sc.name}: levitating, scenario time 0 at graph t = {t0:.3f} s")
            else:
                t0 = ses.sim_time()
            shift = t0
            slowed = False
            for i, e in enumerate(plan.events):     # (an event past the duration is never applied)
                nxt = plan.events[i + 1] if i + 1 < len(plan.events) else None
                if e.action == "move" and nxt is not None and nxt.action == "force":
                    # the force is due relative to the move's start, known only once the move
                    # runs: from the move's time on, the sim goes slowly until it is scheduled
                    ses.wait_sim(shift + float(e.t))
                    slowed = _set_rate(ses, HANDOFF_RATE)
                shift = _apply(ses, e, shift, events, moves, lambda text: say(f"{sc.name}: {text}"))
                if slowed and e.action == "force":
                    slowed = not _set_rate(ses, sparams["lockstep_max_rate"])
            end = shift + T
            ses.wait_sim(end)
            say(f"{sc.name}: done at graph t = {ses.sim_time():.3f} s")
        except DemoError as exc:
            raise GraphScenarioError(_describe(exc, client, graph)) from exc
        wall = time.monotonic() - ses.wall0
        steps = client.latest_seq() - ses.seq0
        gt = client.truth()
        gt = gt[gt[:, 0] <= end + 1e-9]
        summ = summarise(gt, client, ses.requests,
                         [(ev["action"], ev["t"], {k: v for k, v in ev.items() if k not in ("t", "action")})
                          for ev in events],
                         moves, steps, wall)
        metrics = add_creep(summ["metrics"], gt[:, 0], gt[:, 2:13], moves, travel)
    finally:
        if client is not None:
            client.close()
        codes = graph.stop()
    return GraphScenarioResult(
        scenario=sc.name, dt=float(np.median(np.diff(gt[:, 0]))) if gt.shape[0] > 1 else math.nan,
        metrics=metrics, moves=moves, events=events, requests=list(ses.requests), steps=int(steps),
        wall_time=float(wall), t0=float(t0), samples=int(gt.shape[0]), namespace=ns,
        log_dir=str(graph.log_dir) if graph.log_dir else None, exit_codes=dict(codes),
        total_wall_time=time.monotonic() - started, truth=gt)


#: periods per wall second at most of a scenario's lockstep sim: its events are service calls
#: from this process, outside the lockstep loop; flat out (3000-4000 periods/s) the sim ran
#: past a force due 1 s after a move before the call that schedules it could be made, on a
#: loaded machine (GraphScenarioError "the sim clock passed it"); at 1000 that 1 s is 1 s of wall
SCENARIO_MAX_RATE = 1000.0


#: periods per wall second of a scenario's lockstep sim between a move request and the
#: force due relative to the move's start: the client learns the start from the move's
#: first progress report and then schedules the force; 1 s of sim time is then 10 s of wall
#: time (at SCENARIO_MAX_RATE a starved client once took longer than the 1 s)
HANDOFF_RATE = 100.0


def _set_rate(ses, rate: float) -> bool:
    """The sim's ``lockstep_max_rate`` (True when set)."""
    from .commands.demo import DemoError

    r = ses.client.set_sim_parameter("lockstep_max_rate", float(rate))
    if r is None or not r[0]:
        raise DemoError(f"sim lockstep_max_rate = {rate:g}: {'no answer' if r is None else r[1]}")
    return True


def _describe(exc: Exception, client, graph) -> str:
    lines = [str(exc)]
    for stamp, mode_name, faults in (client.fault_log if client is not None else [])[-6:]:
        lines.append(f"  t = {stamp:.3f} s  controller {mode_name}" + (f": {'; '.join(faults)}" if faults else ""))
    for child in graph.check():
        lines.append(graph.describe_exit(child, tail=10))
    if graph.log_dir:
        lines.append(f"  node logs in {graph.log_dir}")
    return "\n".join(lines)


def _apply(ses, e, shift: float, events: list, moves: list, say) -> float:
    """Apply scenario event ``e`` at graph time ``shift + e.t``; returns the new shift."""
    from .commands.demo import DemoError

    c = ses.client
    a = dict(e.args)
    target = shift + float(e.t)
    if e.action == "force":
        # scheduled at once (the sim keeps it until its start time): a composed lockstep graph
        # runs ahead of a client that would wait for the moment
        kind = str(a.get("kind", "impulse"))
        force = [float(v) for v in a.get("force", (0.0, 0.0, 0.0))]
        dur = float(a.get("duration", 0.0))
        now = ses.now()  # the rig's present time (the recording may lag behind it)
        if now >= target:
            raise DemoError(f"force at {target:.3f} s: the sim clock ({now:.3f} s) passed it before "
                            "it could be scheduled")
        resp = c.inject(force, target, dur, kind=kind)
        if resp is None or not resp.accepted:
            raise DemoError(f"sim/inject_disturbance refused: {getattr(resp, 'reason', 'no answer')}")
        events.append({"t": target, "action": "force", "kind": kind, "force": force, "duration": dur})
        say(f"{kind} {force} N at t = {target:.3f} s")
        return shift
    ses.wait_sim(target)
    t_call = ses.now()
    if e.action == "move":
        mv = _move(ses, float(a.get("distance_y", 0.0)), float(a.get("distance_z", 0.0)),
                   float(a["max_speed"]), float(a.get("period", 0.0)), t_call)
        moves.append(mv)
        events.append({"t": mv["t"], "action": "move", "distance_y": mv["distance"][0],
                       "distance_z": mv["distance"][1], "max_speed": mv["max_speed"],
                       "period": mv["period"]})
        say(f"move {mv['move_id']} from t = {mv['t']:.3f} s, planned end "
            f"{mv['planned_end']:.3f} s (requested at {target:.3f} s)")
        return shift + (mv["t"] - target)  # later events keep their offset to the move's start
    if e.action in ("levitate", "land", "estop", "reset"):
        r = c.set_mode(e.action, str(a.get("levitation_law", "") or ""))
        ok = bool(r is not None and r.success)
        ses.requests.append((t_call, e.action, ok, getattr(r, "reason", "no answer")))
        return shift
    if e.action == "cancel_move":
        from std_srvs.srv import Trigger

        r = c.call("cancel_move", Trigger.Request())
        ses.requests.append((t_call, "cancel_move", bool(r is not None and r.success),
                             getattr(r, "message", "no answer")))
        return shift
    raise ValueError(f"event action = {e.action!r}: expected one of {', '.join(SUPPORTED_ACTIONS)}")


def _move(ses, dy: float, dz: float, vmax: float, period: float, t_call: float) -> dict:
    """``controller/move``; start and planned end from the controller's progress reports."""
    from .commands.demo import DemoError

    c = ses.client
    truth = ses.truth_rows()
    start = [float(truth[-1, 2 + 7]), float(truth[-1, 2 + 9])] if truth.size else [0.0, 0.0]
    resp = c.move(dy, dz, vmax, period)
    if resp is None or not resp.accepted:
        raise DemoError(f"controller/move refused: {getattr(resp, 'reason', 'no answer')}")
    mid = int(resp.move_id)
    mv = {"t": t_call, "accepted": True, "reason": "", "distance": [dy, dz], "max_speed": vmax,
          "period": period, "start_slider": start, "move_id": mid, "duration": float(resp.duration),
          "effective_max_speed": float(resp.max_speed), "cruise_time": float(resp.cruise_time),
          "accel_time": float(resp.accel_time), "planned_end": t_call + float(resp.duration)}

    def running():
        return [(t, m) for t, m in c.progress_reports() if int(m.move_id) == mid and int(m.state) == 0]

    # the controller starts the move with the next estimate: its first report (RUNNING) names
    # the start sample and the time left; the sim runs on meanwhile, so wait for it
    while not running():
        c.wait_for(lambda: bool(running()), min(1.0, ses.left()))
    t_first, m_first = running()[0]
    mv["t"] = float(t_first)
    mv["planned_end"] = float(t_first + m_first.time_left)
    rows = ses.truth_rows()
    i = int(np.searchsorted(rows[:, 0], mv["t"] - 1e-9))
    if i < rows.shape[0]:
        mv["start_slider"] = [float(rows[i, 2 + 7]), float(rows[i, 2 + 9])]
    return mv
