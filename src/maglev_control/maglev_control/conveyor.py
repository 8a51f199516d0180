"""Conveyance moves: plan, run the 2-DOF servo on both axes, report (pure).

API (docs/architecture.md)::

    conv = Conveyor(params, config, dt)
    res = conv.request(distance_y, distance_z, max_speed, period, slider_position)
    conv.cancel()
    u = conv.update(dt, state9, slider_position)   # (uy, uz) while active, else None
    conv.progress                                   # Progress(...)

Behaviour
---------
- :meth:`Conveyor.request` validates (finite distances, not both zero,
  0 < max_speed <= ``speed_limit``, period 0 = the model's ``2 pi / w_n`` or
  inside [0.05, 5] s, target inside the travel limits given the current
  slider position) and plans a straight-line natural-period profile
  (:mod:`maglev_control.trajectory`).  It **refuses while a move is active**
  (moving, stopping or settling): there is no queueing; cancel or wait.
- :meth:`Conveyor.update` is called at every sample ``t_k`` with the state
  estimate (9 deviations) and the slider position; the first call after an
  accepted request is ``t = 0`` of the profile.  It returns the slider
  velocity commands of the two axis servos (:class:`~maglev_control.servo.AxisServo`,
  reference ``r = v(t_k)`` projected on y and z) during the move and the
  settle window (``settle_time`` after the planned end, servo with ``r = 0``);
  then ``None`` once: hand back to the levitation LQR.
- Residual swing: largest horizontal ball displacement relative to the
  magnet, about its mean (the deflected position when a constant force acts),
  over ``[swing_window_start, swing_window_end]`` after the planned end.
- :meth:`Conveyor.cancel` stops smoothly: the raw velocity step signal of the
  profile is cut at the cancel time, i.e. the deceleration becomes a
  natural-period pulse starting now (if it has not started yet), which
  leaves the ideal oscillator at rest; then the settle window runs and the
  move ends ``CANCELLED``.  Cancelling while settling ends the settle window
  at the next sample.
- :meth:`Conveyor.abort` (levitation ended, fault) and the automatic abort in
  :meth:`update` (non-finite input, ball swing beyond ``abort_swing``,
  slider outside the travel limits) hand back at once: ``ABORTED``.

Offline checks: :func:`compare_controllers` produces the four-controller
table of the source's disturbance experiment (Figs 5.17, 5.18) in the linear
model.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from collections.abc import Mapping
from enum import IntEnum
import math
from typing import Any

import numpy as np

from maglev_model.validation import (
    ParameterError,
    check_bool,
    check_choice,
    check_finite,
    check_mapping,
    check_nonnegative,
    check_positive,
    check_range,
    check_shape,
    check_unknown_keys,
    format_value,
)

from .servo import MODES, AxisServo, ServoDesign, ServoWeights, design_servo, simulate_axis
from .trajectory import PlanarMove, check_period, plan_move, plan_profile

__all__ = [
    "CancelResult",
    "Conveyor",
    "ConveyorConfig",
    "MoveResult",
    "MoveState",
    "Progress",
    "compare_controllers",
    "oscillation_decay_rate",
    "residual_swing",
]


class MoveState(IntEnum):
    """Same numbers as ``maglev_msgs/MoveProgress`` STATE_*."""

    RUNNING = 0
    DONE = 1
    CANCELLED = 2
    ABORTED = 3


@dataclass(frozen=True)
class ConveyorConfig:
    """Conveyor parameters (section ``conveyor`` of ``config/controller.yaml``).

    Defaults: ``speed_limit`` 0.5 m/s is the +-10 V analog command range at
    20 V per m/s, (2.2); the travel limits are an assumption (the source gives
    no stroke; they must allow its 250 mm moves from the home position) and
    must be set to the rig's; the settle/swing windows are the 0.5..2.5 s of the
    issue; the servo weights are the source's (Sec. 5.3).
    """

    speed_limit: float = 0.5  #: m/s, largest accepted max_speed
    travel_y_min: float = -0.30  #: m, slider position limits
    travel_y_max: float = 0.30
    travel_z_min: float = -0.30
    travel_z_max: float = 0.30
    settle_time: float = 2.5  #: s, servo kept after the planned end
    swing_window_start: float = 0.5  #: s after the planned end
    swing_window_end: float = 2.5  #: s after the planned end (<= settle_time)
    servo_mode: str = "2dof"  #: "2dof" | "optimal" | "integral" | "none"
    servo_q: tuple[float, float, float] = (50.0, 50.0, 200.0)  #: Q_f diagonal
    servo_r: float = 200.0  #: R_f
    servo_w: float = 1000.0  #: W
    ff_time_constant: float = 0.0  #: s, disturbance-force feed-forward filter; 0 = off
    abort_swing: float = 0.010  #: m, |y| or |z| beyond it aborts the move
    #: integrate the encoder-measured travel error (True) or the estimated
    #: slider velocity error (False, the source's w = int (r - ys') dt)
    integrate_encoder_travel: bool = True
    #: take the servo bracket's x_r0 as the rest state (moves start from rest)
    #: rather than the first, noisy estimate (see AxisServo)
    bracket_from_rest: bool = True

    def __post_init__(self) -> None:
        p = "conveyor."
        set_ = object.__setattr__
        set_(self, "speed_limit", check_positive(p + "speed_limit", self.speed_limit, "m/s"))
        for axis in ("y", "z"):
            lo = check_finite(f"{p}travel_{axis}_min", getattr(self, f"travel_{axis}_min"), "m")
            hi = check_finite(f"{p}travel_{axis}_max", getattr(self, f"travel_{axis}_max"), "m")
            if not lo < hi:
                raise ParameterError(
                    f"{p}travel_{axis}_max = {hi!r}: expected > {p}travel_{axis}_min = {lo!r} (m)"
                )
            set_(self, f"travel_{axis}_min", lo)
            set_(self, f"travel_{axis}_max", hi)
        settle = check_range(p + "settle_time", self.settle_time, 0.0, 60.0, "s")
        start = check_nonnegative(p + "swing_window_start", self.swing_window_start, "s")
        end = check_range(p + "swing_window_end", self.swing_window_end, start, settle, "s",
                          low_inclusive=False)
        set_(self, "settle_time", settle)
        set_(self, "swing_window_start", start)
        set_(self, "swing_window_end", end)
        set_(self, "servo_mode", check_choice(p + "servo_mode", self.servo_mode, MODES))
        q = check_shape(p + "servo_q", list(self.servo_q), (3,))
        if not np.all(q >= 0.0):
            raise ParameterError(f"{p}servo_q = {format_value(q)}: expected 3 finite values >= 0")
        set_(self, "servo_q", tuple(float(v) for v in q))
        set_(self, "servo_r", check_positive(p + "servo_r", self.servo_r))
        set_(self, "servo_w", check_nonnegative(p + "servo_w", self.servo_w))
        set_(self, "ff_time_constant",
             check_range(p + "ff_time_constant", self.ff_time_constant, 0.0, 60.0, "s"))
        set_(self, "abort_swing", check_positive(p + "abort_swing", self.abort_swing, "m"))
        set_(self, "integrate_encoder_travel",
             check_bool(p + "integrate_encoder_travel", self.integrate_encoder_travel))
        set_(self, "bracket_from_rest", check_bool(p + "bracket_from_rest", self.bracket_from_rest))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, prefix: str = "conveyor") -> "ConveyorConfig":
        """Build from a mapping of the keys above (unknown keys are errors)."""
        if d is None:
            return cls()
        check_mapping(prefix, d)
        names = [f.name for f in cls.__dataclass_fields__.values()]
        check_unknown_keys(d, names, prefix)
        kwargs = dict(d)
        if "servo_q" in kwargs:
            kwargs["servo_q"] = tuple(check_shape(f"{prefix}.servo_q", kwargs["servo_q"], (3,)))
        return cls(**kwargs)

    def as_dict(self) -> dict[str, Any]:
        return {name: (list(v) if isinstance(v, tuple) else v)
                for name, v in self.__dict__.items()}

    @property
    def weights(self) -> ServoWeights:
        return ServoWeights(self.servo_q, self.servo_r, self.servo_w)

    def travel(self, axis: int) -> tuple[float, float]:
        name = "yz"[axis]
        return getattr(self, f"travel_{name}_min"), getattr(self, f"travel_{name}_max")


@dataclass(frozen=True)
class MoveResult:
    """Answer to :meth:`Conveyor.request` (fields of ``maglev_msgs/Move`` response)."""

    accepted: bool
    reason: str = ""
    move_id: int = 0
    duration: float = 0.0
    max_speed: float = 0.0
    cruise_time: float = 0.0
    accel_time: float = 0.0


@dataclass(frozen=True)
class CancelResult:
    """Answer to :meth:`Conveyor.cancel` (``std_srvs/Trigger`` success, message)."""

    success: bool
    message: str


@dataclass(frozen=True)
class Progress:
    """Progress of the current / last move (``maglev_msgs/MoveProgress``)."""

    move_id: int = 0
    state: MoveState = MoveState.DONE
    fraction: float = 0.0
    position_error: tuple[float, float] = (0.0, 0.0)  #: m, reference minus slider [y, z]
    time_left: float = 0.0  #: s to the planned end
    message: str = "no move yet"
    residual_swing: tuple[float, float] = (0.0, 0.0)  #: m [y, z], over the window so far
    phase: str = "idle"  #: idle | moving | stopping | settling | done | cancelled | aborted
    active: bool = False  #: update() returns commands


class _Spread:
    """Running largest deviation from the mean, ``max |v - mean(v)|``, in O(1) per value:
    it is ``max(max - mean, mean - min)`` (the progress reports it every period)."""

    __slots__ = ("n", "total", "lo", "hi")

    def __init__(self) -> None:
        self.n, self.total, self.lo, self.hi = 0, 0.0, math.inf, -math.inf

    def add(self, v: float) -> None:
        self.n += 1
        self.total += v
        self.lo = min(self.lo, v)
        self.hi = max(self.hi, v)

    def about_mean(self) -> float:
        if not self.n:
            return 0.0
        mean = self.total / self.n
        return max(self.hi - mean, mean - self.lo)


def residual_swing(t, y, end: float, window: tuple[float, float] = (0.5, 2.5)) -> float:
    """Largest ``|y - mean(y)|`` over ``t in [end + window[0], end + window[1]]``."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    sel = (t >= end + window[0] - 1e-9) & (t <= end + window[1] + 1e-9)
    if not np.any(sel):
        return 0.0
    part = y[sel]
    return float(np.max(np.abs(part - part.mean())))


def oscillation_decay_rate(t, y, period: float) -> float:
    """Decay rate (1/s) of the oscillation in ``y`` about its slowly moving mean.

    A centred moving average over ``period`` is removed (an LTI high-pass, so a
    damped mode keeps its decay rate), then ``log`` of the half-cycle peaks of
    ``|y|`` is fitted by a straight line; returns minus its slope.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    dt = float(t[1] - t[0])
    n = max(1, int(round(period / dt)))
    if y.size < 3 * n:
        raise ParameterError(f"window = {y.size} samples: expected >= {3 * n} (3 periods)")
    kernel = np.ones(n) / n
    mean = np.convolve(y, kernel, mode="same")
    half = n // 2
    hp = (y - mean)[half:-half]
    th = t[half:-half]
    a = np.abs(hp)
    step = max(1, n // 2)
    peaks_t, peaks_a = [], []
    for i in range(0, a.size - step + 1, step):
        j = i + int(np.argmax(a[i:i + step]))
        peaks_t.append(th[j])
        peaks_a.append(a[j])
    peaks_a = np.maximum(np.asarray(peaks_a), np.finfo(float).tiny)
    slope = np.polyfit(np.asarray(peaks_t), np.log(peaks_a), 1)[0]
    return float(-slope)


class Conveyor:
    """One conveyance move at a time on both horizontal axes (see module doc)."""

    def __init__(self, params, config: ConveyorConfig | Mapping[str, Any] | None = None,
                 dt: float = 1e-3):
        if not isinstance(config, ConveyorConfig):
            config = ConveyorConfig.from_dict(config)
        self.config = config
        self.dt = check_positive("dt", dt, "s")
        self.params = params
        self.natural_period = float(params.plant.natural_period)
        w = config.weights
        self.designs: tuple[ServoDesign, ServoDesign] = (
            design_servo(params, self.dt, w, "y"),
            design_servo(params, self.dt, w, "z"),
        )
        self._move_id = 0
        self._plan: PlanarMove | None = None
        self._servos: list[AxisServo] = []
        self._k = 0
        self._start_pos = np.zeros(2)
        self._active = False
        self._cancelled = False
        self._stop_settle = False
        self._swing = [_Spread(), _Spread()]  # ball y, z over the swing window
        self._progress = Progress()
        self._reference: np.ndarray | None = None  # m [ys, zs], absolute, of the last update

    # ------------------------------------------------------------------ API
    @property
    def active(self) -> bool:
        """True while update() returns commands (moving, stopping, settling)."""
        return self._active

    @property
    def plan(self) -> PlanarMove | None:
        """The current / last plan (after a cancel: the stopping plan)."""
        return self._plan

    @property
    def progress(self) -> Progress:
        return self._progress

    @property
    def reference(self) -> np.ndarray | None:
        """The slider position reference ``[ys, zs]`` (m, encoder coordinates) of the last
        update: the start position plus the plan's travel ``p(t)``; after a move its last
        value, the target; ``None`` before the first move's first update."""
        return self._reference

    def request(self, distance_y, distance_z, max_speed, period, slider_position) -> MoveResult:
        """Validate and plan a move; refused (with the reason) while one is active."""
        if self._active:
            p = self._progress
            return MoveResult(False, (
                f"move {self._move_id} is {p.phase} ({p.time_left:.3f} s to its planned end, "
                f"settle window {self.config.settle_time:g} s): no queueing, cancel it or wait"
            ))
        try:
            pos = check_shape("slider_position", slider_position, (2,), "m")
            if period is None or (isinstance(period, (int, float)) and not isinstance(period, bool)
                                  and period == 0):
                ty = self.natural_period
            else:
                ty = check_period("period", period)
            plan = plan_move(distance_y, distance_z, max_speed, ty,
                             speed_limit=self.config.speed_limit)
            for axis, (name, d) in enumerate((("distance_y", distance_y),
                                              ("distance_z", distance_z))):
                lo, hi = self.config.travel(axis)
                d = float(d)
                target = float(pos[axis]) + d
                if not lo <= target <= hi:
                    raise ParameterError(
                        f"{name} = {d!r}: expected a target slider position inside the travel "
                        f"[{lo!r}, {hi!r}] m, got {target!r} m from the current "
                        f"{float(pos[axis])!r} m"
                    )
        except ParameterError as exc:
            return MoveResult(False, str(exc))
        self._move_id += 1
        self._plan = plan
        self._servos = [AxisServo(d, self.config.servo_mode, self.config.ff_time_constant,
                                  rest_reference=self.config.bracket_from_rest)
                        for d in self.designs]
        self._k = 0
        self._start_pos = pos.copy()
        self._active = True
        self._cancelled = False
        self._stop_settle = False
        self._swing = [_Spread(), _Spread()]
        pp = plan.params
        self._progress = Progress(
            move_id=self._move_id, state=MoveState.RUNNING, fraction=0.0,
            time_left=pp.duration, message="accepted", phase="moving", active=True,
        )
        return MoveResult(True, "", self._move_id, pp.duration, pp.max_speed, pp.cruise_time,
                          pp.accel_time)

    def cancel(self) -> CancelResult:
        """Smooth stop (natural-period deceleration from now), then settle; no-op if idle."""
        if not self._active:
            return CancelResult(False, "no move is active")
        t = self._k * self.dt
        self._cancelled = True
        plan = self._plan
        if t >= plan.end_time:
            self._stop_settle = True
            self._set_progress(t, phase="settling", message="cancelled while settling")
            return CancelResult(True, f"move {self._move_id} cancelled while settling")
        stopped = plan.stopped_at(t)
        if stopped.path is plan.path:
            msg = f"move {self._move_id} cancelled: already decelerating, stops at the planned end"
        else:
            self._plan = stopped
            msg = (f"move {self._move_id} cancelled: natural-period stop, at rest in "
                   f"{stopped.end_time - t:.3f} s")
        self._set_progress(t, phase="stopping", message=msg)
        return CancelResult(True, msg)

    def abort(self, reason: str) -> None:
        """Hand back at once (levitation ended, fault): state ABORTED."""
        if self._active:
            self._finish(MoveState.ABORTED, str(reason), self._k * self.dt)

    def update(self, dt, state9, slider_position, applied=None) -> tuple[float, float] | None:
        """Commands ``(uy, uz)`` (m/s) for this sample, or ``None`` when not active.

        ``state9`` is the estimate ``[x, x', y, y', z, z', i, ys', zs']`` at
        ``t_k``; ``slider_position`` the measured ``[ys, zs]`` (m); ``applied``
        (optional) the slider commands actually applied over ``[t_k, t_{k+1})``
        (default: the conveyor's previous output).
        """
        if not self._active:
            return None
        dt = check_positive("dt", dt, "s")
        if abs(dt - self.dt) > 1e-9 * self.dt:
            raise ParameterError(f"dt = {dt!r}: expected the design period {self.dt!r} (s)")
        t = self._k * self.dt
        x = np.asarray(state9, dtype=float).ravel()
        pos = np.asarray(slider_position, dtype=float).ravel()
        if x.shape != (9,) or pos.shape != (2,) or not (np.all(np.isfinite(x))
                                                         and np.all(np.isfinite(pos))):
            self._finish(MoveState.ABORTED, "non-finite or mis-shaped state / slider position", t)
            return None
        ap = None if applied is None else np.asarray(applied, dtype=float).ravel()
        plan = self._plan
        end = plan.end_time
        rel = t - end
        if self.config.swing_window_start - 1e-9 <= rel <= self.config.swing_window_end + 1e-9:
            self._swing[0].add(float(x[2]))
            self._swing[1].add(float(x[4]))
        if self._stop_settle or t >= end + self.config.settle_time - 1e-9 * self.dt:
            self._finish(MoveState.CANCELLED if self._cancelled else MoveState.DONE,
                         "cancelled" if self._cancelled else "done", t)
            return None
        swing = max(abs(x[2]), abs(x[4]))
        if swing > self.config.abort_swing:
            self._finish(MoveState.ABORTED, (
                f"ball swing = {swing!r} m: expected <= abort_swing {self.config.abort_swing!r} m"
            ), t)
            return None
        for axis, name in enumerate("yz"):
            lo, hi = self.config.travel(axis)
            if not lo <= pos[axis] <= hi:
                self._finish(MoveState.ABORTED, (
                    f"slider {name} = {float(pos[axis])!r} m: outside the travel [{lo!r}, {hi!r}] m"
                ), t)
                return None
        if self._k == 0:
            self._start_pos = pos.copy()
        r = plan.velocity(t)
        xr = (x[[2, 3, 7]], x[[4, 5, 8]])
        travel = plan.position(t)
        self._reference = self._start_pos + travel
        err = travel - (pos - self._start_pos)
        # the servo's integral is the travel error measured by the encoders
        # (see AxisServo.update), unless configured to integrate the estimate
        w = err if self.config.integrate_encoder_travel else (None, None)
        u = tuple(
            self._servos[i].update(float(r[i]), xr[i], None if ap is None else float(ap[i]),
                                   None if w[i] is None else float(w[i]))
            for i in range(2)
        )
        phase = "settling" if t >= end else ("stopping" if self._cancelled else "moving")
        self._set_progress(t, phase=phase, message=phase, error=err)
        self._k += 1
        return u

    # -------------------------------------------------------------- helpers
    def _swing_values(self) -> tuple[float, float]:
        return (self._swing[0].about_mean(), self._swing[1].about_mean())

    def _set_progress(self, t, *, phase, message, error=None):
        end = self._plan.end_time
        frac = 1.0 if end <= 0.0 else min(1.0, max(0.0, t / end))
        self._progress = replace(
            self._progress,
            state=MoveState.RUNNING,
            fraction=frac,
            position_error=self._progress.position_error if error is None
            else (float(error[0]), float(error[1])),
            time_left=max(0.0, end - t),
            message=message,
            residual_swing=self._swing_values(),
            phase=phase,
            active=True,
        )

    def _finish(self, state: MoveState, message: str, t: float) -> None:
        self._active = False
        end = self._plan.end_time if self._plan is not None else 0.0
        self._progress = replace(
            self._progress,
            state=state,
            fraction=1.0 if state == MoveState.DONE else self._progress.fraction,
            time_left=0.0 if state == MoveState.DONE else max(0.0, end - t),
            message=message,
            residual_swing=self._swing_values(),
            phase=state.name.lower(),
            active=False,
        )


# ---------------------------------------------------------------------------
# offline linear comparison (source Figs 5.17, 5.18)

#: Row labels of :func:`compare_controllers`.
CONTROLLER_LABELS = {
    "none": "no vibration control",
    "optimal": "optimal servo (W = 0)",
    "integral": "conventional integral servo (F1 = 0)",
    "2dof": "2-DOF integral optimal servo",
}


def compare_controllers(params, dt: float = 1e-3, *, distance: float = 0.25,
                        max_speed: float = 0.225, period: float | None = None,
                        force: float = 0.05, force_time: float = 2.5, start_time: float = 1.5,
                        window: tuple[float, float] = (0.5, 2.5),
                        modes: tuple[str, ...] = ("none", "optimal", "integral", "2dof"),
                        weights: ServoWeights = ServoWeights(),
                        ff_time_constant: float = 0.0) -> list[dict[str, Any]]:
    """One table of the disturbance experiment in the linear y-axis model.

    Conveyance of ``distance`` at ``max_speed`` starts at ``start_time``; a
    constant ball force ``force`` (N, in the conveyance direction) acts from
    ``force_time``; the run ends ``window[1]`` after the planned end.  Per
    controller (:data:`~maglev_control.servo.MODES`) a row with
    ``residual_swing`` (m, about the mean, over the window after the planned
    end), ``decay_rate`` (1/s, of that oscillation), ``creep_speed`` (m/s,
    mean slider speed over the last 0.5 s), ``final_position_error`` (m,
    target minus slider at the end), ``peak_swing`` (m, largest |y|).
    """
    ty = params.plant.natural_period if period is None else period
    design = design_servo(params, dt, weights, "y")
    profile = plan_profile(distance, max_speed, ty)
    end = start_time + profile.duration
    n = int(round((end + window[1]) / dt)) + 1
    t = np.arange(n) * dt
    r = profile.velocity(t - start_time)
    f = np.where(t >= force_time - 1e-9 * dt, force, 0.0)
    rows = []
    for mode in modes:
        out = simulate_axis(design, mode, r, force=f, ff_time_constant=ff_time_constant)
        sel = (t >= end + window[0] - 1e-9) & (t <= end + window[1] + 1e-9)
        last = t >= end + window[1] - 0.5 - 1e-9
        rows.append({
            "controller": mode,
            "label": CONTROLLER_LABELS.get(mode, mode),
            "residual_swing": residual_swing(t, out["y"], end, window),
            "decay_rate": oscillation_decay_rate(t[sel], out["y"][sel], ty),
            "creep_speed": float(np.mean(out["ys_dot"][last])),
            "final_position_error": float(distance - out["ys"][-1]),
            "peak_swing": float(np.max(np.abs(out["y"]))),
        })
    return rows
