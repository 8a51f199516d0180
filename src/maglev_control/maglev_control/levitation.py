"""Levitation and horizontal vibration control: LQG and LQI with the command delay (pure).

``ctl = LevitationController(params, config, dt)``;
``cmd = ctl.update(dt, estimate, measured_current)`` answers one state
estimate (sample k) with a :class:`Command` (absolute coil voltage, slider
velocity commands, enable) that the rig applies over ``[t_{k+1}, t_{k+2})``.

Control law (gains designed at start from the model and config, never copied)::

    c_k = u_r(k) - Kx (x_k|k - x_r(t_k)) - Ku (c_{k-1} - u_r(k-1)) [- Kw w_k]

- ``Kx, Ku``: discrete LQR with the one-sample delay (augmented state
  ``[x_k; c_{k-1}]``, Table 4.1 weights, :func:`maglev_control.design.design_discrete_lqr`);
  applied to the observer's filtered estimate it is the LQG of (4.10);
- ``gap_integral`` (the default): the same recursion on the *estimated gap*,
  ``w_{k+1} = w_k + dt (x_r - x_k|k)``, through lift-off, levitation and
  landing (:func:`maglev_control.lqi.design_discrete_lqi` with
  ``integrated = State.X``): the Hall sensors fix the estimated gap whatever
  m, k, R are, so the integral removes the offset a plant error leaves; its
  lift-off pre-charges to a lower level and blends the feed-forward in, and
  LIFTOFF ends only when :mod:`maglev_control.supervision` confirms it;
- ``lqi``: the constant-current variant (6.2)-(6.7),
  ``w_{k+1} = w_k + dt (i_r - i_k)`` on the *measured* current
  (:mod:`maglev_control.lqi`); integration only while levitating at the
  nominal point, stopped while an actuator limit is hit (anti-windup), ``|w|``
  clamped to ``lqi.integral_limit``;
- reference (lift-off, landing; :mod:`maglev_control.modes`): the LQR
  regulates the deviation from the reference state ``x_r = [x_ref, v_ref, 0,
  0, 0, 0, i_r - I_eq, 0, 0]`` and the equilibrium feed-forward ``u_r``
  of the non-linear model along the reference:
  ``i_r = (X + x_ref) sqrt(m (g - a_ref) / k)`` (from (2.21)) and
  ``e_r = R i_r + L(x_ref) di_r/dt - Q i_r v_ref / (X + x_ref)^2`` (2.22),
  evaluated at the middle of the period the command acts in. The gains are
  the nominal ones: at the support (1.5 mm) the linear model's k_x, k_i, k_v
  change by -17.2 % each (they scale as X/(X + x)), which the LQR's margins absorb (tested in
  the non-linear simulator);
- horizontal vibration control: the ``uy``, ``uz`` rows of the same LQR
  drive the slider (``vibration_control``); off: slider commands 0; while a
  conveyance move runs, the :class:`~maglev_control.conveyor.Conveyor`'s
  servo commands replace them;
- limits: coil voltage clamp, coil current limit, slider speed clamp; the
  delay state keeps the command actually sent (clamped).

Safety: a non-finite estimate cuts the coil (FAULT); ``fault.invalid_count``
consecutive invalid estimates start a controlled landing that ends in FAULT (an
innovation fault alone, which a hard disturbance also causes for a few 100 ms,
only after ``fault.innovation_time``). An estimate that says the rig is at its safe
output (``FAULT_SAFE_OUTPUT``: its command watchdog tripped, the coil is not
driven, the ball lies on the support) cuts the coil at once (FAULT, with the
reason): a ball on its support is never LEVITATE, and moves are refused.

Missed periods (the rule for persistent misses): a period whose sample got no
estimate here (a gap in the estimates' seqs: the sample was lost or skipped, the
host was late) is *held*: the rig keeps the last command over it (its command
latch), and the next estimate is answered as usual (the delay state is the
command the rig holds). Misses that persist start a controlled landing that ends
in FAULT: ``misses.fraction`` of the periods of the last ``misses.window`` s
without an estimate, or one gap longer than ``watchdog.periods``; a gap longer
than ``watchdog.cut_periods`` cuts the coil. The same limits apply while no
estimate arrives at all, by the age of the last one
(:meth:`LevitationController.watchdog`, called by the node's timer). The landing
is the ordinary one (a minimum-jerk reference to the support under the full law),
so it never aims at the pole face.
"""

from __future__ import annotations

import math
from collections import deque, namedtuple
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from maglev_model.compiled import kernel
from maglev_model.params import ModelParams
from maglev_model.signals import N_INPUTS, N_STATES, State
from maglev_model.validation import (
    ParameterError,
    check_bool,
    check_choice,
    check_int,
    check_nonnegative,
    check_positive,
    check_range,
)

from .design import ControllerWeights, design_discrete_lqr
from .lqi import design_discrete_lqi
from .modes import Mode, ModeConfig, ModeMachine, Reference, minimum_jerk
from .supervision import SupervisionConfig, Supervisor

try:  # the contract's Command (docs/architecture.md)
    from maglev_model.signals import Command
except ImportError:  # pragma: no cover - same fields until maglev_model has it
    Command = namedtuple("Command", "coil_voltage slider_velocity enable")

__all__ = ["Command", "ControllerStatusData", "Gains", "LAWS", "LevitationConfig",
           "LevitationController", "design_gains", "equilibrium_feedforward"]

#: levitation laws: LQR gains on the filtered estimate (LQG), with the current integral (LQI),
#: or with the integral of the estimated gap (gap_integral, the default: holds the levitation
#: point under plant error)
LAWS = ("lqg", "lqi", "gap_integral")
#: laws with an integral state ``w`` (LQI: current, A s; gap_integral: gap, m s)
_INTEGRAL_LAWS = ("lqi", "gap_integral")
#: maglev_msgs/StateEstimate FAULT_INNOVATION, FAULT_SAFE_OUTPUT
_FAULT_INNOVATION, _FAULT_SAFE_OUTPUT = 1, 6
#: scenario/servo vocabulary -> ConveyorConfig.servo_mode
SERVO_LAWS = {"two_dof": "2dof", "2dof": "2dof", "optimal": "optimal", "integral": "integral",
              "none": "none"}
_SERVO_NAMES = {"2dof": "two_dof", "optimal": "optimal", "integral": "integral", "none": "none"}


@dataclass(frozen=True)
class LevitationConfig:
    """Controller settings; every field is a parameter of ``config/controller.yaml``.

    Flat ROS names in :meth:`from_mapping`: ``lqr.q_diag``, ``lqr.r_diag``,
    ``loop_period``, ``levitation_law``, ``vibration_control``,
    ``lqi.q_integral``, ``lqi.integral_limit``, ``gap_integral.q_integral``,
    ``gap_integral.precharge_level``, ``gap_integral.blend_time``,
    ``supervision.*``, ``limits.coil_voltage``,
    ``limits.current``, ``limits.slider_speed``, ``feedforward``,
    ``fault.invalid_count``, ``watchdog.periods``, ``watchdog.cut_periods``,
    ``misses.window``, ``misses.fraction``,
    the :class:`~maglev_control.modes.ModeConfig` keys and ``conveyor.*``.
    """

    weights: ControllerWeights = field(default_factory=lambda: ControllerWeights(
        q_diag=(50.0,) * 7 + (200.0, 200.0), r_diag=(1.0, 200.0, 200.0)))
    levitation_law: str = "gap_integral"
    vibration_control: bool = True
    q_integral: float = 50.0  #: LQI weight of w, (6.7)
    integral_limit: float = 0.5  #: A s, |w| clamp (anti-windup)
    gap_q_integral: float = 1.0e8  #: gap_integral: weight of w = -int x dt, 1/(m s)^2
    gap_precharge_level: float = 0.7  #: gap_integral: fraction of the lift-off current in the pre-charge
    gap_blend_time: float = 0.3  #: s, gap_integral: feed-forward blend pre-charge -> equilibrium
    supervision: Any = None  #: SupervisionConfig, or None for its defaults
    coil_voltage_limits: tuple[float, float] = (-15.0, 15.0)  #: V, the amplifier's range
    current_limit: float = 2.0  #: A
    slider_speed_limit: float = 0.5  #: m/s
    feedforward: bool = True  #: equilibrium feed-forward along the gap reference
    precharge_gain: float = 20.0  #: V/A, current-loop gain of the lift-off pre-charge
    invalid_count: int = 5  #: consecutive invalid estimates (sensor fault) -> controlled landing
    innovation_time: float = 1.0  #: s of a sustained innovation fault (cause not isolated) -> landing
    watchdog_periods: int = 20  #: no estimate for this many periods -> controlled landing
    watchdog_cut_periods: int = 200  #: ... for this many -> coil off
    miss_window: float = 0.1  #: s, window of the persistent-miss rule (``misses.window``)
    miss_fraction: float = 0.5  #: periods of the window without an estimate -> landing (``misses.fraction``)
    #: the state feedback as one compiled (numba) call (:func:`maglev_model.compiled.feedback`);
    #: False: numpy, the same equation
    compiled: bool = True
    modes: ModeConfig = field(default_factory=ModeConfig)
    conveyor: Any = None  #: ConveyorConfig, or None for its defaults

    def __post_init__(self) -> None:
        check_choice("levitation_law", self.levitation_law, LAWS)
        object.__setattr__(self, "vibration_control", check_bool("vibration_control", self.vibration_control))
        check_nonnegative("lqi.q_integral", self.q_integral)
        check_positive("lqi.integral_limit", self.integral_limit, "A s")
        check_positive("gap_integral.q_integral", self.gap_q_integral, "1/(m s)^2")
        check_range("gap_integral.precharge_level", self.gap_precharge_level, 0.0, 0.99)
        check_positive("gap_integral.blend_time", self.gap_blend_time, "s")
        if self.supervision is None:
            object.__setattr__(self, "supervision", SupervisionConfig())
        lo, hi = (float(v) for v in self.coil_voltage_limits)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0.0 < hi):
            raise ParameterError(f"limits.coil_voltage = {[lo, hi]!r}: expected [min < 0 < max] (V)")
        object.__setattr__(self, "coil_voltage_limits", (lo, hi))
        check_positive("limits.current", self.current_limit, "A")
        check_positive("limits.slider_speed", self.slider_speed_limit, "m/s")
        check_int("fault.invalid_count", self.invalid_count, low=1)
        check_positive("fault.innovation_time", self.innovation_time, "s")
        check_int("watchdog.periods", self.watchdog_periods, low=1)
        check_int("watchdog.cut_periods", self.watchdog_cut_periods, low=self.watchdog_periods)
        check_range("misses.window", self.miss_window, self.loop_period, 60.0, "s")
        check_range("misses.fraction", self.miss_fraction, 0.0, 1.0, low_inclusive=False)
        object.__setattr__(self, "feedforward", check_bool("feedforward", self.feedforward))
        object.__setattr__(self, "compiled", check_bool("compiled", self.compiled))
        check_nonnegative("liftoff.precharge_gain", self.precharge_gain, "V/A")

    @property
    def loop_period(self) -> float:
        return self.weights.loop_period

    @classmethod
    def from_mapping(cls, flat: Mapping[str, Any] | None) -> "LevitationConfig":
        """Build from flat parameter names (``config/controller.yaml``); other keys are ignored.

        Scenario vocabulary: ``servo_law`` (two_dof, optimal, integral, none) and
        ``servo_W`` map to ``conveyor.servo_mode`` / ``conveyor.servo_w``.
        """
        from .conveyor import ConveyorConfig

        f = dict(flat or {})
        base = cls()
        w = base.weights
        weights = ControllerWeights(
            q_diag=tuple(f.get("lqr.q_diag", w.q_diag)), r_diag=tuple(f.get("lqr.r_diag", w.r_diag)),
            loop_period=float(f.get("loop_period", w.loop_period)),
            plant_file=str(f.get("plant_file", "") or ""))
        kw: dict[str, Any] = {"weights": weights}
        simple = {"levitation_law": ("levitation_law", str), "vibration_control": ("vibration_control", bool),
                  "lqi.q_integral": ("q_integral", float), "lqi.integral_limit": ("integral_limit", float),
                  "gap_integral.q_integral": ("gap_q_integral", float),
                  "gap_integral.precharge_level": ("gap_precharge_level", float),
                  "gap_integral.blend_time": ("gap_blend_time", float),
                  "limits.current": ("current_limit", float),
                  "limits.slider_speed": ("slider_speed_limit", float),
                  "feedforward": ("feedforward", bool), "liftoff.precharge_gain": ("precharge_gain", float), "fault.invalid_count": ("invalid_count", int),
                  "fault.innovation_time": ("innovation_time", float),
                  "watchdog.periods": ("watchdog_periods", int),
                  "watchdog.cut_periods": ("watchdog_cut_periods", int),
                  "misses.window": ("miss_window", float), "misses.fraction": ("miss_fraction", float),
                  "compiled": ("compiled", bool)}
        for key, (attr, typ) in simple.items():
            if key in f:
                v = f[key]
                kw[attr] = v if typ in (bool, str) else typ(v)
        if "limits.coil_voltage" in f:
            kw["coil_voltage_limits"] = tuple(float(v) for v in f["limits.coil_voltage"])
        kw["modes"] = ModeConfig.from_mapping(f)
        kw["supervision"] = SupervisionConfig.from_mapping(f)
        conv = {k[len("conveyor."):]: v for k, v in f.items() if k.startswith("conveyor.")}
        if "servo_law" in f:
            law = str(f["servo_law"])
            if law not in SERVO_LAWS:
                raise ParameterError(f"servo_law = {law!r}: expected one of {list(SERVO_LAWS)}")
            conv["servo_mode"] = SERVO_LAWS[law]
        if "servo_W" in f:
            conv["servo_w"] = float(f["servo_W"])
        if "servo_q" in conv:
            conv["servo_q"] = tuple(conv["servo_q"])
        kw["conveyor"] = ConveyorConfig.from_dict(conv, "conveyor")
        return cls(**kw)


@dataclass(frozen=True)
class Gains:
    """The gains in use (designed at start)."""

    dt: float
    lqg_Kx: np.ndarray  #: (3, 9)
    lqg_Ku: np.ndarray  #: (3, 3)
    lqi_Kx: np.ndarray
    lqi_Kw: np.ndarray  #: (3,)
    lqi_Ku: np.ndarray
    lqg_poles_s: np.ndarray
    lqi_poles_s: np.ndarray
    gap_Kx: np.ndarray  #: (3, 9), gap_integral
    gap_Kw: np.ndarray  #: (3,)
    gap_Ku: np.ndarray
    gap_poles_s: np.ndarray


def design_gains(params: ModelParams, config: LevitationConfig, dt: float) -> Gains:
    """LQG (discrete LQR with delay), LQI and gap-integral gains at ``dt`` from the model and ``config``."""
    d = design_discrete_lqr(params, config.weights, dt, delay=1)
    q = design_discrete_lqi(params, config.weights, config.q_integral, dt)
    gi = design_discrete_lqi(params, config.weights, config.gap_q_integral, dt, integrated=State.X)
    for name, poles in (("lqg", d.poles), ("lqi", q.poles), ("gap_integral", gi.poles)):
        if not np.all(np.abs(poles) < 1.0):
            raise ParameterError(f"{name} design at dt = {dt!r} s: closed loop not stable (max |z| = "
                                 f"{float(np.max(np.abs(poles)))!r}); check lqr.q_diag, lqr.r_diag")
    return Gains(dt=dt, lqg_Kx=d.Kx, lqg_Ku=d.Ku, lqi_Kx=q.Kx, lqi_Kw=q.Kw, lqi_Ku=q.Ku,
                 lqg_poles_s=d.poles_s, lqi_poles_s=q.poles_s, gap_Kx=gi.Kx, gap_Kw=gi.Kw, gap_Ku=gi.Ku,
                 gap_poles_s=gi.poles_s)


def equilibrium_feedforward(params: ModelParams, ref: Reference) -> tuple[float, float]:
    """``(i_r, e_r)``: current and voltage that hold the ball on the reference (2.21), (2.22)."""
    p = params.plant
    gap = p.X + ref.x
    root = math.sqrt(max(p.m * (p.g - ref.a), 0.0) / p.k)
    i_r = gap * root
    di = ref.v * root  # the jerk term (d/dt of the root) is negligible for these ramps
    e_r = p.R * i_r + p.inductance(ref.x) * di - p.Q * i_r * ref.v / gap ** 2
    return i_r, e_r


@dataclass
class ControllerStatusData:
    """What ``maglev_msgs/ControllerStatus`` carries (the node copies it)."""

    seq: int = 0
    mode: int = 0
    mode_name: str = "idle"
    levitation_law: str = "gap_integral"
    servo_law: str = "two_dof"
    move_active: bool = False
    move_id: int = 0
    tracking_error: tuple = (0.0, 0.0)
    slider_reference: tuple = (0.0, 0.0)
    gap_reference: float = 0.0
    voltage_saturated: bool = False
    current_limited: bool = False
    integrator_clamped: bool = False
    faults: list = field(default_factory=list)
    late_estimates: int = 0  #: periods whose sample got no estimate here (missed: held)


class LevitationController:
    """The controller core (module docstring). Not thread-safe: one caller at a time."""

    def __init__(self, params: ModelParams, config: LevitationConfig | Mapping[str, Any] | None = None,
                 dt: float = 1.0e-3) -> None:
        if config is None:
            config = LevitationConfig()
        elif isinstance(config, Mapping):
            config = LevitationConfig.from_mapping(config)
        self.params = params
        self.config = config
        self.dt = check_positive("dt", dt, "s")
        self.gains = design_gains(params, config, self.dt)
        self.modes = ModeMachine(config.modes)
        from .conveyor import Conveyor

        self.conveyor = Conveyor(params, config.conveyor, self.dt)
        p = params.plant
        self.I_eq, self.E1 = p.I_eq, p.E1
        self.law = config.levitation_law
        self.vibration_control = config.vibration_control
        self._pending_law: str | None = None
        self._xr = np.zeros(N_STATES)
        self._ur = np.zeros(N_INPUTS)
        self._c = np.zeros(N_INPUTS)
        # the compiled law's gains, contiguous; LQG's integral gain is zero
        g = self.gains
        self._kernel_gains = {
            "lqg": tuple(np.ascontiguousarray(a, dtype=float) for a in (g.lqg_Kx, g.lqg_Ku, np.zeros(N_INPUTS))),
            "lqi": tuple(np.ascontiguousarray(a, dtype=float) for a in (g.lqi_Kx, g.lqi_Ku, g.lqi_Kw)),
            "gap_integral": tuple(np.ascontiguousarray(a, dtype=float) for a in (g.gap_Kx, g.gap_Ku, g.gap_Kw))}
        # gap integral clamp: at most the current limit as its steady share of the coil current
        # (DC of c = -Kx_i di - Ku c - Kw w with di = c / R, the ball held still)
        self._gap_w_limit = config.current_limit * (
            p.R * (1.0 + float(g.gap_Ku[0, 0])) + float(g.gap_Kx[0, State.I])) / abs(float(g.gap_Kw[0]))
        self._bump_decay = math.exp(-3.0 * self.dt / config.gap_blend_time)
        self.supervisor = Supervisor(config.supervision, config.modes.support_x, p.X1)
        self._i_liftoff = equilibrium_feedforward(params, Reference(config.modes.support_x))[0]
        self._miss_periods = max(1, int(round(config.miss_window / self.dt)))
        self._miss_limit = max(1, int(math.ceil(config.miss_fraction * self._miss_periods)))
        self.compiled = config.compiled
        self.reset()

    @property
    def compiled(self) -> bool:
        """Whether the state feedback runs as one compiled call (settable; numpy without numba)."""
        return self._kernel is not None

    @compiled.setter
    def compiled(self, value: bool) -> None:
        on = check_bool("compiled", value)
        finite, feedback = (kernel("all_finite"), kernel("feedback")) if on else (None, None)
        if feedback is not None:   # compiled (or loaded from numba's cache) now, not in a period
            x = np.zeros(N_STATES)
            finite(x)
            feedback(*self._kernel_gains["lqg"], 0.0, x, x.copy(), np.zeros(N_INPUTS), np.zeros(N_INPUTS),
                     np.zeros(N_INPUTS))
        self._finite, self._kernel = finite, feedback

    # -- state ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the loop memory (delay state, integral); the mode is left as it is."""
        self._d_prev = np.zeros(N_INPUTS)  # c_{k-1} - u_r(k-1), deviation of the last command sent
        self._c_prev = np.zeros(N_INPUTS)  # c_{k-1} deviation from (E1, 0, 0)
        self.w = 0.0
        self._from_precharge = False
        self._bump = 0.0  # V, gap_integral: the pre-charge -> law command step still taken out
        self.seq = 0
        self.t = 0.0
        self.last_estimate_t: float | None = None
        self.last_slider_position = np.zeros(2)
        self.invalid_run = 0
        if hasattr(self, "supervisor"):
            self.supervisor.reset()
        self.voltage_saturated = False
        self.current_limited = False
        self.integrator_clamped = False
        self.late_estimates = 0
        self._last_seq: int | None = None   # seq of the last estimate (None: none since the reset)
        self._misses: deque = deque()       # (seq, missed periods before it) within the window
        self._miss_total = 0

    @property
    def mode(self) -> int:
        return int(self.modes.mode)

    @property
    def mode_name(self) -> str:
        return self.modes.name

    def start_levitating(self) -> None:
        """Start in LEVITATE (the ball is at the equilibrium, e.g. a simulator started levitating)."""
        self.modes.mode = Mode.LEVITATE
        self.modes._off_since = None
        self.reset()

    # -- requests (services) ---------------------------------------------------------------
    def request(self, name: str, law: str = "") -> tuple[bool, str]:
        """Mode request ``levitate``, ``land``, ``estop`` or ``reset`` (``controller/set_mode``).

        ``law`` (optional, ``lqg``/``lqi``) changes the levitation law with it
        (bumpless while levitating). Returns ``(accepted, reason)``.
        """
        if law:
            if law not in LAWS:
                return False, f"levitation_law = {law!r}: expected one of {list(LAWS)} or ''"
        was = self.modes.mode
        ok, reason = self.modes.request(str(name), None)
        if ok and law:
            self.set_law(law)
        if ok and was != self.modes.mode and self.modes.mode in (Mode.LIFTOFF,):
            self.reset()
        if self.modes.mode != Mode.LEVITATE and self.conveyor.active:
            self.conveyor.abort(f"mode = {self.modes.name}: levitation ended")
        return ok, reason

    def set_law(self, law: str) -> tuple[bool, str]:
        """Switch between ``lqg`` and ``lqi`` (takes effect at the next update, bumpless)."""
        if law not in LAWS:
            return False, f"levitation_law = {law!r}: expected one of {list(LAWS)}"
        if law != self.law:
            self._pending_law = law
        return True, ""

    def set_vibration_control(self, on: bool) -> None:
        self.vibration_control = bool(on)

    def move(self, distance_y: float, distance_z: float, max_speed: float, period: float,
             slider_position: Sequence[float]):
        """Conveyance move (``controller/move``); refused unless levitating and no move runs."""
        from .conveyor import MoveResult

        if self.modes.mode != Mode.LEVITATE:
            return MoveResult(False, f"mode = {self.modes.name}: expected levitate for a move")
        return self.conveyor.request(distance_y, distance_z, max_speed, period, slider_position)

    def cancel_move(self):
        """Smooth stop of the present move (``controller/cancel_move``)."""
        return self.conveyor.cancel()

    @property
    def move_progress(self):
        return self.conveyor.progress

    # -- the loop ----------------------------------------------------------------------------
    def update(self, dt: float, estimate: Any, measured_current: float) -> Command:
        """Answer the estimate of sample k (``estimate.state``, ``.valid``, ``.t``, ...)."""
        if abs(dt - self.dt) > 1e-6 * self.dt:
            raise ParameterError(f"dt = {dt!r}: expected the design period {self.dt!r} s")
        t = float(getattr(estimate, "t", self.t + dt))
        self.t = t
        self.seq = seq = int(getattr(estimate, "seq", self.seq + 1))
        missed = self._count_misses(seq)
        self.last_estimate_t = t
        self.last_slider_position = np.array(getattr(estimate, "slider_position", (0.0, 0.0)), dtype=float)
        x = np.asarray(estimate.state, dtype=float)
        i_meas = float(measured_current)
        modes = self.modes
        finite = x.shape == (N_STATES,) and math.isfinite(i_meas) and (
            self._finite(x) if self._kernel is not None else bool(np.isfinite(x).all()))
        precharge = modes.mode == Mode.LIFTOFF and modes.present.precharge is not None
        law_next = self._pending_law or self.law
        modes.confirm_required = law_next == "gap_integral"
        modes.precharge_level = (self.config.gap_precharge_level if law_next == "gap_integral"
                                 else modes.config.precharge_level)
        safe_output = int(getattr(estimate, "fault", 0)) == _FAULT_SAFE_OUTPUT
        if safe_output and (modes.coil_on and not precharge or modes.mode == Mode.FAULT):
            # (in FAULT already, e.g. cut by the watchdog while the host stalled: the reason only)
            detail = str(getattr(estimate, "fault_detail", "") or "rig at its safe output")
            modes.cut(f"estimator: {detail}: the ball lies on the support, not levitating: coil cut "
                      "(re-enable the rig: driver/reenable or sim/reenable; then reset)", t)
        if modes.coil_on and not precharge:
            if not finite:
                modes.cut("estimate not finite: coil cut", t)
            elif not bool(getattr(estimate, "valid", True)):
                self.invalid_run += 1
                # an innovation excess alone (FAULT_INNOVATION = 1) also follows a hard
                # disturbance: tolerated for innovation_time; a sensor fault is not
                innovation = int(getattr(estimate, "fault", 0)) == _FAULT_INNOVATION
                needed = (int(math.ceil(self.config.innovation_time / dt)) if innovation
                          else self.config.invalid_count)
                if self.invalid_run >= needed:
                    detail = str(getattr(estimate, "fault_detail", "") or "estimate invalid")
                    modes.fault(f"estimator: {detail}", t)
            else:
                self.invalid_run = 0
            if modes.coil_on and (missed or self._miss_total):
                self._persistent_misses(t, seq, missed)
            if finite and modes.coil_on:
                self._supervise(t, x, i_meas)
        ref = modes.reference(t)
        if precharge and ref.precharge is None and not (finite and bool(getattr(estimate, "valid", True))):
            detail = str(getattr(estimate, "fault_detail", "") or "estimate invalid")
            modes.abort_liftoff(f"lift-off aborted after the pre-charge: {detail}", t)
        if self.conveyor.active and modes.mode != Mode.LEVITATE:
            self.conveyor.abort(f"mode = {modes.name}: levitation ended")
        if not modes.coil_on:
            self._d_prev[:] = 0.0
            self._c_prev[:] = -np.array([self.E1, 0.0, 0.0])
            self.w = 0.0
            self.voltage_saturated = self.current_limited = self.integrator_clamped = False
            return Command(0.0, (0.0, 0.0), False)
        if ref.precharge is not None:
            return self._precharge(dt, ref, i_meas)
        g = self.gains
        # reference state now, feed-forward for the period the command acts in
        xr, ur = self._xr, self._ur
        xr[:] = 0.0
        ur[:] = 0.0
        if self.config.feedforward and modes.mode != Mode.LEVITATE:  # at the nominal point x_r = u_r = 0
            i_now, _ = equilibrium_feedforward(self.params, ref)
            ahead = modes_reference_at(modes, t + 1.5 * dt, ref)
            _, e_next = equilibrium_feedforward(self.params, ahead)
            if self.law == "gap_integral" and modes.mode == Mode.LIFTOFF:
                i_now *= self._liftoff_blend(t)
                e_next *= self._liftoff_blend(t + 1.5 * dt)
            xr[State.X], xr[State.X_DOT], xr[State.I] = ref.x, ref.v, i_now - self.I_eq
            ur[0] = e_next - self.E1
        i_ref = self.I_eq + xr[State.I]
        law = self.law
        if self._pending_law is not None:
            law = self._switch_law(self._pending_law, x - xr)
        Kx, Ku, kw = self._kernel_gains[law]
        if self._kernel is not None:     # the same, compiled, in one call
            c = self._c
            self._kernel(Kx, Ku, kw, self.w if law in _INTEGRAL_LAWS else 0.0, x, xr, ur, self._d_prev, c)
        elif law in _INTEGRAL_LAWS:
            c = ur - Kx @ (x - xr) - Ku @ self._d_prev - kw * self.w
        else:
            c = ur - Kx @ (x - xr) - Ku @ self._d_prev
        if law == "gap_integral" and modes.mode == Mode.LIFTOFF:
            # bumpless from the pre-charge: the step of the coil command is taken out and fades
            # over the blend (the estimate of a ball resting on the support carries a velocity
            # bias that would otherwise drive the full voltage into the coil at once)
            if self._from_precharge:
                self._bump = float(c[0]) - self._c_prev[0]
            c[0] -= self._bump
            self._bump *= self._bump_decay
        self._from_precharge = False
        e_abs = self.E1 + float(c[0])
        # limits
        lo, hi = self.config.coil_voltage_limits
        sat = False
        if e_abs > hi:
            e_abs, sat = hi, True
        elif e_abs < lo:
            e_abs, sat = lo, True
        ilim = self.config.current_limit
        climited = False
        if abs(i_meas) >= ilim:
            cap = self.params.plant.R * ilim
            if i_meas > 0 and e_abs > cap:
                e_abs, climited = cap, True
            elif i_meas < 0 and e_abs < -cap:
                e_abs, climited = -cap, True
        if self.vibration_control:
            uy, uz = float(c[1]), float(c[2])
        else:
            uy = uz = 0.0
        if self.conveyor.active and modes.mode == Mode.LEVITATE:
            u = self.conveyor.update(dt, x, self.last_slider_position, self._c_prev[1:])
            if u is not None:
                uy, uz = float(u[0]), float(u[1])
        vmax = self.config.slider_speed_limit
        uy = min(max(uy, -vmax), vmax)
        uz = min(max(uz, -vmax), vmax)
        # integral: LQI on the measured current, only at the nominal point; gap_integral on the
        # estimated gap along the reference (lift-off, levitation, landing); anti-windup
        clamped = False
        if law == "lqi" and modes.mode == Mode.LEVITATE:
            err, lim = i_ref - i_meas, self.config.integral_limit
        elif law == "gap_integral":
            err, lim = xr[State.X] - float(x[State.X]), self._gap_w_limit
        else:
            err = lim = None
        if err is not None:
            if not _integration_blocked(err, e_abs, sat, climited, hi, lo, float(kw[0])):
                self.w += dt * err
            if abs(self.w) > lim:
                self.w = math.copysign(lim, self.w)
                clamped = True
        self.voltage_saturated, self.current_limited, self.integrator_clamped = sat, climited, clamped
        # delay state: what was actually sent
        self._c_prev[0] = e_abs - self.E1
        self._c_prev[1] = uy
        self._c_prev[2] = uz
        self._d_prev[:] = self._c_prev - ur
        return Command(e_abs, (uy, uz), True)

    def _precharge(self, dt: float, ref: Reference, i_meas: float) -> Command:
        """Lift-off pre-charge: current loop only, ``e = R i_r + L di_r/dt + k_c (i_r - i)``."""
        p = self.params.plant
        i_lo, _ = equilibrium_feedforward(self.params, Reference(ref.x))
        i_r = ref.precharge * i_lo
        ahead = modes_reference_at(self.modes, self.t + dt, ref)
        di = ((ahead.precharge if ahead.precharge is not None else ref.precharge) - ref.precharge) * i_lo / dt
        e_abs = p.R * i_r + p.inductance(ref.x) * di + self.config.precharge_gain * (i_r - i_meas)
        lo, hi = self.config.coil_voltage_limits
        e_abs = min(max(e_abs, lo), hi)
        self.voltage_saturated = e_abs in (lo, hi)
        self._c_prev[:] = (e_abs - self.E1, 0.0, 0.0)
        _, e_r = equilibrium_feedforward(self.params, Reference(ref.x))
        self._d_prev[:] = self._c_prev - (e_r - self.E1, 0.0, 0.0)
        self.w = 0.0
        self._from_precharge = True
        return Command(e_abs, (0.0, 0.0), True)

    def _switch_law(self, law: str, dx: np.ndarray) -> str:
        """Bumpless switch to a law with an integral: start it where the coil command does not jump."""
        Kx0, Ku0, kw0 = self._kernel_gains[self.law]
        Kx, Ku, kw = self._kernel_gains[law]
        if law in _INTEGRAL_LAWS and self.modes.coil_on and abs(kw[0]) > 0:
            w_old = self.w if self.law in _INTEGRAL_LAWS else 0.0
            c_old = -(Kx0 @ dx + Ku0 @ self._d_prev)[0] - kw0[0] * w_old
            c_new0 = -(Kx @ dx + Ku @ self._d_prev)[0]
            w = (c_new0 - c_old) / kw[0]
            lim = self.config.integral_limit if law == "lqi" else self._gap_w_limit
            self.w = max(-lim, min(lim, w))
        elif law in _INTEGRAL_LAWS or not self.modes.coil_on:
            self.w = 0.0
        self.law = law
        self._pending_law = None
        return law

    def _liftoff_blend(self, t: float) -> float:
        """gap_integral lift-off: fraction of the equilibrium feed-forward at ``t`` (s).

        Rises along a minimum-jerk blend from the pre-charge level to 1 over
        ``gap_integral.blend_time`` s after the pre-charge, so that the current
        does not step from the pre-charge to the lift-off current (a ball lighter
        than the model's leaves the support on the way, under the full law).
        """
        end = self.modes.liftoff_ramp_end()
        if end is None:
            return 1.0
        start = end - self.modes.config.liftoff_duration
        level = self.config.gap_precharge_level
        s, _, _ = minimum_jerk((t - start) / self.config.gap_blend_time)
        return level + (1.0 - level) * s

    def _count_misses(self, seq: int) -> int:
        """Periods missed before the estimate of sample ``seq`` (its seq gap to the last one),
        kept for the window of the persistent-miss rule; returns them."""
        last, self._last_seq = self._last_seq, seq
        missed = 0 if last is None or seq <= last else seq - last - 1
        q = self._misses
        if missed:
            self.late_estimates += missed
            q.append((seq, missed))
            self._miss_total += missed
        while q and q[0][0] <= seq - self._miss_periods:
            self._miss_total -= q.popleft()[1]
        return missed

    def _persistent_misses(self, t: float, seq: int, missed: int) -> None:
        """The rule for persistent misses (module docstring): a long gap or too many missed
        periods in the window land the ball (FAULT at the end); a gap beyond
        ``watchdog.cut_periods`` cuts the coil. Isolated misses are held (nothing here)."""
        c, modes = self.config, self.modes
        gap = f"seq {seq - missed}..{seq - 1}" if missed > 1 else f"seq {seq - 1}"
        if missed > c.watchdog_cut_periods:
            modes.cut(f"no state_estimate for {missed} periods ({gap}, > watchdog.cut_periods "
                      f"{c.watchdog_cut_periods}): coil cut", t)
        elif missed > c.watchdog_periods:
            self._fault_once("no state_estimate for", f"no state_estimate for {missed} periods ({gap}, > "
                             f"watchdog.periods {c.watchdog_periods}): the rig held the last command; "
                             "controlled landing", t)
        elif self._miss_total >= self._miss_limit:
            self._fault_once("persistent misses", f"persistent misses: {self._miss_total} of the last {self._miss_periods} periods "
                        f"without a state_estimate (>= misses.fraction {c.miss_fraction:g} of "
                        f"misses.window {c.miss_window:g} s; each held the last command): controlled landing",
                        t)
        if self.conveyor.active and modes.mode != Mode.LEVITATE:
            self.conveyor.abort(f"mode = {modes.name}: levitation ended (missed estimates)")

    def _fault_once(self, kind: str, reason: str, t: float | None) -> None:
        """:meth:`ModeMachine.fault` unless a fault of this ``kind`` (its reason's start) is
        already reported: a rule that keeps holding while the ball lands adds no more reasons."""
        if not any(f.startswith(kind) for f in self.modes.faults):
            self.modes.fault(reason, t)

    def _supervise(self, t: float, x: np.ndarray, i_meas: float) -> None:
        """Failed lift-off, ball on the support, ball at the pole face (:mod:`.supervision`)."""
        modes = self.modes
        verdict = self.supervisor.update(
            t, float(x[State.X]), float(modes.present.x), levitating=modes.mode == Mode.LEVITATE,
            ramp_end=modes.liftoff_ramp_end(), awaiting=modes.confirm_required, current=i_meas,
            liftoff_current=self._i_liftoff)
        if verdict is None:
            return
        if verdict.kind == "confirm":
            modes.confirm_liftoff()
        elif verdict.kind == "pole":
            modes.cut(verdict.reason, t)
        else:
            modes.fault(verdict.reason, t)

    # -- watchdog (node timer) -------------------------------------------------------------
    def watchdog(self, age: float) -> Command | None:
        """Check the age (s, on the node clock) of the last estimate; the node's timer calls it.

        Older than ``watchdog.periods`` periods: controlled landing (ends in FAULT);
        older than ``watchdog.cut_periods``: coil off, returns the safe
        :class:`Command` for the node to send (else ``None``).
        """
        if not self.modes.coil_on or self.last_estimate_t is None:
            return None
        c = self.config
        if age > c.watchdog_cut_periods * self.dt:
            self.modes.cut(f"no state_estimate for {age:.3f} s: coil cut", self.t + age)
            if self.conveyor.active:
                self.conveyor.abort("levitation ended: no state estimate")
            return Command(0.0, (0.0, 0.0), False)
        if age > c.watchdog_periods * self.dt:
            self._fault_once("no state_estimate for",
                             f"no state_estimate for {age:.3f} s (> {c.watchdog_periods} periods)", None)
        return None

    # -- status ------------------------------------------------------------------------------
    def diagnostics(self) -> tuple[str, str, dict]:
        """``(level, message, values)`` for ``/diagnostics``: level ``ok``, ``warn`` or ``error``.

        ``error`` in FAULT (the message is the first fault's reason: a failed lift-off,
        a ball resting on the support or at the pole face, a sensor fault ...), ``warn``
        while a fault lands the ball or in ESTOP, ``ok`` otherwise.
        """
        modes = self.modes
        faults = list(modes.faults)
        if modes.mode == Mode.FAULT:
            level = "error"
        elif faults or modes.mode == Mode.ESTOP:
            level = "warn"
        else:
            level = "ok"
        message = faults[0] if faults else f"mode = {modes.name}, law = {self.law}"
        values = {"mode": modes.name, "levitation_law": self.law, "faults": "; ".join(faults) or "none",
                  "gap_reference_m": f"{modes.present.x:.6g}", "integral": f"{self.w:.6g}",
                  "liftoff_awaiting_confirmation": str(modes.mode == Mode.LIFTOFF and modes.confirm_required
                                                       and modes.liftoff_ramp_end() is not None
                                                       and self.t >= modes.liftoff_ramp_end()).lower()}
        return level, message, values

    def status(self) -> ControllerStatusData:
        prog = self.conveyor.progress
        active = bool(self.conveyor.active)
        err = tuple(float(v) for v in getattr(prog, "position_error", (0.0, 0.0)))
        # the move's reference; with none yet, where the slider is (the error is then 0)
        ref = self.conveyor.reference
        ref = tuple(float(v) for v in (self.last_slider_position if ref is None else ref))
        return ControllerStatusData(
            seq=self.seq, mode=self.mode, mode_name=self.mode_name, levitation_law=self.law,
            servo_law=_SERVO_NAMES.get(self.conveyor.config.servo_mode, self.conveyor.config.servo_mode),
            move_active=active, move_id=int(getattr(prog, "move_id", 0)), tracking_error=err,
            slider_reference=ref, gap_reference=float(self.modes.present.x),
            voltage_saturated=self.voltage_saturated, current_limited=self.current_limited,
            integrator_clamped=self.integrator_clamped, faults=list(self.modes.faults),
            late_estimates=self.late_estimates)


def modes_reference_at(modes: ModeMachine, t: float, now: Reference) -> Reference:
    """The reference at ``t`` (a little ahead, for the feed-forward) without advancing the machine."""
    if modes.mode not in (Mode.LIFTOFF, Mode.LANDING):
        return now
    return modes.peek(t)


def _integration_blocked(err: float, e_abs: float, saturated: bool, current_limited: bool,
                         hi: float, lo: float, kw: float) -> bool:
    """Anti-windup: would integrating ``err`` push a limited coil command further into its limit?

    The integral enters the command as ``-Kw w``, so ``dw = err dt`` moves it by ``-Kw err dt``.
    """
    move = -kw * err
    if saturated and ((move > 0 and e_abs >= hi - 1e-9) or (move < 0 and e_abs <= lo + 1e-9)):
        return True
    return current_limited and move * e_abs > 0  # more voltage in the direction of the limit
