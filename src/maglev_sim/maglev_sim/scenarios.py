"""Scenarios: the source's experiments as YAML files, their schema, loader and validation (pure).

A scenario file (``config/scenarios/<name>.yaml``) describes one run of the
closed loop; the offline runner (``./maglev simulate``) and the graph tests
read it. Schema (SI units; every key but ``duration`` optional)::

    name: impulse_vibration_control   # = the file name without .yaml
    description: text
    source: "Fig. 4.10"               # where the source shows it
    duration: 8.0                     # s, > 0
    period: 1.0e-3                    # s, control period (default 1 ms)
    seed: 0                           # noise seed (int >= 0)
    initial: levitating               # "support" (ball resting, coil off) or
                                      # "levitating" (equilibrium, e = E1 latched)
    sim: {anti_alias_filter: true}    # SimOptions overrides (keys of config/sim.yaml)
    controller:                       # controller options, passed through to the
      levitation_law: lqg             #   controller (free-form mapping of scalars/lists;
      servo_law: none                 #   vocabulary: levitation_law lqg|lqi|gap_integral,
      vibration_control: false        #   vibration_control bool, servo_law
                                      #   none|optimal|integral|two_dof, servo_W, ...)
    estimator: {augmented.enabled: true}  # estimator parameter overrides (flat names of
                                      #   config/estimator.yaml; scalars or lists of scalars)
    mode_requests:                    # timed controller mode requests
      - {time: 0.0, request: levitate}          # levitate | land | estop | reset
    disturbances:                     # forces on the ball, thesis frame (x down)
      - {kind: impulse, force: [0.10, 0.15, 0.20], start: 1.0, duration: 0.010}
      - {kind: step, force: [0.0, 0.05, 0.0], start: 2.5}      # duration 0/absent = forever
    moves:                            # conveyance moves (maglev_msgs/Move fields)
      - {start: 1.5, distance_y: 0.25, distance_z: 0.0, max_speed: 0.225, period: 0.0}
    sensor_faults:                    # timed sensor faults
      - {time: 2.0, channel: h1, mode: open}
    expect: {}                        # free-form: the source's numbers, for reports/checks

Unknown keys are errors (typos must not pass silently); every error is a
``ParameterError`` naming the file and the key.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from maglev_model.dynamics import equilibrium_state
from maglev_model.params import CONFIG_DIR_ENV, ModelParams, load_yaml
from maglev_model.validation import (
    ParameterError,
    check_choice,
    check_finite,
    check_int,
    check_mapping,
    check_nonnegative,
    check_positive,
    check_shape,
    check_string,
    check_unknown_keys,
    require_key,
)

from .options import CHANNELS, FAULT_MODES, SimOptions, options_from_dict

__all__ = [
    "INITIAL_STATES",
    "MODE_REQUESTS",
    "Disturbance",
    "ModeRequest",
    "MoveSpec",
    "Scenario",
    "SensorFaultEvent",
    "list_scenarios",
    "load_scenario",
    "scenario_dirs",
    "scenario_from_dict",
]

INITIAL_STATES = ("support", "levitating")
MODE_REQUESTS = ("levitate", "land", "estop", "reset")
_TOP_KEYS = ("name", "description", "source", "duration", "period", "seed", "initial", "sim",
             "controller", "estimator", "mode_requests", "disturbances", "moves", "sensor_faults", "expect")


@dataclass(frozen=True)
class Disturbance:
    """A scheduled force: ``kind`` impulse|step, ``force`` [fx, fy, fz] (N), ``start``,
    ``duration`` (s; a step with 0 lasts forever)."""

    kind: str
    force: tuple[float, float, float]
    start: float
    duration: float


@dataclass(frozen=True)
class MoveSpec:
    """A conveyance move requested at ``start`` (s); fields of maglev_msgs/Move."""

    start: float
    distance_y: float
    distance_z: float
    max_speed: float
    period: float = 0.0


@dataclass(frozen=True)
class ModeRequest:
    """A controller mode request at ``time`` (s)."""

    time: float
    request: str
    levitation_law: str = ""


@dataclass(frozen=True)
class SensorFaultEvent:
    """A sensor fault set at ``time`` (s) (``mode`` none clears it)."""

    time: float
    channel: str
    mode: str


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the meaning of each field)."""

    name: str
    duration: float
    description: str = ""
    source: str = ""
    period: float = 1.0e-3
    seed: int = 0
    initial: str = "support"
    sim: Mapping[str, Any] = field(default_factory=dict)
    controller: Mapping[str, Any] = field(default_factory=dict)
    estimator: Mapping[str, Any] = field(default_factory=dict)
    mode_requests: tuple[ModeRequest, ...] = ()
    disturbances: tuple[Disturbance, ...] = ()
    moves: tuple[MoveSpec, ...] = ()
    sensor_faults: tuple[SensorFaultEvent, ...] = ()
    expect: Mapping[str, Any] = field(default_factory=dict)
    path: str = ""

    @property
    def steps(self) -> int:
        """Number of control periods in ``duration``."""
        return int(round(self.duration / self.period))

    def sim_options(self, base: SimOptions | None = None) -> SimOptions:
        """``base`` (default ``SimOptions()``, e.g. loaded from config/sim.yaml) with ``sim`` applied."""
        return options_from_dict(self.sim, base, "sim")

    def initial_state(self, params: ModelParams) -> np.ndarray | None:
        """The rig's initial 11-state: ``None`` (on the support) or the equilibrium."""
        return equilibrium_state(params) if self.initial == "levitating" else None

    def initial_command(self, params: ModelParams, command_type=None):
        """The command latched for the first period: E1 when levitating, else ``None`` (safe)."""
        if self.initial != "levitating":
            return None
        if command_type is None:
            from .reference import Command as command_type
        return command_type(params.plant.E1, (0.0, 0.0), True)

    def apply(self, rig) -> None:
        """Reset ``rig`` to the initial condition (seed included) and schedule the disturbances.

        Timed sensor faults, mode requests and moves are the runner's business
        (they happen at their times).
        """
        rig.reset(self.initial_state(rig.params), seed=self.seed,
                  command=self.initial_command(rig.params))
        for d in self.disturbances:
            rig.schedule_force(d.kind, d.force, d.start, d.duration)


def _list(name: str, value: Any) -> list:
    if value is None:
        return []
    if not isinstance(value, list):
        raise ParameterError(f"{name} = {value!r}: expected a list")
    return value


def _time(name: str, value: Any, duration: float) -> float:
    t = check_nonnegative(name, value, "s")
    if t >= duration:
        raise ParameterError(f"{name} = {t!r}: expected < duration = {duration!r} (s)")
    return t


def _plain(name: str, value: Any) -> Any:
    if isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, list) and all(isinstance(v, (bool, int, float, str)) for v in value):
        return list(value)
    raise ParameterError(f"{name} = {value!r}: expected a scalar or a list of scalars")


def scenario_from_dict(d: Mapping[str, Any], name: str = "", path: str = "") -> Scenario:
    """Validate a parsed scenario mapping (see the module docstring).

    ``name``: expected name (the file stem); the file's ``name`` must match it.
    """
    check_mapping("scenario", d)
    check_unknown_keys(d, _TOP_KEYS, "scenario")
    file_name = check_string("name", d.get("name", name))
    if name and file_name != name:
        raise ParameterError(f"name = {file_name!r}: expected {name!r} (the file name)")
    if not file_name:
        raise ParameterError("name = '': expected a scenario name")
    duration = check_positive("duration", require_key(d, "duration", unit="s"), "s")
    period = check_positive("period", d.get("period", 1.0e-3), "s")
    if period > duration:
        raise ParameterError(f"period = {period!r}: expected <= duration = {duration!r} (s)")
    seed = check_int("seed", d.get("seed", 0), 0)
    initial = check_choice("initial", d.get("initial", "support"), INITIAL_STATES)
    sim = dict(check_mapping("sim", d.get("sim", {}) or {}))
    options_from_dict(sim, prefix="sim")  # validates keys and values
    controller = {}
    for key, value in check_mapping("controller", d.get("controller", {}) or {}).items():
        controller[check_string("controller key", key)] = _plain(f"controller.{key}", value)
    estimator = {}
    for key, value in check_mapping("estimator", d.get("estimator", {}) or {}).items():
        estimator[check_string("estimator key", key)] = _plain(f"estimator.{key}", value)

    requests = []
    for n, r in enumerate(_list("mode_requests", d.get("mode_requests"))):
        pre = f"mode_requests[{n}]"
        check_mapping(pre, r)
        check_unknown_keys(r, ("time", "request", "levitation_law"), pre)
        requests.append(ModeRequest(
            _time(f"{pre}.time", require_key(r, "time", pre, "s"), duration),
            check_choice(f"{pre}.request", require_key(r, "request", pre), MODE_REQUESTS),
            check_choice(f"{pre}.levitation_law", r.get("levitation_law", ""), ("", "lqg", "lqi", "gap_integral"))))

    disturbances = []
    for n, r in enumerate(_list("disturbances", d.get("disturbances"))):
        pre = f"disturbances[{n}]"
        check_mapping(pre, r)
        check_unknown_keys(r, ("kind", "force", "start", "duration"), pre)
        kind = check_choice(f"{pre}.kind", require_key(r, "kind", pre), ("impulse", "step"))
        force = check_shape(f"{pre}.force", require_key(r, "force", pre, "N"), (3,), "N")
        start = _time(f"{pre}.start", require_key(r, "start", pre, "s"), duration)
        dur = check_nonnegative(f"{pre}.duration", r.get("duration", 0.0), "s")
        if kind == "impulse" and dur <= 0.0:
            raise ParameterError(f"{pre}.duration = {dur!r}: expected > 0 for an impulse (s)")
        disturbances.append(Disturbance(kind, tuple(float(v) for v in force), start, dur))

    moves = []
    for n, r in enumerate(_list("moves", d.get("moves"))):
        pre = f"moves[{n}]"
        check_mapping(pre, r)
        check_unknown_keys(r, ("start", "distance_y", "distance_z", "max_speed", "period"), pre)
        dy = check_finite(f"{pre}.distance_y", r.get("distance_y", 0.0), "m")
        dz = check_finite(f"{pre}.distance_z", r.get("distance_z", 0.0), "m")
        if dy == 0.0 and dz == 0.0:
            raise ParameterError(f"{pre}.distance_y = 0.0: expected a non-zero distance on y or z (m)")
        moves.append(MoveSpec(
            _time(f"{pre}.start", require_key(r, "start", pre, "s"), duration), dy, dz,
            check_positive(f"{pre}.max_speed", require_key(r, "max_speed", pre, "m/s"), "m/s"),
            check_nonnegative(f"{pre}.period", r.get("period", 0.0), "s")))

    faults = []
    for n, r in enumerate(_list("sensor_faults", d.get("sensor_faults"))):
        pre = f"sensor_faults[{n}]"
        check_mapping(pre, r)
        check_unknown_keys(r, ("time", "channel", "mode"), pre)
        faults.append(SensorFaultEvent(
            _time(f"{pre}.time", require_key(r, "time", pre, "s"), duration),
            check_choice(f"{pre}.channel", require_key(r, "channel", pre), CHANNELS),
            check_choice(f"{pre}.mode", require_key(r, "mode", pre), FAULT_MODES)))

    expect = dict(check_mapping("expect", d.get("expect", {}) or {}))
    return Scenario(
        name=file_name, duration=duration,
        description=check_string("description", d.get("description", "")).strip(),
        source=check_string("source", d.get("source", "")), period=period, seed=seed,
        initial=initial, sim=sim, controller=controller, estimator=estimator,
        mode_requests=tuple(sorted(requests, key=lambda r: r.time)),
        disturbances=tuple(disturbances), moves=tuple(sorted(moves, key=lambda m: m.start)),
        sensor_faults=tuple(sorted(faults, key=lambda f: f.time)), expect=expect, path=path)


def scenario_dirs() -> list[Path]:
    """Directories searched for scenario files, in order.

    ``$MAGLEV_CONFIG_DIR/scenarios``, the installed
    ``share/{maglev_sim,maglev_model,maglev_bringup}/config/scenarios`` and the
    repository's ``config/scenarios``.
    """
    dirs = []
    env = os.environ.get(CONFIG_DIR_ENV, "")
    if env:
        dirs.append(Path(env) / "scenarios")
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:
        pass
    else:
        for pkg in ("maglev_sim", "maglev_model", "maglev_bringup"):
            try:
                dirs.append(Path(get_package_share_directory(pkg)) / "config" / "scenarios")
            except Exception:  # noqa: BLE001 - package not installed
                continue
    for parent in Path(__file__).resolve().parents:
        if (parent / "config" / "scenarios").is_dir() and (parent / "src").is_dir():
            dirs.append(parent / "config" / "scenarios")
            break
    return [d for d in dirs if d.is_dir()]


def list_scenarios() -> list[str]:
    """Names of the scenarios found (first directory wins for a name)."""
    names: dict[str, None] = {}
    for d in scenario_dirs():
        for f in sorted(d.glob("*.yaml")):
            names.setdefault(f.stem)
    return sorted(names)


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load and validate a scenario by name (see :func:`scenario_dirs`) or by path.

    Raises ``ParameterError`` naming the file for a missing file or a bad value.
    """
    text = str(name_or_path)
    path = Path(text)
    if not (path.suffix == ".yaml" or os.sep in text):
        for d in scenario_dirs():
            if (d / f"{text}.yaml").is_file():
                path = d / f"{text}.yaml"
                break
        else:
            raise ParameterError(
                f"scenario = {text!r}: expected one of {', '.join(list_scenarios()) or '(none found)'}")
    data = load_yaml(path, "scenario")
    try:
        return scenario_from_dict(data, name=path.stem, path=str(path))
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from exc
