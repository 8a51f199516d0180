"""Two-degree-of-freedom integral optimal servo per horizontal axis.

SPEC section 8, source (5.23)-(5.44), with the errata of SPEC section 12
(``F2 = -R_f^-1 B_r^T F1^T``; ``w0`` enters with a minus sign as in (5.37)).

Model of one axis (SPEC section 5), ``x_r = [y, y', ys']``, ``u_r = uy``,
output ``ys'``::

    y''  = -(k_y/m) y - (c_y/m) y' + (1/T) ys' - (1/T) uy
    ys'' = -(1/T) ys' + (1/T) uy

Continuous design (the source's, kept for reporting): :func:`design_continuous`
returns ``F0 = lqr(A_r, B_r, Q_f, R_f)``, ``H0 = -[C_r (A_r - B_r F0)^-1 B_r]^-1``,
``F1 = C_r (A_r - B_r F0)^-1``, ``F2 = -R_f^-1 B_r^T F1^T`` and the law::

    u = -F0 x_r + H0 r + F2 W (w + F1 (x_r - x_r0) - w0),   w' = r - ys'

Along the optimal-servo loop ``F1 x_r' = C_r x_r - r = -(r - ys')``, so the
bracket is identically zero without disturbance; with it the closed loop
consists of the optimal-servo poles plus one pole ``F1 B_r F2 W =
-W (F1 B_r)^2 / R_f`` (about -2.5 rad/s for W = 1000).

Discrete realisation (what runs), loop period ``dt`` with the one-sample
input delay of the timing convention (docs/architecture.md)
-----------------------------------------------------------------------------
``(Ad, Bd)`` is the exact zero-order-hold sampling of ``(A_r, B_r)``.  The
command computed from sample k is applied over ``[t_{k+1}, t_{k+2})``, so the
design state is ``xi_k = [x_r,k ; u_{k-1}]`` (4 states)::

    xi_{k+1} = Phi xi_k + Gam u_k,  Phi = [[Ad, Bd], [0, 0]],  Gam = [0, 0, 0, 1]^T
    ys'_k    = Cx xi_k,             Cx = [0, 0, 1, 0]

- ``F0d = dlqr(Phi, Gam, Qd, R_f dt)`` with ``Qd`` the exact sampling of the
  continuous state cost ``int x^T Q_f x dt`` over one period with the delayed
  input held (Van Loan); the input cost ``R_f dt u_k^2`` is the exact integral
  over the period in which u_k is applied.
- ``Acl = Phi - Gam F0d``;  ``H0d = -[Cx (Acl - I)^-1 Gam]^-1`` (unit DC gain
  from r to ys' including the delay).
- Integrator (forward Euler on samples): ``w_{k+1} = w_k + dt (r_k - ys'_k)``.
- ``F1d = dt Cx (Acl - I)^-1``.

Why exactly these: along the discrete optimal-servo loop
``xi_{k+1} - xi_k = (Acl - I) xi_k + Gam H0d r_k``, hence
``F1d (xi_{k+1} - xi_k) = dt ys'_k + dt Cx (Acl - I)^-1 Gam H0d r_k
= dt ys'_k - dt r_k = -(w_{k+1} - w_k)`` for **any** r sequence.  The bracket
``v_k = w_k + F1d (xi_k - xi_0) - w0`` starts at zero, so by induction
(``v_k = 0`` -> the integral term adds nothing -> the step is an optimal-servo
step -> ``v_{k+1} = 0``) it stays exactly zero (to rounding) when the model
equals the plant, and the 2-DOF trajectory *is* the W = 0 trajectory.  Any
other pairing (trapezoidal integrator, ``F1`` from the continuous design, no
delay state) leaves an O(dt) bracket that the integral then acts on.

- Integral gain ``Kw`` (the discrete ``F2 W``): in the ``(xi, v)`` coordinates
  the bracket obeys ``v_{k+1} = v_k + g u~_k`` with ``g = F1d Gam = -dt/H0d``,
  so the loop adds exactly one pole ``z_w = 1 + g Kw`` to the optimal-servo
  poles.  ``Kw`` is chosen so that ``z_w = exp(s_w dt)`` with ``s_w`` the
  source's continuous added pole ``-W (F1 B_r)^2 / R_f``: the continuous
  design is reproduced at the sample instants for the integral action too.

Modes (for comparison, :class:`AxisServo`):

- ``"2dof"``: the law above, W from the design (1000 default);
- ``"optimal"``: W = 0, ``u = -F0 xi + H0 r``;
- ``"integral"``: the conventional integral servo, F1 = 0 in the bracket,
  ``u = -F0 xi + H0 r + Kw (w - w0)`` (same Kw);
- ``"none"``: no vibration control, the slider simply follows r (``u = r``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from maglev_model import synthesis
from maglev_model.linear import augment_input_delay, discretize_matrices, input_matrix, state_matrix
from maglev_model.signals import Input, State
from maglev_model.validation import (
    ParameterError,
    check_choice,
    check_nonnegative,
    check_positive,
    check_shape,
)

__all__ = [
    "MODES",
    "AxisServo",
    "ContinuousServo",
    "DiscreteServo",
    "ServoDesign",
    "ServoWeights",
    "axis_matrices",
    "design_continuous",
    "design_discrete",
    "design_servo",
    "simulate_axis",
]

#: Selectable servo laws, see the module docstring.
MODES = ("2dof", "optimal", "integral", "none")


@dataclass(frozen=True)
class ServoWeights:
    """Design weights, source Sec. 5.3: Q_f = diag(50, 50, 200), R_f = 200, W = 1000."""

    q: tuple[float, float, float] = (50.0, 50.0, 200.0)
    r: float = 200.0
    w: float = 1000.0

    def __post_init__(self) -> None:
        q = check_shape("servo.q", list(self.q), (3,))
        if not np.all(q >= 0.0):
            raise ParameterError(f"servo.q = {list(self.q)!r}: expected 3 finite values >= 0")
        object.__setattr__(self, "q", tuple(float(v) for v in q))
        object.__setattr__(self, "r", check_positive("servo.r", self.r))
        object.__setattr__(self, "w", check_nonnegative("servo.w", self.w))


#: Per axis: (state indices of x_r in xp, input index in up).
_AXES = {
    "y": ((State.Y, State.Y_DOT, State.YS_DOT), Input.UY),
    "z": ((State.Z, State.Z_DOT, State.ZS_DOT), Input.UZ),
}


def axis_matrices(params, axis: str = "y") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A_r, B_r, C_r)`` of one horizontal axis, (5.23): the rows/columns of
    ``[y, y', ys']`` (or z) of the 9-state model ``maglev_model.linear``."""
    check_choice("axis", axis, tuple(_AXES))
    states, inp = _AXES[axis]
    idx = [int(v) for v in states]
    A = state_matrix(params)[np.ix_(idx, idx)]
    B = input_matrix(params)[idx, int(inp)].reshape(3, 1)
    C = np.array([[0.0, 0.0, 1.0]])
    return A, B, C


@dataclass(frozen=True)
class ContinuousServo:
    """The source's continuous design (reporting and reference)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    F0: np.ndarray  #: (1, 3)
    H0: float
    F1: np.ndarray  #: (1, 3)
    F2: float
    W: float
    P: np.ndarray  #: Riccati solution P_f
    poles: np.ndarray  #: eig(A_r - B_r F0), the optimal servo
    added_pole: float  #: rad/s, F1 B_r F2 W = -W (F1 B_r)^2 / R_f


@dataclass(frozen=True)
class DiscreteServo:
    """The discrete design with the one-sample input delay (what runs)."""

    dt: float
    Ad: np.ndarray  #: (3, 3) ZOH
    Bd: np.ndarray  #: (3, 1)
    Phi: np.ndarray  #: (4, 4) with the delay state
    Gam: np.ndarray  #: (4, 1)
    Cx: np.ndarray  #: (1, 4)
    F0: np.ndarray  #: (1, 4) on [y, y', ys', u_prev]
    H0: float
    F1: np.ndarray  #: (1, 4)
    Kw: float  #: discrete F2 W
    W: float
    poles: np.ndarray  #: eig(Phi - Gam F0), z-plane
    added_pole: float  #: z-plane, 1 + F1 Gam Kw
    added_pole_s: float  #: log(added_pole) / dt (rad/s)

    @property
    def poles_s(self) -> np.ndarray:
        """Optimal-servo poles mapped to the s-plane, log(z)/dt (rad/s)."""
        return np.log(self.poles.astype(complex)) / self.dt


@dataclass(frozen=True)
class ServoDesign:
    continuous: ContinuousServo
    discrete: DiscreteServo
    weights: ServoWeights
    axis: str  #: "y" or "z"
    stiffness: float  #: k_y (or k_z) of the design model (N/m)
    mass: float  #: ball mass of the design model (kg)
    Ed: np.ndarray  #: (3,) ZOH response of x_r to a unit ball force held one period

    def report(self) -> dict:
        """Plain numbers for logs / status (gains and poles of both designs)."""
        c, d = self.continuous, self.discrete
        return {
            "continuous": {
                "F0": c.F0.ravel().tolist(), "H0": c.H0, "F1": c.F1.ravel().tolist(),
                "F2": c.F2, "W": c.W,
                "poles": synthesis.poles_to_pairs(c.poles), "added_pole": c.added_pole,
            },
            "discrete": {
                "dt": d.dt, "F0": d.F0.ravel().tolist(), "H0": d.H0,
                "F1": d.F1.ravel().tolist(), "Kw": d.Kw,
                "poles_z": synthesis.poles_to_pairs(d.poles),
                "poles_s": synthesis.poles_to_pairs(d.poles_s), "added_pole_z": d.added_pole,
                "added_pole_s": d.added_pole_s,
            },
        }


def design_continuous(A, B, C, weights: ServoWeights = ServoWeights()) -> ContinuousServo:
    """F0, H0, F1, F2 of (5.27), (5.30), (5.35), (5.40) (R_f^-1, erratum)."""
    Q = np.diag(weights.q)
    R = np.array([[weights.r]])
    F0, P, _ = synthesis.lqr_continuous(A, B, Q, R)
    Acl = A - B @ F0
    Ainv = np.linalg.inv(Acl)
    H0 = float(-1.0 / (C @ Ainv @ B)[0, 0])
    F1 = C @ Ainv
    F2 = float(-(np.linalg.solve(R, B.T @ F1.T))[0, 0])
    added = float((F1 @ B)[0, 0] * F2 * weights.w)
    return ContinuousServo(A, B, C, F0, H0, F1, F2, weights.w, P, np.linalg.eigvals(Acl), added)


def design_discrete(A, B, C, dt: float, weights: ServoWeights = ServoWeights(),
                    continuous: ContinuousServo | None = None) -> DiscreteServo:
    """Discrete equivalent with the one-sample delay (module docstring)."""
    dt = check_positive("dt", dt, "s")
    if continuous is None:
        continuous = design_continuous(A, B, C, weights)
    n = A.shape[0]
    Ad, Bd = discretize_matrices(A, B, dt)
    Phi, Gam = augment_input_delay(Ad, Bd, 1)
    Cx = np.hstack([C, np.zeros((1, 1))])
    Qd = synthesis.sampled_state_cost(A, B, np.diag(weights.q), dt, delay=1)
    F0, _, _ = synthesis.lqr_discrete(Phi, Gam, Qd, np.array([[weights.r * dt]]))
    Acl = Phi - Gam @ F0
    M = np.linalg.inv(Acl - np.eye(n + 1))
    H0 = float(-1.0 / (Cx @ M @ Gam)[0, 0])
    F1 = dt * (Cx @ M)
    g = float((F1 @ Gam)[0, 0])
    z_w = math.exp(continuous.added_pole * dt)
    Kw = (z_w - 1.0) / g
    return DiscreteServo(
        dt=dt, Ad=Ad, Bd=Bd, Phi=Phi, Gam=Gam, Cx=Cx, F0=F0, H0=H0, F1=F1, Kw=Kw,
        W=weights.w, poles=np.linalg.eigvals(Acl), added_pole=1.0 + g * Kw,
        added_pole_s=math.log(1.0 + g * Kw) / dt if 1.0 + g * Kw > 0 else float("nan"),
    )


def design_servo(params, dt: float, weights: ServoWeights = ServoWeights(),
                 axis: str = "y") -> ServoDesign:
    """Continuous (source) and discrete (running) designs of one axis of the
    model ``params`` (``maglev_model.params.ModelParams``)."""
    A, B, C = axis_matrices(params, axis)
    cont = design_continuous(A, B, C, weights)
    disc = design_discrete(A, B, C, dt, weights, cont)
    Ed = _force_input(A, params, disc.dt)
    plant = params.plant
    k = plant.k_y if axis == "y" else plant.k_z
    return ServoDesign(cont, disc, weights, axis, float(k), float(plant.m), Ed)


def _force_input(A, params, dt):
    """ZOH column of a ball force (N) held one period, on x_r."""
    E = np.array([[0.0], [1.0 / params.plant.m], [0.0]])
    return discretize_matrices(A, E, dt)[1][:, 0]


class AxisServo:
    """Runtime law of one axis at the design period.

    Call :meth:`start` once with the state at the first sample of the move
    (it fixes ``xi_0``; ``w_0 = 0``), then :meth:`update` at every sample with
    the reference ``r_k`` (the profile velocity at ``t_k``) and the state
    ``x_r,k = [y, y', ys']``.  ``u_prev`` is the command applied over
    ``[t_k, t_{k+1})`` (the answer to sample k-1); by default the servo's own
    previous output (at :meth:`start`: the measured ``ys'``).

    ``w`` is the integral of the velocity error, i.e. reference displacement
    minus slider displacement since the start (m).

    Optional remedy for the 2-DOF servo's finite position error under a
    constant ball force (``ff_time_constant`` > 0, s): a disturbance-force
    estimate from the one-step prediction residual of the *discrete design
    model*, ``d_raw = Ed^+ (x_k - Ad x_{k-1} - Bd u_{k-2})``, low-pass filtered
    with that time constant, shifts the state by the force equilibrium
    ``[d/k_y, 0, 0]`` in both the feedback and the bracket.  The residual is
    exactly zero when model = plant, so the nominal identity (2-DOF = W = 0)
    still holds; with a constant force the loop then sees the nominal plant
    about the deflected equilibrium and the integral drives w (the position
    error) to zero instead of to a finite value.
    """

    def __init__(self, design: ServoDesign, mode: str = "2dof",
                 ff_time_constant: float = 0.0, rest_reference: bool = False):
        self.design = design
        # True: the bracket's x_r0 is the rest state (zeros) instead of the
        # first sample, whose estimation noise (y' sigma ~0.3 m/s with the
        # source's observer weights) would stay in the bracket as a constant
        # that the integral turns into a fixed slider position error.
        self.rest_reference = bool(rest_reference)
        self.mode = check_choice("servo.mode", mode, MODES)
        tau = check_nonnegative("servo.ff_time_constant", ff_time_constant, "s")
        self._d = design.discrete
        self._beta = 1.0 - math.exp(-self._d.dt / tau) if tau > 0.0 else 0.0
        Ed = design.Ed
        self._ed_pinv = Ed / float(Ed @ Ed)
        self._k = design.stiffness
        self.w = 0.0
        self.bracket = 0.0
        self.force_estimate = 0.0
        self._xi0 = np.zeros(4)
        self._xi_prev: np.ndarray | None = None
        self._last_u = 0.0
        self.started = False

    def start(self, x_r, u_prev: float | None = None) -> None:
        x = np.asarray(x_r, dtype=float).reshape(3)
        up = float(x[2]) if u_prev is None else float(u_prev)
        self._xi0 = np.zeros(4) if self.rest_reference else np.append(x, up)
        self._xi_prev = None
        self._last_u = up
        self.w = 0.0
        self.bracket = 0.0
        self.force_estimate = 0.0
        self.started = True

    def update(self, r: float, x_r, u_prev: float | None = None,
               w_measured: float | None = None) -> float:
        """Command ``u_k`` (m/s) for sample k; advances the integrator.

        ``w_measured`` (m), when given, replaces the integrator state by the
        measured ``w = int (r - ys') dt``: the planned travel minus the encoder
        travel since the start. It is what the Euler sum estimates from the
        velocity estimate, without the random walk that estimation noise
        puts into that sum; in the noise-free linear model the two differ only
        by the sampling of the integral (the bracket stays within
        ``dt/2 |r - ys'|`` instead of exactly zero).
        """
        if not self.started:
            self.start(x_r, u_prev)
        if w_measured is not None:
            self.w = float(w_measured)
        d = self._d
        x = np.asarray(x_r, dtype=float).reshape(3)
        xi = np.append(x, self._last_u if u_prev is None else float(u_prev))
        if self._beta > 0.0 and self._xi_prev is not None:
            residual = x - d.Ad @ self._xi_prev[:3] - d.Bd[:, 0] * self._xi_prev[3]
            raw = float(self._ed_pinv @ residual)
            self.force_estimate += self._beta * (raw - self.force_estimate)
        self._xi_prev = xi
        r = float(r)
        if self.mode == "none":
            u = r
        else:
            xs = xi.copy()
            xs[0] -= self.force_estimate / self._k
            u = float(-(d.F0 @ xs)[0] + d.H0 * r)
            if self.mode in ("2dof", "optimal"):
                # the optimal servo computes the bracket for diagnostics only
                self.bracket = self.w + float((d.F1 @ (xs - self._xi0))[0])
                if self.mode == "2dof":
                    u += d.Kw * self.bracket
            elif self.mode == "integral":
                self.bracket = self.w
                u += d.Kw * self.bracket
        self.w += d.dt * (r - x[2])
        self._last_u = u
        return u


def simulate_axis(design: ServoDesign, mode: str, reference, *, force=None,
                  plant=None, x0=None, ff_time_constant: float = 0.0) -> dict[str, np.ndarray]:
    """Offline linear check of one axis at the design period, with the delay.

    ``reference`` is the sequence ``r_k`` (m/s), one per sample; ``force`` the
    horizontal force on the ball per sample (N, held over the period);
    ``plant`` a ``ModelParams`` for a plant different from the design model
    (default: the design model itself).  The plant (axis rows of
    ``maglev_model.linear``) is sampled exactly (ZOH) with the slider position
    as a fourth state, and the command from sample k acts over
    ``[t_{k+1}, t_{k+2})``.  ``x0 = [y, y', ys', ys]`` (default rest at 0).

    Returns arrays per sample: ``t, y, y_dot, ys_dot, ys, u`` (command
    computed at k), ``bracket``, ``w``, ``force_estimate``.
    """
    dt = design.discrete.dt
    r = np.asarray(reference, dtype=float).ravel()
    n = r.size
    if plant is None:
        A, B, mass = design.continuous.A, design.continuous.B, design.mass
    else:
        A, B, _ = axis_matrices(plant, design.axis)
        mass = plant.plant.m
    f = np.zeros(n) if force is None else np.asarray(force, dtype=float).ravel()
    if f.shape != (n,):
        raise ParameterError(f"force shape = {f.shape}: expected ({n},) like the reference")
    A4 = np.zeros((4, 4))
    A4[:3, :3] = A
    A4[3, 2] = 1.0
    B4 = np.zeros((4, 2))
    B4[:3, 0] = B[:, 0]
    B4[1, 1] = 1.0 / mass
    Ad4, Bd4 = discretize_matrices(A4, B4, dt)
    x = np.zeros(4) if x0 is None else check_shape("x0", x0, (4,))
    servo = AxisServo(design, mode, ff_time_constant)
    names = ("y", "y_dot", "ys_dot", "ys", "u", "bracket", "w", "force_estimate")
    out = {name: np.zeros(n) for name in names}
    applied = 0.0
    for i in range(n):
        out["y"][i], out["y_dot"][i], out["ys_dot"][i], out["ys"][i] = x
        out["w"][i] = servo.w
        u = servo.update(r[i], x[:3], u_prev=applied)
        out["u"][i] = u
        out["bracket"][i] = servo.bracket
        out["force_estimate"][i] = servo.force_estimate
        x = Ad4 @ x + Bd4 @ np.array([applied, f[i]])
        applied = u
    out["t"] = np.arange(n) * dt
    return out
