"""Offline engine: the non-linear 3-D plant with contacts, limits and scheduled forces (pure).

:class:`Engine` integrates the 11-state model of
:mod:`maglev_model.dynamics` (2.14)-(2.23) with a fixed-step classical RK4
(default step 0.1 ms, the thesis' Ts) over one control period at a time, the
input held over the period, and adds what the linear model leaves out:

- a landing support below the ball (``support_x``; the ball rests on it, lifts
  off when the pull exceeds its weight) and the pole face (gap 0 at
  ``x = -X1``: the contact is counted as a fault and the ball sticks);
- the horizontal restoring-force saturation and the vertical/horizontal
  coupling of :class:`maglev_model.params.MechanicsOptions`;
- amplifier current limit, slider acceleration limit and travel stops;
- scheduled impulse/step forces on the ball (:class:`ForceSchedule`).

The inner loop runs compiled (numba) or, for checking, as plain Python on
maglev_model's own functions (:mod:`maglev_sim.kernel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from maglev_model import dynamics, hall
from maglev_model.params import ModelParams
from maglev_model.signals import State
from maglev_model.validation import ParameterError, check_finite, check_nonnegative, check_shape

from . import kernel as K
from .options import SimOptions

__all__ = [
    "FORCE_KINDS",
    "ForceSchedule",
    "Engine",
    "plant_constant_array",
    "hall_constant_array",
    "model_adapters",
]

#: Smallest gap the Hall model is evaluated at (m): (3.16) diverges at gap 0.
HALL_MIN_GAP = 0.5e-3

#: Kinds of scheduled force (order = maglev_msgs/InjectDisturbance KIND_*).
FORCE_KINDS = ("impulse", "step", "clear")


def plant_constant_array(params: ModelParams, options: SimOptions) -> np.ndarray:
    """The model constants of :func:`maglev_model.dynamics.constants` as the kernel's ``c`` array."""
    return K.constant_array(dynamics.constants(params, options.mechanics))


def hall_constant_array(params: ModelParams, options: SimOptions) -> np.ndarray:
    """Hall constants for :func:`maglev_sim.kernel.hall_voltages` (layout ``H_*``)."""
    h = params.hall
    hc = np.zeros(K.N_HC)
    hc[K.H_NL:K.H_NL + 7] = [h.a, h.b, h.p, h.q, h.r, h.s, params.plant.X1]
    hc[K.H_NL + 7:K.H_NL + 11] = hall.SIGN_Y
    hc[K.H_NL + 11:K.H_NL + 15] = hall.SIGN_Z
    rows = hall.hall_rows(params, "per_sensor")  # (6.1), Table 6.1 in this frame
    hc[K.H_PS:K.H_PS + 4] = hall.hall_steady_voltages(params, options.hall_steady_source)
    for j, col in enumerate((State.X, State.Y, State.Z, State.I)):
        hc[K.H_PS + 4 * (j + 1):K.H_PS + 4 * (j + 2)] = rows[:, col]
    hc[K.H_IEQ] = params.plant.I_eq
    hc[K.H_XMIN] = HALL_MIN_GAP - params.plant.X1
    return hc


def model_adapters(params: ModelParams, options: SimOptions):
    """Adapters giving the kernel's python binding maglev_model's own equations.

    Returns ``(plant_derivative, hall_voltages)`` with the kernel signatures;
    they call :func:`maglev_model.dynamics.derivative_from_constants` and
    :func:`maglev_model.hall.hall_nonlinear` / :func:`~maglev_model.hall.hall_per_sensor`.
    """
    fields = dynamics.DynamicsConstants._fields
    steady = options.hall_steady_source

    def plant_derivative(s, e, uy, uz, fx, fy, fz, c, out):
        values = dict(zip(fields, (float(v) for v in c[:len(fields)])))
        values["saturating"] = bool(values["saturating"] > 0.5)
        values["coupling"] = bool(values["coupling"] > 0.5)
        out[:] = dynamics.derivative_from_constants(
            s, (e, uy, uz), (fx, fy, fz), dynamics.DynamicsConstants(**values))

    def hall_voltages(kind, hc, x, y, z, i, out):
        if kind == 0:
            out[:4] = hall.hall_nonlinear(x, y, z, i, params)
        else:
            out[:4] = hall.hall_per_sensor(x, y, z, i - params.plant.I_eq, params, steady)

    return plant_derivative, hall_voltages


class ForceSchedule:
    """Scheduled external forces on the ball (N, thesis frame: x down).

    Each entry is active on ``start <= t < end``; an impulse is a rectangular
    pulse of its duration (the source's impulses: 10 ms, SPEC section 7), a
    step lasts ``duration`` or, with duration 0, forever.
    """

    def __init__(self):
        self.rows = np.zeros((0, 5))

    def add(self, kind: str, force, start: float, duration: float) -> None:
        """Schedule ``force`` [fx, fy, fz] (N) of ``kind`` from ``start`` (s) for ``duration`` (s).

        ``kind``: ``"impulse"`` (duration > 0), ``"step"`` (duration 0 =
        forever) or ``"clear"`` (remove all; other arguments ignored). Raises
        ``ParameterError`` on bad values.
        """
        if kind == "clear":
            self.clear()
            return
        if kind not in FORCE_KINDS:
            raise ParameterError(f"kind = {kind!r}: expected one of {', '.join(map(repr, FORCE_KINDS))}")
        f = check_shape("force", force, (3,), "N")
        start = check_finite("start", start, "s")
        duration = check_nonnegative("duration", duration, "s")
        if kind == "impulse" and duration <= 0.0:
            raise ParameterError(f"duration = {duration!r}: expected > 0 for an impulse (s)")
        end = math.inf if (kind == "step" and duration == 0.0) else start + duration
        self.rows = np.vstack([self.rows, [start, end, f[0], f[1], f[2]]])

    def clear(self) -> None:
        """Remove every scheduled force."""
        self.rows = np.zeros((0, 5))

    def prune(self, t: float) -> None:
        """Drop the entries that ended before ``t`` (keeps the inner loop short)."""
        if len(self.rows) and np.any(self.rows[:, 1] <= t):
            self.rows = self.rows[self.rows[:, 1] > t]

    def at(self, t: float) -> np.ndarray:
        """Total force active at ``t`` (N)."""
        out = np.zeros(3)
        K._PY_FUNCS["scheduled_force"](self.rows, len(self.rows), t, out)
        return out


@dataclass
class EngineEvents:
    """Counters of the engine since reset."""

    pole_contacts: int = 0
    landings: int = 0
    travel_stops_y: int = 0
    travel_stops_z: int = 0


class Engine:
    """Plant integrator with contacts and actuator limits (no sensors, no RNG).

    Parameters
    ----------
    params : ModelParams
    options : SimOptions (mechanics, limits, support, integration binding).
    buffers : kernel.Buffers to live in (the rig shares its buffers with the
        sensors); default: its own.

    Attributes
    ----------
    state : (11,) ndarray view, the simulator state (see :mod:`maglev_model.signals`).
    mode : (8,) int64 ndarray view, contact flags and counters (``kernel.M_*``).
    forces : ForceSchedule
    """

    def __init__(self, params: ModelParams, options: SimOptions, buffers: K.Buffers | None = None):
        self.params = params
        self.b = K.Buffers() if buffers is None else buffers
        self.forces = ForceSchedule()
        self.state = self.b.state
        self.mode = self.b.mode
        self.c = self.b.c
        self.lim = self.b.lim
        self.hc = self.b.hc
        self.state[:] = dynamics.equilibrium_state(params)
        self.configure(options)

    # --- configuration -------------------------------------------------------------
    def configure(self, options: SimOptions) -> None:
        """Apply ``options`` (keeps the state and the present coil resistance)."""
        p = self.params.plant
        if options.support_x <= -p.X1:
            raise ParameterError(f"support_x = {options.support_x!r}: expected > -X1 = {-p.X1!r} (m)")
        self.options = options
        resistance = self.c[K.C_R] if hasattr(self, "R0") else p.R
        self.c[:] = plant_constant_array(self.params, options)
        self.c[K.C_R] = resistance
        self.R0 = p.R
        lim = self.lim
        lim[K.L_SUPPORT_X] = options.support_x
        lim[K.L_POLE_X] = -p.X1
        lim[K.L_I_LIMIT] = options.current_limit
        lim[K.L_A_MAX] = options.slider_accel_limit
        lim[K.L_YS_MIN], lim[K.L_YS_MAX] = options.slider_travel_y
        lim[K.L_ZS_MIN], lim[K.L_ZS_MAX] = options.slider_travel_z
        lim[K.L_RESTITUTION] = options.support_restitution
        lim[K.L_CURRENT_MODE] = 1.0 if options.amplifier_mode == "current" else 0.0
        lim[K.L_REST_SPEED] = 1.0e-3
        self.hc[:] = hall_constant_array(self.params, options)
        self.hall_kind = 0 if options.hall_model == "nonlinear" else 1
        self.b.iscalars[K.I_HALL_KIND] = self.hall_kind
        if options.use_numba and K.HAVE_NUMBA:
            self.k = K.kernels("numba")
            self.binding = "numba"
        else:
            self.k = K.kernels("python", *model_adapters(self.params, options))
            self.binding = "python"

    @property
    def resistance(self) -> float:
        """Present coil resistance (ohm)."""
        return float(self.c[K.C_R])

    @resistance.setter
    def resistance(self, value: float) -> None:
        self.c[K.C_R] = value

    # --- state ------------------------------------------------------------------------
    def reset(self, state=None) -> None:
        """Set the state; ``None``: the ball resting on the support, coil and sliders at rest.

        A given state is validated (11 finite values); the contact flags follow
        from it (on the support if ``x >= support_x``, on the pole if ``x <= -X1``).
        The coil resistance returns to R (Table 2.1).
        """
        if state is None:
            s = np.zeros(11)
            s[0] = self.options.support_x
        else:
            s = check_shape("state", state, (11,)).copy()
        self.state[:] = s
        self.mode[:] = 0
        if s[0] >= self.options.support_x:
            self.state[0] = self.options.support_x
            self.state[1] = self.state[3] = self.state[5] = 0.0
            self.mode[K.M_ON_SUPPORT] = 1
        elif s[0] <= -self.params.plant.X1:
            self.state[0] = -self.params.plant.X1
            self.state[1] = self.state[3] = self.state[5] = 0.0
            self.mode[K.M_POLE] = 1
        self.c[K.C_R] = self.R0

    @property
    def on_support(self) -> bool:
        return bool(self.mode[K.M_ON_SUPPORT])

    @property
    def pole_contact(self) -> bool:
        return bool(self.mode[K.M_POLE])

    def events(self) -> EngineEvents:
        """Event counters since reset."""
        m = self.mode
        return EngineEvents(int(m[K.M_POLE_EVENTS]), int(m[K.M_LANDINGS]),
                            int(m[K.M_TRAVEL_Y]), int(m[K.M_TRAVEL_Z]))

    def substeps(self, dt: float) -> tuple[int, float]:
        """Number and length of the RK4 substeps of a period ``dt`` (s)."""
        n = max(1, int(round(dt / self.options.internal_step)))
        return n, dt / n

    # --- integration ---------------------------------------------------------------------
    def advance(self, u, t0: float, dt: float) -> np.ndarray:
        """Integrate ``[t0, t0 + dt)`` with the input ``u = [e, uy, uz]`` held (V, m/s, m/s).

        The plant alone (no sensors, no thermal drift; the rig uses
        :func:`maglev_sim.kernel.period`). ``u`` is applied as given: the
        amplifier and slider-command limits are the rig's business.
        Returns ``stats`` ``[mean i^2 (A^2), fx, fy, fz (N)]``.
        """
        n, h = self.substeps(dt)
        b = self.b
        b.u[:] = u
        rows = self.forces.rows
        self.k.advance(b.state, b.mode, b.c, b.lim, b.u, rows, len(rows), t0, h, n,
                       self.hall_kind, b.hc, b.drift, False, b.phi, b.ga, b.gb, b.cf, b.fx, b.fu,
                       b.work, b.ana, b.stats)
        return b.stats
