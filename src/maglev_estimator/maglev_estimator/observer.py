"""Discrete Kalman filter of the levitation rig (pure core, no rclpy).

The observer (4.2)-(4.5) of the source, discretised at the loop period and
run in *filter* form: at sample k

    prior      x_k|k-1 = Ad x_k-1|k-1 + Bd u_k-1      (u_k-1: the input applied over
                                                       [t_k-1, t_k), reported in sample k-1)
    innovation nu_k    = y_k - C x_k|k-1               (y: deviations h - H1n, i - I_eq, ...)
    posterior  x_k|k   = x_k|k-1 + M nu_k              (published)

``M = P C' (C P C' + R)^-1`` is the *filter* gain of the steady-state filter
DARE (``maglev_model.synthesis.kalman_discrete``; ``control.dlqe`` would return
the predictor gain ``L = Ad M`` instead, which is not what is applied here).
Everything is precomputed; one update is a handful of small mat-vec products
on preallocated arrays (~20 us in CPython).

Variants (:class:`ObserverConfig`):

- ``weights``: the source's Q_k, R_k (Table 4.1, ``config/estimator.yaml``
  ``kalman``), or the ``accurate`` profile (``kalman_accurate``) that models the
  ball as a mass driven by small force noise instead of a position random walk;
- ``augmented``: adds four Hall-bias states (random walks) and a coil-voltage
  disturbance state ``w`` (random walk, entering like e: the resistance drift
  seen as ``w = -dR i``), so a slow Hall drift is estimated instead of read as
  a displacement; observability in ``docs/estimator.md``;
- ``steady_state = False``: time-varying gain (covariance propagated per sample);
- ``output_model = "nonlinear"``: innovations against the non-linear Hall model
  (3.16) evaluated at the prior (``maglev_model.hall.hall_nonlinear``), with the
  same precomputed gain (first-order EKF with a frozen gain);
- ``isolate_faulty_sensor``: after a raw-sensor fault the filter drops that
  channel (gain of the reduced output set, precomputed) and goes on.

Missed samples: when the seq jumps (samples lost, skipped by a late host, or
superseded by a newer one), the prior spans the whole gap: the missed samples were
answered by no one, so the rig held the last command over them, which is the
input sample k reports (``x_k-1 = Ad^(g-1) (Ad x + Bd u_prev) + sum_j Ad^j Bd u_k``
for g missed periods, at most :data:`GAP_MAX`, from precomputed powers: the same
work whatever the gap).

A sample that carries ``FLAG_LINK_LOSS`` (the rig's command watchdog has put the
coil at its safe output) makes the estimate invalid with ``FAULT_SAFE_OUTPUT``
for as long as the flag stays: the coil is not driven, the ball lies on the
support, and the controller must not take the estimate for a levitating ball.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from maglev_model.compiled import kernel
from maglev_model.hall import hall_nonlinear, hall_steady_voltages
from maglev_model.linear import discretize_matrices, linear_model
from maglev_model.params import ModelParams, flatten_parameters
from maglev_model.signals import N_INPUTS, N_OUTPUTS, N_STATES, Output, State
from maglev_model.synthesis import DiscreteKalman, kalman_continuous, kalman_discrete
from maglev_model.validation import check_bool

from .design import process_noise_covariance

from .health import (FAULT_INNOVATION, FAULT_NONE, FAULT_SAFE_OUTPUT, FLAG_LINK_LOSS, NisConfig,
                     NisMonitor, SensorConfig, SensorDiagnostics)
from .support import SupportCalibration, SupportConfig

__all__ = [
    "Estimate",
    "Observer",
    "ObserverConfig",
    "FilterDesign",
    "SampleLike",
    "WEIGHT_PROFILES",
    "augmented_matrices",
    "ltr_config",
    "design_filter",
    "ltr_observer",
    "SOURCE_Q",
    "SOURCE_R",
    "ACCURATE_Q",
    "ACCURATE_R",
]

#: Table 4.1 / (4.24) process-noise intensity on xp (q_x = 1e-3, q_v = 1, q_i = 100).
SOURCE_Q = (1.0e-3, 1.0, 1.0e-3, 1.0, 1.0e-3, 1.0, 100.0, 100.0, 100.0)
#: (4.23) measurement-noise covariance, 7 outputs.
SOURCE_R = (5.0e-6,) * 7
#: Accuracy profile: no position random walk (1e-9 m^2/s keeps the DARE regular),
#: force noise q_v = 3e-4 (m/s)^2/s vertical, 1e-3 horizontal, q_i = 10 (the current is
#: still mostly measured: peak sensitivity unchanged at 1.19), slider q_s = 1e-4.
ACCURATE_Q = (1.0e-9, 3.0e-4, 1.0e-9, 1.0e-3, 1.0e-9, 1.0e-3, 10.0, 1.0e-4, 1.0e-4)
ACCURATE_R = SOURCE_R

#: Longest gap of missed samples (periods) the prior spans exactly (a longer one: this
#: many; the controller lands the ball long before, docs/control.md)
GAP_MAX = 64

#: Indices of the outputs watched by SensorDiagnostics (current, h1..h4).
_RAW_OUTPUTS = (Output.I, Output.H1, Output.H2, Output.H3, Output.H4)


class SampleLike(Protocol):
    """What :meth:`Observer.update` reads from a sample (maglev_sim.rig.Sample,
    or the node's conversion of maglev_msgs/RawSample)."""

    seq: int
    t: float
    current: float
    hall: Sequence[float]
    slider_position: Sequence[float]
    slider_velocity: Sequence[float]
    coil_voltage: float
    slider_command: Sequence[float]
    enabled: bool
    flags: int


# ----------------------------------------------------------------------------
# configuration


def _vector(name: str, value: Any, n: int, positive: bool = False) -> tuple[float, ...]:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: expected {n} numbers") from None
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} = {value!r}: expected {n} finite numbers")
    if np.any(arr < 0) or (positive and np.any(arr <= 0)):
        raise ValueError(f"{name} = {value!r}: expected {'> 0' if positive else '>= 0'} elements")
    return tuple(float(v) for v in arr)


HALL_STEADY_SOURCES = ("plant", "model", "table_3_3", "table_6_2", "table_6_3")


@dataclass(frozen=True)
class ObserverConfig:
    """Observer design choices; ``config/estimator.yaml`` mirrors every field.

    ``q_diag`` is a continuous power spectral density on xp (unit^2/s),
    discretised with Van Loan (``q_discretisation = "van_loan"``) or as
    ``Q dt`` (``"euler"``); ``r_diag`` is the per-sample measurement covariance
    (the source measured it as the sample covariance of the readings).
    """

    q_diag: tuple[float, ...] = SOURCE_Q  #: Q_k, 9 values (unit^2/s)
    r_diag: tuple[float, ...] = SOURCE_R  #: R_k, 7 values (unit^2)
    profile: str = "source"  #: name shown in diagnostics ("source", "accurate", ...)
    q_discretisation: str = "van_loan"
    hall_model: str = "nonlinear_linearised"  #: C_p Hall rows (maglev_model.hall.hall_rows)
    hall_steady: str = "plant"  #: H1n source: "plant" = hall.H1 of the plant file
    output_model: str = "linear"  #: "linear" (C_p) or "nonlinear" ((3.16) at the prior)
    steady_state: bool = True  #: False: time-varying gain
    augmented: bool = False  #: Hall-bias and coil-voltage disturbance states
    q_bias: float = 1.0e-8  #: Hall-bias random walk intensity (V^2/s)
    q_voltage: float = 1.0e-3  #: coil-voltage disturbance random walk intensity (V^2/s)
    isolate_faulty_sensor: bool = True
    #: the steady-state linear filter's per-sample products as one compiled (numba) call
    #: (:func:`maglev_model.compiled.kalman_step`); False: numpy, the same equations
    compiled: bool = True
    initial_std: tuple[float, ...] = (1e-3, 1e-2, 1e-3, 1e-2, 1e-3, 1e-2, 0.1, 1e-2, 1e-2)
    initial_bias_std: float = 0.02  #: V, time-varying filter only
    initial_voltage_std: float = 0.5  #: V, time-varying filter only
    nis: NisConfig = field(default_factory=NisConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    #: Hall gains fitted at the support before each lift-off (:mod:`maglev_estimator.support`)
    support: SupportConfig = field(default_factory=SupportConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "q_diag", _vector("kalman.q_diag", self.q_diag, N_STATES))
        object.__setattr__(self, "r_diag", _vector("kalman.r_diag", self.r_diag, N_OUTPUTS, positive=True))
        object.__setattr__(self, "initial_std", _vector("initial_std", self.initial_std, N_STATES, positive=True))
        object.__setattr__(self, "compiled", check_bool("compiled", self.compiled))
        choices = {"q_discretisation": ("van_loan", "euler"),
                   "hall_model": ("nonlinear_linearised", "per_sensor"),
                   "hall_steady": HALL_STEADY_SOURCES,
                   "output_model": ("linear", "nonlinear")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} = {getattr(self, name)!r}: expected one of {list(allowed)}")
        for name in ("q_bias", "q_voltage", "initial_bias_std", "initial_voltage_std"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"augmented.{name} = {value!r}: expected a finite number > 0")

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any]) -> "ObserverConfig":
        """Build from the ROS parameters of ``config/estimator.yaml``.

        ``d`` is flat (``{"kalman.q_diag": ...}``, as ROS and
        ``maglev_model.params.load_ros_parameters`` give it) or nested (the
        YAML's ``ros__parameters`` mapping). ``weights_profile`` picks the
        weight section: ``source`` -> ``kalman.*``, ``accurate`` ->
        ``kalman_accurate.*``. Keys the core does not use are ignored.
        """
        f = flatten_parameters(d)
        profile = f.get("weights_profile", "source")
        if profile not in WEIGHT_PROFILES:
            raise ValueError(f"weights_profile = {profile!r}: expected one of {list(WEIGHT_PROFILES)}")
        section, q_default, r_default = WEIGHT_PROFILES[profile]
        kw: dict[str, Any] = {
            "q_diag": f.get(f"{section}.q_diag", q_default),
            "r_diag": f.get(f"{section}.r_diag", r_default),
            "q_discretisation": f.get("kalman.q_discretisation", "van_loan"),
            "profile": profile,
        }
        for name in ("hall_model", "hall_steady", "output_model", "steady_state", "isolate_faulty_sensor",
                     "compiled"):
            if name in f:
                kw[name] = f[name]
        if "augmented.enabled" in f:
            kw["augmented"] = bool(f["augmented.enabled"])
        for name in ("q_bias", "q_voltage"):
            if f"augmented.{name}" in f:
                kw[name] = float(f[f"augmented.{name}"])
        kw["nis"] = NisConfig(**{n: f[f"nis.{n}"] for n in NisConfig.__dataclass_fields__ if f"nis.{n}" in f})
        sen = {n: f[f"sensors.{n}"] for n in SensorConfig.__dataclass_fields__ if f"sensors.{n}" in f}
        kw["sensors"] = SensorConfig(**sen)
        kw["support"] = SupportConfig(**{n: f[f"support_calibration.{n}"] for n in SupportConfig.__dataclass_fields__
                                         if f"support_calibration.{n}" in f})
        return cls(**kw)


#: weights_profile -> (parameter section, default Q_k, default R_k)
WEIGHT_PROFILES = {
    "source": ("kalman", SOURCE_Q, SOURCE_R),
    "accurate": ("kalman_accurate", ACCURATE_Q, ACCURATE_R),
}


# ----------------------------------------------------------------------------
# design (pure functions)


@dataclass(frozen=True)
class FilterDesign:
    """Matrices of one observer variant at period ``dt``.

    State ``xa = [xp (9), b (4, Hall biases V), w (1, coil-voltage disturbance V)]``
    for the augmented variant, ``xp`` otherwise.
    """

    A: np.ndarray  #: continuous (n, n)
    B: np.ndarray  #: continuous (n, 3)
    C: np.ndarray  #: (7, n)
    Ad: np.ndarray
    Bd: np.ndarray
    Qc: np.ndarray  #: continuous intensity (n, n)
    Qd: np.ndarray
    Rd: np.ndarray
    kalman: DiscreteKalman  #: steady-state filter (M filter gain, L = Ad M predictor gain)
    dt: float
    augmented: bool

    @property
    def M(self) -> np.ndarray:
        return self.kalman.M

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def sigma_post(self) -> np.ndarray:
        """The filter's own predicted 1-sigma error of every state after the update."""
        return self.kalman.sigma_post

    def continuous_poles(self) -> np.ndarray:
        """Poles of the continuous observer (4.2)-(4.5) with the same Q_k, R_k (Table 4.1)."""
        return kalman_continuous(self.A, self.C, self.Qc, self.Rd)[2]


def augmented_matrices(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Augment (A_p, B_p, C_p) with Hall biases b (4) and a coil-voltage disturbance w (1).

    ``b' = 0``, ``w' = 0`` (random walks through the process noise);
    ``xp' = A xp + B u + B[:, e] w``; ``h_n = C_h xp + b_n``.
    """
    n = A.shape[0]
    Aa = np.zeros((n + 5, n + 5))
    Aa[:n, :n] = A
    Aa[:n, n + 4] = B[:, 0]
    Ba = np.zeros((n + 5, B.shape[1]))
    Ba[:n] = B
    Ca = np.zeros((C.shape[0], n + 5))
    Ca[:, :n] = C
    for j in range(4):
        Ca[Output.H1 + j, n + j] = 1.0
    return Aa, Ba, Ca


def design_filter(params: ModelParams, config: ObserverConfig, dt: float,
                    outputs: Sequence[int] | None = None) -> FilterDesign:
    """Discrete steady-state filter for ``config`` at period ``dt`` (s).

    ``outputs``: subset of the 7 outputs used (default all), for the
    reduced-sensor gains after a fault.
    """
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r}: expected a period > 0 s")
    lm = linear_model(params, config.hall_model)
    A, B, C = np.array(lm.A), np.array(lm.B), np.array(lm.C)
    Qc = np.diag(config.q_diag)
    if config.augmented:
        A, B, C = augmented_matrices(A, B, C)
        Qc = np.diag(list(config.q_diag) + [config.q_bias] * 4 + [config.q_voltage])
    Rd = np.diag(config.r_diag)
    if outputs is not None:
        idx = list(outputs)
        C = C[idx]
        Rd = Rd[np.ix_(idx, idx)]
    Ad, Bd = discretize_matrices(A, B, dt)
    Qd = process_noise_covariance(A, Qc, dt, config.q_discretisation)
    kf = kalman_discrete(Ad, C, Qd, Rd)
    return FilterDesign(A=A, B=B, C=C, Ad=Ad, Bd=Bd, Qc=Qc, Qd=Qd, Rd=Rd, kalman=kf,
                          dt=float(dt), augmented=config.augmented)


def ltr_config(q_i: float, q_x: float, q_v: float, base: ObserverConfig | None = None) -> ObserverConfig:
    """The source's LTR family (4.24)-(4.25): Q_k = diag(q_x, q_v, 1e-3, 1, 1e-3, 1, q_i, 100, 100).

    The horizontal and slider entries are those of Table 4.1 (``base`` = the
    source profile by default); only the vertical weights vary.
    """
    base = base or ObserverConfig()
    q = list(base.q_diag)
    q[State.X], q[State.X_DOT], q[State.I] = float(q_x), float(q_v), float(q_i)
    return replace(base, q_diag=tuple(q), profile=f"ltr(q_i={q_i:g}, q_x={q_x:g}, q_v={q_v:g})")


def ltr_observer(q_i: float, q_x: float, q_v: float, params: ModelParams, dt: float,
                 base: ObserverConfig | None = None) -> FilterDesign:
    """Observer of the LTR study (Figs 4.3-4.7): raise q_i, lower q_x (q_v matters little).

    Returns the :class:`FilterDesign` (filter gain ``M``, ``Ad``, ``Bd``,
    ``C``) that ``maglev_control`` closes with its LQR to compute the loop
    margins against the LQR's own.
    """
    return design_filter(params, ltr_config(q_i, q_x, q_v, base), dt)


# ----------------------------------------------------------------------------
# the filter


@dataclass
class Estimate:
    """Observer output answering one sample (mirrors maglev_msgs/StateEstimate)."""

    seq: int
    t: float
    state: np.ndarray  #: (9,) x_k|k, deviations [x, x_dot, y, y_dot, z, z_dot, i, ys_dot, zs_dot]
    state_std: np.ndarray  #: (9,) 1-sigma from the filter covariance
    current: float  #: absolute measured coil current (A)
    slider_position: np.ndarray  #: (2,) passed through (m)
    hall_bias: np.ndarray  #: (4,) estimated Hall offsets (V), zeros if not augmented
    resistance_drift: float  #: estimated coil resistance change (ohm), 0 if not augmented
    nis: float
    nis_threshold: float
    valid: bool
    fault: int
    fault_detail: str


class Observer:
    """Discrete Kalman filter on deviations, with health monitoring.

    ``Observer(params, config, dt)``; ``update(dt, sample) -> Estimate``.
    The returned :class:`Estimate` owns fresh arrays (safe to keep).
    """

    def __init__(self, params: ModelParams, config: ObserverConfig | None = None, dt: float = 1e-3) -> None:
        self.params = params
        self.config = config = config or ObserverConfig()
        self.dt = float(dt)
        self.design = design_filter(params, config, self.dt)
        d = self.design
        self.n = d.n
        plant = params.plant
        self.I_eq = plant.I_eq
        self.E1 = plant.E1
        self.R = plant.R
        self.tau_coil = plant.L1 / plant.R
        if config.hall_steady == "plant":
            self.H1 = np.array(params.hall.H1, dtype=float)
        else:
            self.H1 = hall_steady_voltages(params, config.hall_steady)
        # non-linear output model: (3.16) deviation from its own operating point
        self._h_model0 = hall_nonlinear(0.0, 0.0, 0.0, self.I_eq, params)
        if config.support.enabled and config.hall_model != "nonlinear_linearised":
            raise ValueError(f"support_calibration.enabled = True with hall_model = {config.hall_model!r}: "
                             "expected hall_model 'nonlinear_linearised' (the fit is of the model (3.16))")
        self.support = SupportCalibration(params, config.support, self.H1) if config.support.enabled else None
        # Designs per output subset: all, and each raw sensor dropped. Reduced designs
        # are plain (9 states): the augmented filter's drift states are not all
        # observable without the dropped channel, so after a confirmed fault they are
        # frozen at their last estimate and applied as known offsets. ``_gated``: the
        # gain for a single sample without a *suspect* channel, on the full state.
        self._designs = {tuple(range(N_OUTPUTS)): d}
        self._gated = {}
        if config.isolate_faulty_sensor:
            plain = replace(config, augmented=False)
            for drop in _RAW_OUTPUTS:
                keep = tuple(j for j in range(N_OUTPUTS) if j != drop)
                reduced = self._designs[keep] = design_filter(params, plain, self.dt, keep)
                gain, S = reduced.kalman.M, reduced.kalman.S
                if config.augmented:
                    try:
                        g = design_filter(params, config, self.dt, keep).kalman
                        gain, S = g.M, g.S
                    except np.linalg.LinAlgError:  # without the current: hold the drift states
                        gain = np.vstack([gain, np.zeros((self.n - N_STATES, len(keep)))])
                self._gated[drop] = (np.array(keep), gain, np.linalg.inv(S))
        self._bias_frozen = np.zeros(4)
        self._w_frozen = 0.0
        self.nis_monitor = NisMonitor(config.nis, N_OUTPUTS, self.dt)
        self.sensors = SensorDiagnostics(config.sensors, params.scales, self.dt)
        # preallocated work arrays
        self._x = np.zeros(self.n)
        self._xp = np.zeros(self.n)
        self._u = np.zeros(N_INPUTS)
        self._y = np.zeros(N_OUTPUTS)
        self._yh = self._y[1:5]
        self._use_outputs(tuple(range(N_OUTPUTS)))
        self.compiled = config.compiled
        self.reset()

    @property
    def compiled(self) -> bool:
        """Whether the steady-state linear filter runs as one compiled call (settable)."""
        return self._kernel is not None

    @compiled.setter
    def compiled(self, value: bool) -> None:
        # (without numba, or for the time-varying or non-linear filter: the numpy path)
        usable = check_bool("compiled", value) and self.config.steady_state and self.config.output_model == "linear"
        step = kernel("kalman_step") if usable else None
        if step is not None:   # compiled (or loaded from numba's cache) now, not in the first sample
            n, p = self._kernel_args[0].shape[0], self._kernel_args[2].shape[0]
            step(*self._kernel_args, np.zeros(n), np.zeros(n), np.zeros(N_INPUTS), True, np.zeros(p),
                 np.zeros(p))
        self._kernel = step

    # -- configuration of the active output set -----------------------------------
    def _use_outputs(self, outputs: tuple[int, ...]) -> None:
        d = self._designs[outputs]
        self.outputs = outputs
        self._idx = np.array(outputs, dtype=int)
        self._full = len(outputs) == N_OUTPUTS
        self._nx = d.n
        if d.n < self.n:  # leaving the augmented filter: freeze its drift estimates
            self._bias_frozen[:] = self._x[N_STATES:N_STATES + 4]
            self._w_frozen = float(self._x[N_STATES + 4])
            self.P = self.P[:d.n, :d.n].copy()
        self.Ad = d.Ad
        self.Bd = d.Bd
        self.C = d.C
        self.M = d.kalman.M
        self.S_inv = np.linalg.inv(d.kalman.S)
        # Ad^m and sum_{j<m} Ad^j Bd, m < GAP_MAX: the prior over a gap of missed samples
        pw, gs = [np.eye(d.n)], [np.zeros_like(d.Bd)]
        for _ in range(1, GAP_MAX):
            gs.append(gs[-1] + pw[-1] @ d.Bd)
            pw.append(pw[-1] @ d.Ad)
        self._gap_pow, self._gap_sum = np.array(pw), np.array(gs)
        # the compiled step's operands, contiguous (one numba specialisation, no copies)
        self._kernel_args = tuple(np.ascontiguousarray(a, dtype=float)
                                  for a in (self.Ad, self.Bd, self.C, self.M, self.S_inv))
        self.Qd = d.Qd
        self.Rd = d.Rd
        self._std_post = d.kalman.sigma_post.copy()
        self._nu = np.zeros(len(outputs))
        self.nis_monitor.set_dof(len(outputs))

    def reset(self, state: Sequence[float] | None = None) -> None:
        """Restart: estimate ``state`` (9 deviations, default 0), biases 0, health cleared."""
        self._x[:] = 0.0
        if self.support is not None:
            self.support.reset()
        if state is not None:
            self._x[:N_STATES] = np.asarray(state, dtype=float)
        self._u[:] = 0.0
        self._have_u = False
        self._last_seq: int | None = None
        self._i_expected = 0.0
        if self.outputs != tuple(range(N_OUTPUTS)):
            self._use_outputs(tuple(range(N_OUTPUTS)))
        std = list(self.config.initial_std)
        if self.design.augmented:
            std += [self.config.initial_bias_std] * 4 + [self.config.initial_voltage_std]
        self.P = np.diag(np.square(std))
        self.nis_monitor.reset()
        self.sensors.reset()
        self.fault = FAULT_NONE
        self.fault_detail = ""

    @property
    def state(self) -> np.ndarray:
        """Current posterior (n,), a view."""
        return self._x

    @property
    def predicted_std(self) -> np.ndarray:
        """The steady-state filter's own 1-sigma error of xp (9,) with all sensors."""
        return self.design.sigma_post[:N_STATES].copy()

    # -- one sample ---------------------------------------------------------------
    def update(self, dt: float, sample: SampleLike) -> Estimate:
        """Predict with the input applied over the previous period, correct with
        this sample, remember this sample's applied input."""
        if abs(dt - self.dt) > 1e-6 * self.dt + 1e-12:
            raise ValueError(f"dt = {dt!r}: expected the design period {self.dt} s (rebuild the Observer)")
        hall = sample.hall
        current = float(sample.current)
        # sensor health first: it decides which outputs are used
        t = float(sample.t)
        self._i_expected += (max(float(sample.coil_voltage), 0.0) / self.R - self._i_expected) * (
            1.0 - math.exp(-self.dt / self.tau_coil)) if sample.enabled else -self._i_expected
        faults = self.sensors.update(current, hall, self._i_expected, bool(sample.enabled), t)
        if faults and self.fault == FAULT_NONE:
            f = faults[0]
            self.fault, self.fault_detail = f.code, f.detail
        if faults and self.config.isolate_faulty_sensor and self._full:
            drop = _RAW_OUTPUTS[faults[0].channel]
            self._use_outputs(tuple(j for j in range(N_OUTPUTS) if j != drop))
        nx = self._nx
        x, xp, u, y = self._x[:nx], self._xp[:nx], self._u, self._y
        seq, last = int(sample.seq), self._last_seq
        self._last_seq = seq
        if last is not None and seq > last + 1 and self._have_u:
            self._span_gap(min(seq - last - 1, GAP_MAX), sample)
        # measurement deviations
        y[Output.I] = current - self.I_eq
        support = self.support
        if support is not None:
            support.add(t, current, hall, enabled=bool(sample.enabled))
            support.deviations(current, hall, self._yh)   # a view of y[1:5]
        else:
            H1 = self.H1
            y[1] = hall[0] - H1[0]
            y[2] = hall[1] - H1[1]
            y[3] = hall[2] - H1[2]
            y[4] = hall[3] - H1[3]
        if nx < self.n:
            y[1:5] -= self._bias_frozen
        sv = sample.slider_velocity
        y[Output.YS_DOT] = sv[0]
        y[Output.ZS_DOT] = sv[1]
        # a reading implausible in this sample (at a range limit, ~0) is left out
        # of this update while its fault is confirmed (steady-state filter only)
        gate = None
        if self.sensors.suspect >= 0 and self._full and self.config.steady_state and (
                self.config.isolate_faulty_sensor):
            drop = _RAW_OUTPUTS[self.sensors.suspect]
            gate = self._gated[drop]
        if gate is None and self._kernel is not None:   # the same, compiled, in one call
            Ad, Bd, C, M, S_inv = self._kernel_args
            nis = self._kernel(Ad, Bd, C, M, S_inv, x, xp, u, self._have_u,
                               y if self._full else y[self._idx], self._nu)
        else:
            nis = self._correct(x, xp, u, y, gate)
        # remember the input applied over [t_k, t_k+1) for the next prediction
        u[0] = float(sample.coil_voltage) - self.E1
        if nx < self.n:
            u[0] += self._w_frozen
        sc = sample.slider_command
        u[1] = sc[0]
        u[2] = sc[1]
        self._have_u = True
        # health
        # a gated sample's NIS has one measurement fewer: its own chi-square threshold
        tripped = self.nis_monitor.update(nis, None if gate is None else len(gate[0]))
        if tripped and self.fault == FAULT_NONE:
            self.fault = FAULT_INNOVATION
            self.fault_detail = (f"NIS above {self.nis_monitor.threshold:.1f} in >= {self.nis_monitor.count}"
                                 f" of {self.nis_monitor.window} samples at t = {t:.3f} s")
        elif not tripped and self.fault == FAULT_INNOVATION:
            self.fault, self.fault_detail = FAULT_NONE, ""
        # the rig at its safe output: said whatever the innovation says (a coil that is not
        # driven makes the innovation trip too, later); gone with the flag (re-enabled)
        if int(sample.flags) & FLAG_LINK_LOSS:
            if self.fault in (FAULT_NONE, FAULT_INNOVATION):
                self.fault = FAULT_SAFE_OUTPUT
                self.fault_detail = (f"rig at its safe output from seq {int(sample.seq)} (FLAG_LINK_LOSS: "
                                     "its command watchdog tripped): the coil is not driven")
        elif self.fault == FAULT_SAFE_OUTPUT:
            self.fault, self.fault_detail = FAULT_NONE, ""
        return self._estimate(sample, nis, tripped)

    def _span_gap(self, gap: int, sample: SampleLike) -> None:
        """``gap`` samples missed before ``sample``: advance the posterior to ``t_k-1`` (the
        prior of this update then ends the span), the held input being what ``sample``
        reports applied (no one answered the missed ones: the rig held its command)."""
        nx = self._nx
        x, u = self._x[:nx], self._u
        first = self.Ad @ x + self.Bd @ u               # over the last period seen, its input
        u[0] = float(sample.coil_voltage) - self.E1     # the held input, from then on
        if nx < self.n:
            u[0] += self._w_frozen
        u[1], u[2] = sample.slider_command[0], sample.slider_command[1]
        m = gap - 1
        x[:] = self._gap_pow[m] @ first + self._gap_sum[m] @ u

    def _correct(self, x: np.ndarray, xp: np.ndarray, u: np.ndarray, y: np.ndarray, gate) -> float:
        """Prior, innovation, gain and posterior with numpy (every variant); returns the NIS."""
        # prior: x_k|k-1 = Ad x + Bd u_{k-1}
        np.dot(self.Ad, x, out=xp)
        if self._have_u:
            xp += self.Bd @ u
        # innovation
        nx = self._nx
        if self.config.output_model == "nonlinear":
            yhat = self._output_nonlinear(xp)
        else:
            yhat = (self.C if gate is None else self.design.C) @ xp
        if not self._full:
            yhat = yhat[self._idx] if self.config.output_model == "nonlinear" else yhat
            nu = np.subtract(y[self._idx], yhat, out=self._nu)
        else:
            nu = np.subtract(y, yhat, out=self._nu)
        if gate is not None:
            keep, M, S_inv = gate
            nu = nu[keep]
            nis = float(nu @ S_inv @ nu)
        elif self.config.steady_state:
            M = self.M
            nis = float(nu @ self.S_inv @ nu)
        else:
            P = self.Ad @ self.P @ self.Ad.T + self.Qd
            S = self.C @ P @ self.C.T + self.Rd
            M = np.linalg.solve(S, self.C @ P).T
            IMC = np.eye(nx) - M @ self.C
            self.P = IMC @ P @ IMC.T + M @ self.Rd @ M.T
            nis = float(nu @ np.linalg.solve(S, nu))
        np.dot(M, nu, out=x)
        x += xp
        return nis

    def _output_nonlinear(self, xp: np.ndarray) -> np.ndarray:
        """Outputs predicted by (3.16) at the prior (deviations), 7 values."""
        full_C = self.design.C
        yhat = (full_C @ xp) if self._full else (full_C[:, :N_STATES] @ xp[:N_STATES])
        h = hall_nonlinear(xp[State.X], xp[State.Y], xp[State.Z], self.I_eq + xp[State.I], self.params)
        yhat[1:5] = h - self._h_model0
        if self.design.augmented and self._full:
            yhat[1:5] += xp[N_STATES:N_STATES + 4]
        return yhat

    def _estimate(self, sample: SampleLike, nis: float, tripped: bool) -> Estimate:
        x = self._x
        if self.config.steady_state:
            std = self._std_post[:N_STATES].copy()
        else:
            std = np.sqrt(np.clip(np.diag(self.P)[:N_STATES], 0.0, None))
        if self.design.augmented:
            frozen = self._nx < self.n
            bias = self._bias_frozen.copy() if frozen else x[N_STATES:N_STATES + 4].copy()
            w = self._w_frozen if frozen else float(x[N_STATES + 4])
            i_abs = max(self.I_eq + x[State.I], 1e-3)
            r_drift = -w / i_abs
        else:
            bias = np.zeros(4)
            r_drift = 0.0
        return Estimate(
            seq=int(sample.seq), t=float(sample.t), state=x[:N_STATES].copy(), state_std=std,
            current=float(sample.current), slider_position=np.array(sample.slider_position, dtype=float),
            hall_bias=bias, resistance_drift=r_drift, nis=nis, nis_threshold=self.nis_monitor.threshold,
            valid=self.fault == FAULT_NONE, fault=self.fault, fault_detail=self.fault_detail)

    def health_summary(self) -> dict[str, Any]:
        """Key/values for /diagnostics."""
        return {
            "profile": self.config.profile,
            "augmented": self.config.augmented,
            "outputs_used": ",".join(["i", "h1", "h2", "h3", "h4", "ys_dot", "zs_dot"][j] for j in self.outputs),
            "nis_threshold": f"{self.nis_monitor.threshold:.2f}",
            "nis_window": f"{self.nis_monitor.count} of {self.nis_monitor.window}",
            "sensor_faults": "; ".join(f.detail for f in self.sensors.faults) or "none",
            "fault": self.fault_detail or "none",
            "support_calibration": "off" if self.support is None else self.support.summary(),
        }

