"""Offline closed loop: the graph's wiring without ROS, driven by a scenario (pure, no rclpy).

It runs the one control loop of every host (:class:`maglev_model.loop.ControlLoop`,
docs/architecture.md) over the simulated rig (:class:`maglev_sim.hardware.SimulatedRig`)::

    loop.read(t, dt)     # sim: raw_sample k (rig.sample())
    loop.update(t, dt)   # estimator: state_estimate k (Observer.update);
                         # controller: actuator_command k (LevitationController.update)
    loop.write(t, dt)    # sim: integrate [t_k, t_k+1) with cmd_{k-1}, latch cmd_k

so the one-sample delay of the timing convention is the rig's own latch: the
command answering sample k acts over ``[t_{k+1}, t_{k+2})``, as in lockstep.
The controller core (:class:`maglev_control.levitation.LevitationController`)
owns the mode machine and the :class:`~maglev_control.conveyor.Conveyor`
(its servo replaces the slider commands while a move runs), as in the
``controller`` node. Scenario events (``maglev_sim.scenarios``,
``config/scenarios/*.yaml``) are applied at the sample tick they name, before
that sample is answered: disturbances are scheduled on the rig (as
``sim/inject_disturbance``), mode requests go to ``controller.request`` (as
``controller/set_mode``), moves to ``controller.move`` with the sample's slider
position (as ``controller/move``), sensor faults to ``rig.set_sensor_fault``.
The pieces are built from the nodes' parameter files (``config/sim.yaml``,
``config/estimator.yaml``, ``config/controller.yaml``) plus the scenario's
overrides.

:func:`run` returns an :class:`OfflineResult` with the time histories
(numpy arrays, one row per recorded sample: ``t``, ``truth`` (11),
``estimate`` (9), ``command`` ``[e, uy, uz]``, ``enable``, ``mode``, ...) and
the metrics of :func:`compute_metrics`: the run summary of
:func:`maglev_analysis.metrics.run_summary` (its docstring defines each
metric and its unit: ``max_abs_x_m``, ``touched_pole_face``,
``settling_time_s``, ``ring_down_time_s`` {y, z} and per impulse
``ring_down``, ``residual_swing_m`` {y, z}, ``rms_estimation_error_m``
{x, y, z}, ``final_position_error_m``, ...) of the true state, plus
``steps_per_second``. ``./maglev demo`` computes the same from the ground
truth it records, ``./maglev analyze`` from a bag.

Speed: one step is the rig's compiled integration plus the observer's and
the controller's small mat-vec updates; the histories are preallocated
(``record_every`` decimates them for long runs) and the loop allocates
nothing of its own.
"""

from __future__ import annotations

import math
import time
from collections import namedtuple
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from maglev_analysis import metrics as M

__all__ = [
    "Event",
    "OfflineResult",
    "OfflineScenario",
    "compute_metrics",
    "list_scenarios",
    "load_scenario",
    "run",
    "run_scenario",
    "to_jsonable",
]

try:  # the contract's Command
    from maglev_model.signals import Command
except ImportError:  # pragma: no cover - same fields until maglev_model has it
    Command = namedtuple("Command", "coil_voltage slider_velocity enable")

#: maglev_msgs/ControllerStatus MODE_* (the controller's mode numbers)
MODE_IDLE, MODE_LIFTOFF, MODE_LEVITATE, MODE_LANDING, MODE_ESTOP, MODE_FAULT = range(6)
MODE_NAMES = ("idle", "liftoff", "levitate", "landing", "estop", "fault")
#: maglev_msgs/RawSample flags
FLAG_POLE_CONTACT = 2
FLAG_ON_SUPPORT = 4


# ----------------------------------------------------------------------------
# scenarios


@dataclass(frozen=True)
class Event:
    """One scenario event at sim time ``t``.

    ``action``: ``levitate``, ``land``, ``estop``, ``reset`` (mode requests),
    ``force`` (``kind`` impulse/step/clear, ``force`` [3] N, ``duration`` s),
    ``move`` (``distance_y``, ``distance_z`` m, ``max_speed`` m/s, ``period`` s),
    ``cancel_move``, ``sensor_fault`` (``channel``, ``mode``).
    """

    t: float
    action: str
    args: Mapping[str, Any] = field(default_factory=dict)


@dataclass
class OfflineScenario:
    """What the offline loop needs of a scenario (built from ``maglev_sim.scenarios``)."""

    name: str
    duration: float
    dt: float = 1.0e-3
    seed: int = 0
    initial: str = "support"  #: "support" (ball on the support, coil off) or "levitating"
    sim: Mapping[str, Any] = field(default_factory=dict)  #: SimOptions overrides
    estimator: Mapping[str, Any] = field(default_factory=dict)  #: estimator parameter overrides (flat)
    controller: Mapping[str, Any] = field(default_factory=dict)  #: controller parameter overrides (flat)
    events: list = field(default_factory=list)  #: [Event], sorted by t
    description: str = ""
    source: Any = None  #: the scenario object it was built from


def _scenarios_module():
    from maglev_sim import scenarios  # noqa: PLC0415 - optional until it exists
    return scenarios


def list_scenarios() -> list[str]:
    """Names of the scenarios (``config/scenarios/*.yaml``)."""
    mod = _scenarios_module()
    names = mod.list_scenarios()
    return sorted(names)


def load_scenario(name: str) -> OfflineScenario:
    """The named scenario as an :class:`OfflineScenario` (``ParameterError`` naming the
    valid ones when unknown)."""
    return offline_scenario(_scenarios_module().load_scenario(name))


def offline_scenario(sc: Any) -> OfflineScenario:
    """Convert a :class:`maglev_sim.scenarios.Scenario` into an :class:`OfflineScenario`.

    ``mode_requests`` become mode events, ``disturbances`` force events,
    ``moves`` move events and ``sensor_faults`` sensor-fault events; the
    ``controller`` mapping (levitation_law, vibration_control, servo_law,
    servo_W, ...) is passed to the controller as parameter overrides.
    """
    if isinstance(sc, OfflineScenario):
        return sc
    events = []
    for r in sc.mode_requests:
        events.append(Event(float(r.time), r.request,
                            {"levitation_law": r.levitation_law} if r.levitation_law else {}))
    for d in sc.disturbances:
        events.append(Event(float(d.start), "force", {"kind": d.kind, "force": list(d.force),
                                                      "duration": float(d.duration)}))
    for m in sc.moves:
        events.append(Event(float(m.start), "move", {"distance_y": m.distance_y, "distance_z": m.distance_z,
                                                     "max_speed": m.max_speed, "period": m.period}))
    for f in sc.sensor_faults:
        events.append(Event(float(f.time), "sensor_fault", {"channel": f.channel, "mode": f.mode}))
    events.sort(key=lambda e: e.t)
    return OfflineScenario(
        name=sc.name, duration=float(sc.duration), dt=float(sc.period), seed=int(sc.seed),
        initial=sc.initial, sim=dict(sc.sim), controller=dict(sc.controller),
        estimator=dict(getattr(sc, "estimator", {})), events=events,
        description=sc.description, source=sc)


# ----------------------------------------------------------------------------
# result


@dataclass
class OfflineResult:
    """Time histories of one offline run (row i = recorded sample i) and its metrics."""

    scenario: str
    dt: float
    t: np.ndarray  #: (N,) s
    truth: np.ndarray  #: (N, 11) true state at t
    estimate: np.ndarray  #: (N, 9) x_k|k (deviations)
    command: np.ndarray  #: (N, 3) [e (V, absolute), uy, uz (m/s)] answering sample k
    enable: np.ndarray  #: (N,) bool
    mode: np.ndarray  #: (N,) int, ControllerStatus MODE_* after the update at t
    current: np.ndarray  #: (N,) measured coil current (A)
    flags: np.ndarray  #: (N,) RawSample flags
    force: np.ndarray  #: (N, 3) external force scheduled at t (N)
    events: list  #: [Event] applied
    moves: list  #: one dict per move request: t, accepted, reason, distance, planned_end, start_slider
    requests: list  #: [(t, request, accepted, reason)] mode requests
    steps: int
    wall_time: float  #: s
    pole_contacts: int = 0
    metrics: dict = field(default_factory=dict)

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.wall_time if self.wall_time > 0 else math.nan

    def as_dict(self, histories: bool = False) -> dict:
        out = {"scenario": self.scenario, "dt": self.dt, "steps": self.steps,
               "wall_time_s": self.wall_time, "steps_per_second": self.steps_per_second,
               "metrics": self.metrics, "moves": self.moves,
               "requests": [list(r) for r in self.requests],
               "events": [{"t": e.t, "action": e.action, **dict(e.args)} for e in self.events]}
        if histories:
            out["histories"] = {k: getattr(self, k) for k in
                                ("t", "truth", "estimate", "command", "enable", "mode", "current",
                                 "flags", "force")}
        return to_jsonable(out)


def to_jsonable(value: Any) -> Any:
    """numpy -> lists, nan/inf -> None (strict JSON)."""
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


# ----------------------------------------------------------------------------
# the pieces (built the way the nodes build them, from config/<node>.yaml)


def _node_parameters(node: str, overrides: Mapping[str, Any]) -> dict:
    from maglev_model.params import config_path, load_ros_parameters

    try:
        flat = load_ros_parameters(config_path(f"{node}.yaml"), f"{node}_file")
    except Exception:  # noqa: BLE001 - a missing file means the defaults
        flat = {}
    flat.update(dict(overrides or {}))
    return flat


#: Estimator settings whenever it observes the simulated rig. The simulated Hall
#: sensors follow (3.16) exactly, so their steady voltages are the model's (3.21);
#: config/estimator.yaml keeps ``plant`` (hall.H1 as calibrated on the real rig,
#: Table 3.3, what ``estimator/calibrate`` writes). Without this the estimate of the
#: simulated ball is biased by the 0-10 mV differences (about 0.3 mm in x).
SIMULATED_RIG_ESTIMATOR = {"hall_steady": "model"}


def make_observer(params, dt: float, overrides: Mapping[str, Any] | None = None):
    from maglev_estimator.observer import Observer, ObserverConfig

    flat = _node_parameters("estimator", {**SIMULATED_RIG_ESTIMATOR, **dict(overrides or {})})
    return Observer(params, ObserverConfig.from_mapping(flat), dt)


def make_controller(params, dt: float, overrides: Mapping[str, Any] | None = None):
    """:class:`maglev_control.levitation.LevitationController` from config/controller.yaml
    + ``overrides`` (flat names, or the scenario vocabulary: levitation_law,
    vibration_control, servo_law, servo_W)."""
    from maglev_control.levitation import LevitationConfig, LevitationController

    flat = _node_parameters("controller", overrides or {})
    return LevitationController(params, LevitationConfig.from_mapping(flat), dt)


def sim_options(overrides: Mapping[str, Any] | None = None):
    """SimOptions as the ``sim`` node has them: config/sim.yaml (when present) + ``overrides``."""
    from maglev_sim.options import option_fields, options_from_dict

    names = set(option_fields())
    base = {k: v for k, v in _node_parameters("sim", {}).items() if k in names}
    return options_from_dict({**base, **dict(overrides or {})}, prefix="sim")


def _fields(res: Any) -> dict:
    out = {}
    for name in ("move_id", "duration", "max_speed", "cruise_time", "accel_time"):
        if hasattr(res, name):
            out[name] = getattr(res, name)
    return out


def equilibrium_state(params) -> np.ndarray:
    """The 11-state of the levitated ball at rest (``maglev_model.dynamics.equilibrium_state``)."""
    from maglev_model.dynamics import equilibrium_state as eq

    return np.asarray(eq(params), dtype=float)


# ----------------------------------------------------------------------------
# the loop


def run(scenario: OfflineScenario | str, *, params=None, duration: float | None = None,
        record_every: int = 1, sim: Mapping[str, Any] | None = None,
        estimator: Mapping[str, Any] | None = None, controller: Mapping[str, Any] | None = None,
        seed: int | None = None, progress: Callable[[float], None] | None = None,
        metrics: bool = True, metric_options: Mapping[str, Any] | None = None,
        rig: Any = None, truth: Any = None) -> OfflineResult:
    """Run ``scenario`` (a name or an :class:`OfflineScenario`) in the offline closed loop.

    ``duration`` overrides the scenario's; ``sim``/``estimator``/``controller``
    are overrides on top of the scenario's (SimOptions names; flat parameter
    names of config/estimator.yaml, config/controller.yaml); ``record_every``
    keeps every n-th sample in the histories (the metrics then see the
    decimated signals); ``progress(t)`` is called about once a simulated second.
    ``params`` is the design plant of the observer and the controller (default
    config/plant.yaml); ``truth`` (a ``ModelParams``, default ``params``) is the
    plant of the simulated rig alone (:mod:`maglev_bringup.truth_plant`).
    ``rig``: the simulated rig itself (a :class:`maglev_sim.rig.Rig` or one with its API),
    instead of one built from ``truth`` (or ``params``), the scenario's and ``sim``'s options and
    the seed (it is reset here).
    """
    from maglev_model.loop import ControlLoop, ControllerStage, ObserverStage
    from maglev_model.params import load_params
    from maglev_sim.hardware import SimulatedRig
    from maglev_sim.rig import Rig

    sc = load_scenario(scenario) if isinstance(scenario, str) else offline_scenario(scenario)
    params = load_params() if params is None else params
    dt = float(sc.dt)
    T = float(sc.duration if duration is None else duration)
    if not (T > 0 and math.isfinite(T)):
        raise ValueError(f"duration = {T!r}: expected a finite value > 0 (s)")
    record_every = max(1, int(record_every))
    rig_params = params if truth is None else truth
    if rig is None:
        options = sim_options({**dict(sc.sim), **dict(sim or {})})
        rig = Rig(rig_params, options, int(sc.seed if seed is None else seed))
    obs = make_observer(params, dt, {**sc.estimator, **dict(estimator or {})})
    ctl = make_controller(params, dt, {**sc.controller, **dict(controller or {})})

    if sc.initial == "levitating":
        rig.reset(state=equilibrium_state(rig_params),
                  command=Command(rig_params.plant.E1, (0.0, 0.0), True))
        obs.reset()
        ctl.start_levitating()
    else:
        rig.reset()

    n_steps = int(round(T / dt))
    n_rec = n_steps // record_every + 1
    t_h = np.zeros(n_rec)
    truth_h = np.zeros((n_rec, 11))
    est_h = np.zeros((n_rec, 9))
    cmd_h = np.zeros((n_rec, 3))
    en_h = np.zeros(n_rec, dtype=bool)
    mode_h = np.zeros(n_rec, dtype=np.int8)
    cur_h = np.zeros(n_rec)
    flags_h = np.zeros(n_rec, dtype=np.uint32)

    events = list(sc.events)
    ev_k = [int(round(e.t / dt)) for e in events]
    # forces are scheduled up front (absolute start times), as sim/inject_disturbance would
    for e in events:
        if e.action == "force":
            a = e.args
            rig.schedule_force(a.get("kind", "impulse"), a.get("force", (0, 0, 0)), e.t,
                               float(a.get("duration", 0.0)))
    moves: list[dict] = []
    requests: list = []
    ei = 0
    n_ev = len(events)
    state = rig.state  # view
    loop = ControlLoop(SimulatedRig(rig), ObserverStage(obs), ControllerStage(ctl))
    read, update, write = loop.read, loop.update, loop.write
    next_progress = 1.0
    j = 0
    t0 = time.perf_counter()
    for k in range(n_steps + 1):
        t = k * dt
        s = read(t, dt)
        # scenario events at this tick (before the sample is answered, like a service call)
        while ei < n_ev and ev_k[ei] <= k:
            _apply_event(events[ei], ctl, rig, s, moves, requests)
            ei += 1
        cmd = update(t, dt)
        est = loop.estimate
        if k % record_every == 0:
            t_h[j] = s.t
            truth_h[j] = state
            est_h[j] = est.state
            sv = cmd.slider_velocity
            c = cmd_h[j]
            c[0] = cmd.coil_voltage
            c[1] = sv[0]
            c[2] = sv[1]
            en_h[j] = cmd.enable
            mode_h[j] = ctl.mode
            cur_h[j] = s.current
            flags_h[j] = s.flags
            j += 1
        if k == n_steps:
            break
        write(t, dt)
        if progress is not None and rig.t >= next_progress:
            progress(rig.t)
            next_progress += 1.0
    wall = time.perf_counter() - t0
    force_h = _force_history(t_h[:j], events)
    for mv in moves:
        if mv.get("accepted"):
            mv["end_progress"] = _progress_dict(ctl.move_progress)
    res = OfflineResult(
        scenario=sc.name, dt=dt * record_every, t=t_h[:j], truth=truth_h[:j], estimate=est_h[:j],
        command=cmd_h[:j], enable=en_h[:j], mode=mode_h[:j], current=cur_h[:j], flags=flags_h[:j],
        force=force_h, events=events, moves=moves, requests=requests, steps=n_steps, wall_time=wall,
        pole_contacts=int(rig.events().pole_contacts))
    if metrics:
        res.metrics = compute_metrics(res, **dict(metric_options or {}))
    return res


def _progress_dict(p: Any) -> dict:
    if p is None:
        return {}
    out = {}
    for name in ("move_id", "state", "fraction", "position_error", "residual_swing", "message", "phase"):
        if hasattr(p, name):
            v = getattr(p, name)
            out[name] = int(v) if name == "state" else (list(v) if isinstance(v, tuple) else v)
    return out


def _apply_event(e: Event, ctl, rig, s, moves: list, requests: list) -> None:
    """One scenario event at sample ``s``, as the node's service / parameter callbacks apply it."""
    a = e.args
    if e.action in ("levitate", "land", "estop", "reset"):
        ok, reason = ctl.request(e.action, str(a.get("levitation_law", "") or ""))
        requests.append((float(s.t), e.action, bool(ok), str(reason)))
    elif e.action == "move":
        pos = np.array(s.slider_position, dtype=float)
        dy, dz = float(a.get("distance_y", 0.0)), float(a.get("distance_z", 0.0))
        vmax, period = float(a["max_speed"]), float(a.get("period", 0.0))
        res = ctl.move(dy, dz, vmax, period, pos)
        mv = {"t": float(s.t), "accepted": bool(res.accepted), "reason": str(res.reason),
              "distance": [dy, dz], "max_speed": vmax, "start_slider": pos.tolist(), **_fields(res)}
        if res.accepted:
            mv["planned_end"] = float(s.t) + float(res.duration)
        moves.append(mv)
    elif e.action == "cancel_move":
        res = ctl.cancel_move()
        requests.append((float(s.t), "cancel_move", bool(res.success), str(res.message)))
    elif e.action == "sensor_fault":
        rig.set_sensor_fault(str(a["channel"]), str(a.get("mode", "none")))
    elif e.action == "force":
        pass  # scheduled up front
    else:
        raise ValueError(f"event action = {e.action!r}: expected levitate, land, estop, reset, force, "
                         "move, cancel_move or sensor_fault")


def _force_history(t: np.ndarray, events: Sequence[Event]) -> np.ndarray:
    f = np.zeros((t.size, 3))
    eps = 1e-9
    for e in events:
        if e.action != "force":
            continue
        kind = e.args.get("kind", "impulse")
        if kind == "clear":
            f[t >= e.t - eps] = 0.0
            continue
        dur = float(e.args.get("duration", 0.0))
        end = math.inf if (kind == "step" and dur == 0.0) else e.t + dur
        sel = (t >= e.t - eps) & (t < end - eps)
        f[sel] += np.asarray(e.args.get("force", (0, 0, 0)), dtype=float)
    return f


# ----------------------------------------------------------------------------
# metrics


def compute_metrics(res: OfflineResult, settling_tolerance: float = 5.0e-5,
                    ring_fraction: float = 0.1, ring_window: float = 3.5,
                    swing_window: tuple = (0.5, 2.5), impulse_swing_window: tuple = (2.0, 3.0),
                    final_window: float = 0.5) -> dict:
    """The metrics of one run: :func:`maglev_analysis.metrics.run_summary` of its histories.

    Parameters
    ----------
    res : OfflineResult
        The run: its true state ``truth``, ``estimate``, ``mode``, ``flags``,
        ``events``, ``moves``, ``requests`` and the engine's
        ``pole_contacts``.
    settling_tolerance, ring_fraction, ring_window, swing_window, impulse_swing_window, final_window
        The options of :func:`~maglev_analysis.metrics.run_summary` (m, -,
        s, s, s, s), with its defaults.

    Returns
    -------
    dict
        The run summary (JSON-ready: non-finite numbers as None) and
        ``steps_per_second`` (simulated samples per wall-clock second).
    """
    out = M.run_summary(res.t, res.truth, res.estimate, res.mode, res.flags, res.events, res.moves,
                        res.requests, pole_contacts=res.pole_contacts,
                        settling_tolerance=settling_tolerance, ring_fraction=ring_fraction,
                        ring_window=ring_window, swing_window=swing_window,
                        impulse_swing_window=impulse_swing_window, final_window=final_window)
    out["steps_per_second"] = res.steps_per_second
    return to_jsonable(out)


def run_scenario(name: str, **kwargs: Any) -> OfflineResult:
    """:func:`run` of a scenario by name."""
    return run(name, **kwargs)
