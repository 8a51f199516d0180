"""Non-linear plant dynamics (2.14)-(2.23) on the 11-element simulator state.

State ``s = [x, x_dot, y, y_dot, z, z_dot, i, ys, ys_dot, zs, zs_dot]``
(m, m/s, A; x positive **downward**, i absolute), input ``u = [e, uy, uz]``
(e absolute coil voltage V, slider velocity commands m/s), external force
``f = [fx, fy, fz]`` on the ball (N, fx positive downward).

Equations (written once, in :func:`derivative_from_constants`)::

    gap     = X + x                                   X = X0 + X1    (2.21)
    x_ddot  = g - (k/m) (i/gap)^2 + (F_c + fx)/m                     (2.21)
    i_dot   = (e - R i + Q i x_dot / gap^2) / L(x),  L = Q/gap + L0   (2.22), (2.19)
    ys_ddot = (uy - ys_dot) / T                                       (2.23), (2.35)
    y_ddot  = (-c_y y_dot + F_y + fy)/m - ys_ddot                     (2.15)
    zs_ddot = (uz - zs_dot) / T                                       (2.23), (2.36)
    z_ddot  = (-c_z z_dot + F_z + fz)/m - zs_ddot                     (2.16)

Horizontal restoring force and coupling (:class:`MechanicsOptions`; the
source only says the force is linear within +-3 mm, non-linear beyond, and
the coupling is small; both extras are assumptions of this project):

- horizontal potential ``V(y, z)`` at the equilibrium, with
  ``q = k_y y^2 + k_z z^2``: ``"linear"`` ``V = q/2`` (exactly (2.15));
  ``"saturating"`` ``V = W (1 - exp(-q/(2W)))``, ``W = (k_y+k_z)/2 w^2``, so
  ``F_y = -k_y y exp(-q/(2W))``: the field-gradient force falls off once the
  ball leaves the pole's footprint, peaks at ``|y| = w`` (isotropic if
  ``k_y = k_z``), and is conservative. With ``w = 10 mm`` it is 4.4 % softer
  at 3 mm and 16 % at 6 mm.
- ``magnetic_coupling``: the restoring potential is part of the magnetic
  co-energy ``k i^2/gap (1 - V/(m g X))``, so it scales as
  ``s(x, i) = (i/I_eq)^2 X/gap``: ``F_y = -k_y y e s`` and the vertical pull
  loses ``F_c = +V (i/I_eq)^2 X / gap^2`` (downward), about 1.6 % of m g at
  3 mm offset. The dependence of L on y, z (second order) is neglected.

Every extra is of second order in the displacement at the equilibrium, so the
Jacobian at ``x = y = z = 0, i = I_eq, e = R I_eq`` is A_p, B_p of (2.39)
whatever the options (tested).

The functions broadcast over trailing axes: ``state`` may be (11,) or
(11, N); ``u`` (3,) or (3, N). For a compiled mirror (e.g. numba), use
:func:`constants` to get plain floats and reproduce
:func:`derivative_from_constants` line by line.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .params import MechanicsOptions, ModelParams
from .signals import N_NL_STATES, NL_TO_LINEAR, Input, NLState, State

__all__ = [
    "DynamicsConstants",
    "MechanicsOptions",
    "constants",
    "derivative",
    "derivative_from_constants",
    "equilibrium_input",
    "equilibrium_state",
    "from_linear_state",
    "horizontal_forces",
    "magnetic_force",
    "numerical_jacobian",
    "to_linear_state",
]


class DynamicsConstants(NamedTuple):
    """Plain-float constants of the equations (SI units, see PlantParams)."""

    m: float  #: kg
    g: float  #: m/s^2
    R: float  #: ohm
    k: float  #: N m^2/A^2
    X: float  #: m, X0 + X1
    Q: float  #: H m
    L0: float  #: H
    k_y: float  #: N/m
    c_y: float  #: N s/m
    k_z: float  #: N/m
    c_z: float  #: N s/m
    T: float  #: s
    I_eq: float  #: A
    saturating: bool  #: horizontal_model == "saturating"
    W: float  #: saturation energy scale (k_y + k_z)/2 * w^2 (J)
    coupling: bool  #: magnetic_coupling


def constants(params: ModelParams, options: MechanicsOptions | None = None) -> DynamicsConstants:
    """Flatten ``params`` (and ``options``, default ``params.mechanics``)."""
    p = params.plant
    opt = params.mechanics if options is None else options
    return DynamicsConstants(
        m=p.m, g=p.g, R=p.R, k=p.k, X=p.X, Q=p.Q, L0=p.L0,
        k_y=p.k_y, c_y=p.c_y, k_z=p.k_z, c_z=p.c_z, T=p.T, I_eq=p.I_eq,
        saturating=opt.horizontal_model == "saturating",
        W=0.5 * (p.k_y + p.k_z) * opt.saturation_length**2,
        coupling=bool(opt.magnetic_coupling),
    )


def _horizontal(c: DynamicsConstants, x: Any, y: Any, z: Any, i: Any):
    """(F_y, F_z, F_c): restoring forces and coupling pull (N), module doc."""
    q = c.k_y * y * y + c.k_z * z * z
    if c.saturating:
        shape = np.exp(-q / (2.0 * c.W))
        potential = c.W * (1.0 - shape)
    else:
        shape = 1.0
        potential = 0.5 * q
    if c.coupling:
        ratio = (i / c.I_eq) ** 2
        gap = c.X + x
        scale = ratio * c.X / gap
        f_couple = potential * ratio * c.X / (gap * gap)
    else:
        scale = 1.0
        f_couple = 0.0 * q
    return -c.k_y * y * shape * scale, -c.k_z * z * shape * scale, f_couple


def derivative_from_constants(state: Any, u: Any, force: Any, c: DynamicsConstants) -> np.ndarray:
    """Time derivative of the 11-state (see the module docstring for the equations)."""
    s = np.asarray(state, dtype=float)
    u = np.asarray(u, dtype=float)
    f = np.asarray(force, dtype=float)
    x, xd, y, yd, z, zd, i, _ys, ysd, _zs, zsd = (s[n] for n in range(N_NL_STATES))
    e, uy, uz = u[0], u[1], u[2]
    fx, fy, fz = f[0], f[1], f[2]

    gap = c.X + x  # (2.21), m
    f_y, f_z, f_c = _horizontal(c, x, y, z, i)
    xdd = c.g - (c.k / c.m) * (i / gap) ** 2 + (f_c + fx) / c.m  # (2.21)
    inductance = c.Q / gap + c.L0  # (2.19)
    i_dot = (e - c.R * i + c.Q * i * xd / (gap * gap)) / inductance  # (2.22)
    ysdd = (uy - ysd) / c.T  # (2.23)/(2.35)
    zsdd = (uz - zsd) / c.T  # (2.23)/(2.36)
    ydd = (-c.c_y * yd + f_y + fy) / c.m - ysdd  # (2.15)
    zdd = (-c.c_z * zd + f_z + fz) / c.m - zsdd  # (2.16)
    parts = (xd, xdd, yd, ydd, zd, zdd, i_dot, ysd, ysdd, zsd, zsdd)
    out_shape = np.broadcast_shapes(*(np.shape(v) for v in parts))
    return np.stack([np.broadcast_to(v, out_shape) for v in parts])


def derivative(
    t: float,
    state: Any,
    u: Any,
    params: ModelParams,
    force: Any = (0.0, 0.0, 0.0),
    options: MechanicsOptions | None = None,
) -> np.ndarray:
    """Non-linear dynamics ``ds/dt = f(s, u, force)``, (2.14)-(2.23).

    Parameters
    ----------
    t : time (s), unused (the plant is time-invariant; kept for ODE solvers).
    state : (11,) or (11, N), see :mod:`maglev_model.signals` (``NLState``).
    u : ``[e, uy, uz]``, absolute coil voltage (V) and slider velocity
        commands (m/s); (3,) or (3, N).
    params : model parameters; ``params.mechanics`` selects the extras
        unless ``options`` overrides them.
    force : external force on the ball ``[fx, fy, fz]`` (N), fx downward.

    Returns
    -------
    numpy.ndarray
        Same shape as ``state``.

    Notes
    -----
    No contact model: a gap ``X + x <= 0`` is outside the model's domain and
    is the simulator's business.
    """
    return derivative_from_constants(state, u, force, constants(params, options))


def magnetic_force(x: Any, i: Any, params: ModelParams) -> Any:
    """Upward magnetic pull ``k (i / (X + x))^2`` (N), (2.18)/(2.21)."""
    p = params.plant
    return p.k * (np.asarray(i, dtype=float) / (p.X + np.asarray(x, dtype=float))) ** 2


def horizontal_forces(
    y: Any,
    z: Any,
    params: ModelParams,
    options: MechanicsOptions | None = None,
    x: Any = 0.0,
    i: Any | None = None,
) -> tuple[Any, Any, Any]:
    """Horizontal restoring forces and coupling pull ``(F_y, F_z, F_c)`` (N).

    ``y, z`` in m; ``x`` (m) and ``i`` (A, default I_eq) matter only with
    ``magnetic_coupling``. ``F_c`` is the downward vertical term.
    """
    c = constants(params, options)
    i = c.I_eq if i is None else i
    arrays = [np.asarray(v, dtype=float) for v in (x, y, z, i)]
    return _horizontal(c, arrays[0], arrays[1], arrays[2], arrays[3])


def equilibrium_state(params: ModelParams) -> np.ndarray:
    """The 11-state equilibrium: everything 0 except ``i = I_eq`` (A)."""
    s = np.zeros(N_NL_STATES)
    s[NLState.I] = params.plant.I_eq
    return s


def equilibrium_input(params: ModelParams) -> np.ndarray:
    """The equilibrium input ``[E1, 0, 0]`` with ``E1 = R I_eq`` (V), (2.32)."""
    u = np.zeros(3)
    u[Input.E] = params.plant.E1
    return u


def to_linear_state(nl_state: Any, params: ModelParams) -> np.ndarray:
    """11-state -> linear deviation state xp (9,) (drops ys, zs; i - I_eq)."""
    s = np.asarray(nl_state, dtype=float)
    xp = s[list(NL_TO_LINEAR)].copy()
    xp[State.I] -= params.plant.I_eq
    return xp


def from_linear_state(xp: Any, params: ModelParams, ys: Any = 0.0, zs: Any = 0.0) -> np.ndarray:
    """Linear deviation state xp (9, ...) -> 11-state with slider positions ys, zs (m)."""
    xp = np.asarray(xp, dtype=float)
    s = np.zeros((N_NL_STATES,) + xp.shape[1:])
    s[list(NL_TO_LINEAR)] = xp
    s[NLState.I] += params.plant.I_eq
    s[NLState.YS] = ys
    s[NLState.ZS] = zs
    return s


def numerical_jacobian(
    params: ModelParams,
    options: MechanicsOptions | None = None,
    rel_step: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobian of :func:`derivative` at the equilibrium.

    Returned in the linear coordinates (9 states, 3 inputs) so it can be
    compared with A_p, B_p of (2.39); the slider positions do not enter the
    dynamics and are dropped. Steps are ``rel_step`` times a typical scale of
    each signal (1 mm, 10 mm/s, 10 mA, 1 V).
    """
    s0 = equilibrium_state(params)
    u0 = equilibrium_input(params)
    scale = {"x": 1e-3, "y": 1e-3, "z": 1e-3, "i": 1e-2}
    idx = list(NL_TO_LINEAR)
    A = np.zeros((len(idx), len(idx)))
    B = np.zeros((len(idx), 3))
    for col, n in enumerate(idx):
        name = NLState(n).name.lower()
        h = rel_step * scale.get(name, 1e-2)
        dp, dm = s0.copy(), s0.copy()
        dp[n] += h
        dm[n] -= h
        A[:, col] = (
            derivative(0.0, dp, u0, params, options=options)[idx]
            - derivative(0.0, dm, u0, params, options=options)[idx]
        ) / (2.0 * h)
    for col in range(3):
        h = rel_step * 1.0
        up, um = u0.copy(), u0.copy()
        up[col] += h
        um[col] -= h
        B[:, col] = (
            derivative(0.0, s0, up, params, options=options)[idx]
            - derivative(0.0, s0, um, params, options=options)[idx]
        ) / (2.0 * h)
    return A, B
