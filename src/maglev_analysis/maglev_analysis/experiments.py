"""Simulated identification experiments on the simulated rig (pure, no ROS).

Each function runs the experiment of the source (SPEC section 11) on
:class:`maglev_sim.rig.Rig` (its engine, contacts and sensor chain: noise,
A/D resolution, encoders) and returns the measurements as a dict of 1-D
numpy arrays, the columns of the CSV format that ``./maglev identify
--data`` reads (docs/recording.md). The identification itself is
:mod:`maglev_analysis.identify`.

- :func:`liftoff`: ball on a stage (the rig's support, ``support_x``) at
  each stage position; the coil voltage ramps slowly; the current measured
  at the instant the ball leaves the stage (2.40). Columns ``x, i``.
- :func:`lr_steps`: ball held at each position (plates / the support, the
  current kept below lift-off); a coil voltage step; the sampled current.
  Columns ``x, t, e, i`` (one step response per x).
- :func:`hall_sweeps`: the ball fixed by plates at the points of Figs
  3.9-3.12 (current sweep at the centre; x, y and z sweeps at I1); repeated
  Hall samples. Columns ``x, y, z, i, h1..h4``.
- :func:`free_vibration`: the ball levitated by a vertical-only state
  feedback (as the source's one-Hall-sensor levitation), released with an
  initial horizontal offset, the slider at rest; ``y`` seen by a 200 Hz
  camera. Columns ``t, y``.
- :func:`slider_sweep`: stepped-sine slider velocity commands; the applied
  command and the encoder position at each sample. Columns ``f, t, u, ys``.

Stated assumptions: the camera's position noise (``camera_noise``, 20 um
rms by default) and everything the rig's ``SimOptions`` assume.
"""

from __future__ import annotations

import math
from collections import namedtuple
from typing import Any

import numpy as np

from maglev_model import dynamics, linear
from maglev_model.params import ModelParams
from maglev_model.signals import Input, NLState, State

try:  # the contract's Command; a stand-in with its fields until it exists
    from maglev_model.signals import Command
except ImportError:  # pragma: no cover
    Command = namedtuple("Command", "coil_voltage slider_velocity enable")

__all__ = [
    "VerticalHold",
    "free_vibration",
    "hall_sweeps",
    "liftoff",
    "lr_steps",
    "make_rig",
    "slider_sweep",
]

FLAG_ON_SUPPORT = 4  # maglev_msgs/RawSample.FLAG_ON_SUPPORT


def make_rig(params: ModelParams, seed: int = 0, **options: Any):
    """A :class:`maglev_sim.rig.Rig` with ``SimOptions(**options)``."""
    from maglev_sim.options import SimOptions
    from maglev_sim.rig import Rig

    return Rig(params, SimOptions(**options), seed=seed)


def _cmd(e: float, uy: float = 0.0, uz: float = 0.0, enable: bool = True):
    return Command(coil_voltage=float(e), slider_velocity=(float(uy), float(uz)), enable=enable)


# ----------------------------------------------------------------------------
# (2.40) lift-off currents


def liftoff(params: ModelParams, seed: int = 0, positions: Any = None, ramp: float = 0.2,
            start_fraction: float = 0.9, dt: float = 1.0e-3, average: float = 0.2,
            **options: Any) -> dict[str, np.ndarray]:
    """Lift-off current at each stage position (m, >= 0: the stage is below the
    nominal point), Sec. 2.5 / Fig. 2.9.

    The voltage starts at ``start_fraction`` of the expected lift-off voltage
    and rises at ``ramp`` V/s. The recorded current is a line fitted to the
    measured current over the last ``average`` seconds before the rig
    reports the ball off the stage, evaluated at that instant (averages the
    noise without lagging the ramp).
    """
    positions = np.arange(0.0, 4.01e-3, 0.25e-3) if positions is None else np.asarray(positions, float)
    p = params.plant
    xs, currents = [], []
    rig = make_rig(params, seed, support_x=float(positions[0]), **options)
    for n, x in enumerate(positions):
        rig.configure(rig.options.replace(support_x=float(x)))
        rig.reset(seed=seed + n)
        expected = math.sqrt(p.m * p.g / p.k) * (p.X + x) * p.R
        e0 = start_fraction * expected
        rig.reset(command=_cmd(e0))
        history: list[float] = []
        keep = max(1, int(round(average / dt)))
        lifted = False
        for k in range(int(10.0 * (1 - start_fraction) * expected / ramp / dt) + 20000):
            rig.step(_cmd(e0 + ramp * (k + 1) * dt), dt)
            s = rig.sample()
            if not s.flags & FLAG_ON_SUPPORT:
                lifted = True
                break
            history.append(s.current)
            if len(history) > keep:
                history.pop(0)
        if not lifted:
            raise RuntimeError(f"lift-off experiment at x = {x}: the ball never left the stage")
        xs.append(float(x))
        hist = np.asarray(history)
        tk = np.arange(-len(hist) + 1, 1) * dt
        slope, icpt = np.polyfit(tk, hist, 1) if len(hist) > 2 else (0.0, float(np.mean(hist)))
        currents.append(float(icpt + slope * dt))  # at the sample that saw the ball leave
    return {"x": np.asarray(xs), "i": np.asarray(currents)}


# ----------------------------------------------------------------------------
# (2.19) LR step responses


def lr_steps(params: ModelParams, seed: int = 0, positions: Any = None, e_low: float = 0.3,
             e_high: float = 3.0, dt: float = 1.0e-4, settle: float = 0.3, segment: float = 0.2,
             repeats: int = 4, **options: Any) -> dict[str, np.ndarray]:
    """Coil voltage steps with the ball held at each position (Sec. 2.5, Fig. 2.10).

    The ball rests on the support at ``x`` (the currents stay below the
    lift-off current, so it is held as by the plates of the source). After
    ``settle`` s at ``e_low`` the voltage steps up to ``e_high`` and back
    ``repeats`` times, each level held ``segment`` s (~7 time constants);
    the applied voltage and the current are sampled every ``dt`` (the
    board's Ts). Columns ``x, t, e, i``; :func:`maglev_analysis.identify.split_steps`
    cuts each position's record into step responses.
    """
    positions = np.arange(0.0, 10.01e-3, 0.5e-3) if positions is None else np.asarray(positions, float)
    p = params.plant
    cols: dict[str, list] = {"x": [], "t": [], "e": [], "i": []}
    rig = make_rig(params, seed, support_x=float(positions[0]), **options)
    n_seg = int(round(segment / dt))
    for n, x in enumerate(positions):
        lift = math.sqrt(p.m * p.g / p.k) * (p.X + x)
        if max(e_high, e_low) / p.R >= 0.95 * lift:
            raise ValueError(f"lr_steps: {max(e_high, e_low)} V lifts the ball at x = {x} m")
        rig.configure(rig.options.replace(support_x=float(x)))
        state = rig.state.copy()
        state[:] = 0.0
        state[NLState.X] = x
        state[NLState.I] = e_low / p.R  # start settled at the low voltage
        rig.reset(state=state, command=_cmd(e_low), seed=seed + n)
        levels = [e_low] * int(round(settle / dt))
        for _ in range(repeats):
            levels += [e_high] * n_seg + [e_low] * n_seg
        for k, level in enumerate(levels):
            s = rig.sample()
            cols["x"].append(float(x))
            cols["t"].append(s.t)
            cols["e"].append(s.coil_voltage)
            cols["i"].append(s.current)
            # the command sent now is applied from the next tick
            nxt = levels[k + 1] if k + 1 < len(levels) else level
            rig.step(_cmd(nxt), dt)
    return {k: np.asarray(v) for k, v in cols.items()}


# ----------------------------------------------------------------------------
# (3.16)-(3.20) Hall sweeps


def hall_sweeps(params: ModelParams, seed: int = 0, samples: int = 60, currents: Any = None,
                xs: Any = None, lateral: Any = None, I1: float | None = None,
                **options: Any) -> dict[str, np.ndarray]:
    """Hall voltages with the ball fixed at the points of Figs 3.9-3.12.

    Current sweep 0.1-1.0 A in 0.05 A steps at x = y = z = 0; x sweep
    -2..3 mm, y and z sweeps -3..3 mm (0.5 mm steps) at ``I1`` (default the
    model's equilibrium current). The current is held by a current-controlled
    supply (as the source holds it by constant-current control): ``i`` is its
    set point, ``i_meas`` the rig's measured current sample. Each point is
    sampled ``samples`` times (independent noise). (With the measured current
    as the regressor its noise, shared by the four sensors, doubles the
    scatter of b.)
    """
    currents = np.round(np.arange(0.1, 1.001, 0.05), 4) if currents is None else np.asarray(currents, float)
    xs = np.round(np.arange(-2.0e-3, 3.001e-3, 0.5e-3), 7) if xs is None else np.asarray(xs, float)
    lateral = np.round(np.arange(-3.0e-3, 3.001e-3, 0.5e-3), 7) if lateral is None else np.asarray(lateral, float)
    I1 = params.plant.I_eq if I1 is None else float(I1)
    points = [(0.0, 0.0, 0.0, i) for i in currents]
    points += [(x, 0.0, 0.0, I1) for x in xs]
    points += [(0.0, y, 0.0, I1) for y in lateral if y != 0.0]
    points += [(0.0, 0.0, z, I1) for z in lateral if z != 0.0]
    options.setdefault("support_x", 10.0e-3)  # out of the way of the plates
    rig = make_rig(params, seed, **options)
    cols: dict[str, list] = {k: [] for k in ("x", "y", "z", "i", "i_meas", "h1", "h2", "h3", "h4")}
    n = 0
    for x, y, z, i in points:
        state = np.zeros(11)
        state[NLState.X], state[NLState.Y], state[NLState.Z], state[NLState.I] = x, y, z, i
        for _ in range(samples):
            rig.reset(state=state, seed=seed * 100003 + n)  # fresh noise for each sample
            n += 1
            s = rig.sample()
            cols["x"].append(x)
            cols["y"].append(y)
            cols["z"].append(z)
            cols["i"].append(i)
            cols["i_meas"].append(s.current)
            for j in range(4):
                cols[f"h{j + 1}"].append(float(s.hall[j]))
    return {k: np.asarray(v) for k, v in cols.items()}


# ----------------------------------------------------------------------------
# (2.15) free horizontal vibration


class VerticalHold:
    """Vertical-only levitation (x, x_dot, i) by discrete LQR, slider at rest.

    Designed on the (x, x_dot, i) part of (2.39) at period ``dt`` with the
    one-sample command delay of the timing convention; it feeds back the
    true vertical state (as a well-tuned single-Hall-sensor loop would).
    """

    def __init__(self, params: ModelParams, dt: float, q=(1.0e6, 1.0e2, 1.0), r: float = 1.0):
        from maglev_model.synthesis import lqr_discrete

        A = linear.state_matrix(params)
        B = linear.input_matrix(params)
        idx = [State.X, State.X_DOT, State.I]
        Av = A[np.ix_(idx, idx)]
        Bv = B[np.ix_(idx, [Input.E])]
        Ad, Bd = linear.discretize_matrices(Av, Bv, dt)
        Aa, Ba = linear.augment_input_delay(Ad, Bd, 1)
        K, _, poles = lqr_discrete(Aa, Ba, np.diag(list(q) + [1.0e-3]), np.array([[r]]))
        if np.max(np.abs(poles)) >= 1.0:  # pragma: no cover - design check
            raise RuntimeError("VerticalHold: closed loop not stable")
        self.K = K.reshape(-1)
        self.I_eq = params.plant.I_eq
        self.E1 = params.plant.E1
        self.last = 0.0

    def command(self, state: np.ndarray):
        z = np.array([state[NLState.X], state[NLState.X_DOT], state[NLState.I] - self.I_eq, self.last])
        de = float(-self.K @ z)
        self.last = de
        return _cmd(self.E1 + de)


def free_vibration(params: ModelParams, seed: int = 0, y0: float = 1.5e-3, duration: float = 40.0,
                   dt: float = 1.0e-3, camera_rate: float = 200.0, camera_noise: float = 20.0e-6,
                   axis: str = "y", **options: Any) -> dict[str, np.ndarray]:
    """Free horizontal vibration of the levitated ball, Sec. 2.5 / Fig. 2.12.

    Starts levitating at the equilibrium with ``y = y0`` (or ``z``), slider
    commands 0; the camera samples the ball position relative to the magnet
    at ``camera_rate`` with white noise ``camera_noise`` (m rms).
    """
    rig = make_rig(params, seed, **options)
    state = dynamics.equilibrium_state(params)
    state[NLState.Y if axis == "y" else NLState.Z] = y0
    hold = VerticalHold(params, dt)
    rig.reset(state=state, command=_cmd(params.plant.E1))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    every = max(1, int(round(1.0 / (camera_rate * dt))))
    idx = NLState.Y if axis == "y" else NLState.Z
    ts, ys = [], []
    for k in range(int(round(duration / dt)) + 1):
        s = rig.state
        if k % every == 0:
            ts.append(rig.t)
            ys.append(float(s[idx]))
        rig.step(hold.command(s), dt)
        if rig.engine.pole_contact or rig.engine.on_support:
            raise RuntimeError("free vibration: levitation lost")
    y = np.asarray(ys) + rng.normal(0.0, camera_noise, len(ys))
    return {"t": np.asarray(ts), axis: y}


# ----------------------------------------------------------------------------
# (2.23) slider frequency response


def slider_sweep(params: ModelParams, seed: int = 0, frequencies: Any = None, dt: float = 1.0e-4,
                 accel: float = 8.0, speed: float = 0.05, periods: int = 10, min_time: float = 1.0,
                 settle: float = 0.2, T_guess: float = 1.0e-3, **options: Any) -> dict[str, np.ndarray]:
    """Stepped-sine velocity commands to the y slider (ball on the support, coil off), Fig. 2.14.

    At each frequency (Hz) the command is ``U sin(w t)`` sampled and held
    every ``dt`` (default the board's Ts = 0.1 ms), with
    ``U = min(speed, accel / (w (1 + dt / T_guess)))``: the slider's peak
    acceleration (the smooth lag plus the command's staircase steps) stays
    near ``accel``, below the drive's limit, so the response stays linear
    while the encoder position moves as many counts as possible. Each tone
    lasts ``max(periods / f, min_time)`` seconds after ``settle``. The
    default frequencies are incommensurate with the sampling so that the
    encoder's quantisation error averages out. Recorded: the applied command
    ``u`` and the encoder position ``ys`` at each sample.
    """
    freqs = np.array([1.13, 2.31, 4.73, 9.71, 19.3, 31.7, 49.3, 70.1, 97.3, 131.9, 163.7, 199.1])\
        if frequencies is None else np.asarray(frequencies, float)
    cols: dict[str, list] = {"f": [], "t": [], "u": [], "ys": []}
    rig = make_rig(params, seed, **options)
    for n, f in enumerate(freqs):
        rig.reset(seed=seed + n)
        w = 2 * math.pi * f
        U = min(speed, accel / (w * (1.0 + dt / T_guess)))
        total = settle + max(periods / f, min_time)
        for k in range(int(round(total / dt))):
            s = rig.sample()
            if s.t >= settle:
                cols["f"].append(f)
                cols["t"].append(s.t)
                cols["u"].append(float(s.slider_command[0]))
                cols["ys"].append(float(s.slider_position[0]))
            rig.step(_cmd(0.0, U * math.sin(w * (k + 1) * dt)), dt)
    return {k: np.asarray(v) for k, v in cols.items()}
