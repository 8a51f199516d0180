"""The simulated rig: engine + actuators + sensors, one control period at a time (pure).

Timing (docs/architecture.md): samples are taken at ``t_k = k dt``; the
command answering sample k (computed from it) is latched at the next tick and
held over ``[t_{k+1}, t_{k+2})``. :meth:`Rig.step` integrates ``[t_k, t_k + dt)``
with the command latched at ``t_k`` and then latches the command it is given
(the answer to sample k) for the next period; every :class:`Sample` reports
the input actually applied over ``[t_k, t_{k+1})``.

Actuators: coil voltage clipped to the amplifier range (or an ideal current
source, ``amplifier_mode: current``), coil current limit, slider speed limit
(command), acceleration limit and travel stops (engine). ``enable = False``
is the safe output: 0 V and slider commands 0.

Sensors: Hall model (3.16) or (6.1), first-order thermal drift of the Hall
voltages and of the coil resistance, PWM interference of the slider drives
(aliased by the sampling), optional anti-alias filter G5 (6.8), white noise,
A/D resolution and range, encoders (2.1), sensor faults.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from maglev_model.params import ModelParams
from maglev_model.validation import ParameterError, check_choice, check_int, check_range

from . import kernel as K
from .engine import FORCE_KINDS, Engine, EngineEvents
from .options import CHANNELS, FAULT_MODES, SimOptions
from .sensors import SensorChain, g5_discretise

__all__ = [
    "FLAG_SATURATED_ADC",
    "FLAG_POLE_CONTACT",
    "FLAG_ON_SUPPORT",
    "FLAG_LINK_LOSS",
    "FLAG_LATE_COMMAND",
    "Rig",
    "Sample",
    "Truth",
]

# RawSample flag bits (maglev_msgs/RawSample FLAG_*; a node test checks they agree)
FLAG_SATURATED_ADC = 1
FLAG_POLE_CONTACT = 2
FLAG_ON_SUPPORT = 4
FLAG_LINK_LOSS = 8
FLAG_LATE_COMMAND = 16


@dataclass(slots=True)
class Sample:
    """One board sample at ``t`` (fields as maglev_msgs/RawSample, SI units).

    ``coil_voltage`` (V) and ``slider_command`` (m/s) are the inputs applied
    over ``[t, t + period)``.
    """

    seq: int
    t: float
    period: float
    current: float
    hall: np.ndarray
    slider_position: np.ndarray
    slider_velocity: np.ndarray
    coil_voltage: float
    slider_command: np.ndarray
    enabled: bool
    flags: int


@dataclass(slots=True)
class Truth:
    """The simulator's true state at a sample tick (fields as maglev_msgs/GroundTruth)."""

    seq: int
    t: float
    state: np.ndarray
    force: np.ndarray
    hall_drift: np.ndarray
    resistance: float
    pole_contact: bool
    on_support: bool
    faults: list = field(default_factory=list)


class Rig:
    """Simulated levitation rig (see the module docstring).

    Parameters
    ----------
    params : ModelParams (``maglev_model.params.load_params``).
    options : SimOptions, default ``SimOptions()``.
    seed : int, seed of the measurement noise and PWM phases (a run is a
        deterministic function of seed, options and commands).
    """

    def __init__(self, params: ModelParams, options: SimOptions | None = None, seed: int = 0):
        self.params = params
        self.options = SimOptions() if options is None else options
        self.seed = check_int("seed", seed, 0)
        self.b = K.Buffers()
        self.engine = Engine(params, self.options, self.b)
        self._filter_h = None
        self._sample: Sample | None = None
        sc = self.b.scalars
        sc[K.S_IEQ2] = params.plant.I_eq ** 2
        self._step_cache = (None, 0, 0.0)
        self._fb, self._ib = self.b.fb, self.b.ib
        self._forces = self.engine.forces
        self._out = self.b.fb[K.F_MEAS[0]:K.F_U[1]]
        self.reset()

    # --- configuration ---------------------------------------------------------------
    def configure(self, options: SimOptions) -> None:
        """Change options at run time (state, time, thermal states and noise stream are kept)."""
        self.options = options
        self.engine.configure(options)
        self._configure_thermal(options)
        self.sensors.configure(options)
        self._step_cache = (None, 0, 0.0)
        self._prepare_filter(self.engine.substeps(self.period)[1])

    def _configure_thermal(self, options: SimOptions) -> None:
        sc = self.b.scalars
        sc[K.S_TAU_H] = options.hall_drift_tau
        sc[K.S_TAU_R] = options.resistance_drift_tau
        sc[K.S_R0] = self.engine.R0
        sc[K.S_R_DRIFT] = options.resistance_drift
        sc[K.S_THERMAL_POWER] = 1.0 if options.thermal_drive == "power" else 0.0
        self.b.drift_size[:] = options.hall_drift
        self.b.drift[:] = self.b.drift_size * sc[K.S_THETA_H]
        self.engine.resistance = self.engine.R0 + options.resistance_drift * sc[K.S_THETA_R]

    def set_sensor_fault(self, channel: str, mode: str) -> None:
        """Inject (or clear with ``"none"``) a sensor fault.

        ``channel``: one of ``current, h1, h2, h3, h4``; ``mode``: ``none``,
        ``stuck`` (holds the latest sample), ``saturated`` (A/D full scale),
        ``open`` (reads ~0). Takes effect from the next sample.
        """
        check_choice("channel", channel, CHANNELS)
        check_choice("mode", mode, FAULT_MODES)
        self.options = self.options.replace(**{"fault_" + channel: mode})
        self.sensors.set_fault(channel, mode)

    def schedule_force(self, kind, force, start: float, duration: float) -> None:
        """Schedule an external force on the ball (N, x down), SPEC section 7.

        ``kind``: ``"impulse"`` (rectangular pulse of ``duration`` s),
        ``"step"`` (``duration`` 0 = forever) or ``"clear"``, or the
        InjectDisturbance KIND_* number (0, 1, 2). ``start``: sim time (s); a
        negative start means now. Raises ``ParameterError`` on bad values.
        """
        if isinstance(kind, (int, np.integer)) and not isinstance(kind, bool):
            kind = FORCE_KINDS[check_int("kind", kind, 0, 2)]
        if kind != "clear" and isinstance(start, (int, float)) and start < 0.0:
            start = self.t
        self.engine.forces.add(kind, force, start, duration)

    def request_force(self, kind, force, start_time: float, duration: float,
                      offset: float = 0.0) -> None:
        """Schedule a force that a client asked for from outside the loop
        (``sim/inject_disturbance``, the board emulator's truth file).

        As :meth:`schedule_force`, with ``start_time`` on the caller's clock, whose
        time is ``offset + t`` (s): a start the rig has passed is refused
        (``ParameterError`` naming ``start_time``), since the force would never act
        (the request came too late); a negative one means now.
        """
        if isinstance(kind, (int, np.integer)) and not isinstance(kind, bool):
            kind = FORCE_KINDS[check_int("kind", kind, 0, 2)]
        start_time = float(start_time)
        if start_time >= 0.0 and kind != "clear":
            check_range("start_time", start_time, low=offset + self.t, unit="s")
        self.schedule_force(kind, force, start_time - offset if start_time >= 0.0 else -1.0, duration)

    # --- state ----------------------------------------------------------------------------
    def reset(self, state=None, seed: int | None = None, command=None) -> None:
        """Restart at ``t = 0``, ``seq = 0``.

        Parameters
        ----------
        state : 11-state (see :mod:`maglev_model.signals`), default the ball
            resting on the support with the coil off.
        seed : noise seed, default the constructor's (a reset replays the same noise).
        command : the command latched for the first period ``[0, dt)`` (default
            the safe output), e.g. ``Command(E1, [0, 0], True)`` to start levitating
            at the equilibrium.

        Scheduled forces are cleared and the thermal states set to
        ``thermal_initial``.
        """
        if seed is not None:
            self.seed = check_int("seed", seed, 0)
        b = self.b
        self.t = 0.0
        self.seq = 0
        self.period = 1.0e-3
        self.missing_commands = 0
        self.invalid_commands = 0
        self._late = False
        b.u[:] = 0.0
        self._enabled = False
        self.engine.forces.clear()
        self.engine.reset(state)
        sc = b.scalars
        sc[K.S_THETA_H] = sc[K.S_THETA_R] = self.options.thermal_initial
        self._configure_thermal(self.options)
        noise_seq, pwm_seq = np.random.SeedSequence(self.seed).spawn(2)
        self.sensors = SensorChain(self.params.scales, self.options, np.random.default_rng(noise_seq),
                                   np.random.default_rng(pwm_seq), b)
        self._noise_row = self.sensors.noise_row
        s = self.engine.state
        self.sensors.reset_encoders(s[7], s[9])
        if command is not None:
            self._latch(command)
        elif self.options.amplifier_mode == "current":
            s[6] = 0.0
        self._prepare_filter(self.engine.substeps(self.period)[1], settle=True)
        self._analog_now(b.ana)
        self._take_sample()
        self.missing_commands = 0

    def _analog_now(self, out) -> None:
        self.engine.k.analog_channels(self.engine.state, self.engine.hall_kind, self.b.hc,
                                      self.b.drift, np.zeros(4), out)

    def _prepare_filter(self, h: float, settle: bool = False) -> None:
        """Discretise G5 for the substep ``h`` (cached) and, if ``settle``, start it settled."""
        b = self.b
        if self._filter_h != h:
            phi, ga, gb, cf, self._xunit = g5_discretise(h)
            b.phi[:], b.ga[:], b.gb[:], b.cf[:] = phi, ga, gb, cf
            self._filter_h = h
        if settle:
            self._analog_now(b.fu)
            b.fx[:] = np.outer(b.fu, self._xunit)

    # --- the loop -----------------------------------------------------------------------------
    def step(self, command, dt: float) -> None:
        """Advance one control period.

        Integrates ``[t_k, t_k + dt)`` with the command latched at ``t_k``, then
        latches ``command`` (the answer to sample k) for ``[t_{k+1}, t_{k+2})``
        and takes sample k+1.

        Parameters
        ----------
        command : object with ``coil_voltage`` (V, absolute), ``slider_velocity``
            ([uy, uz] m/s) and ``enable`` (bool), e.g.
            ``maglev_model.signals.Command``; ``None`` when no answer arrived in
            time: the last command is held, the miss counted and the next sample
            flagged ``FLAG_LATE_COMMAND``.
        dt : control period (s), > 0; split into ``round(dt / internal_step)``
            equal RK4 substeps.
        """
        cached_dt, n, h = self._step_cache
        if dt != cached_dt:
            if not dt > 0.0:
                raise ParameterError(f"dt = {dt!r}: expected a finite value > 0 (s)")
            n, h = self.engine.substeps(dt)
            self._step_cache = (dt, n, h)
            if h != self._filter_h:
                self._prepare_filter(h)
        forces = self._forces
        rows = forces.rows
        flags = self._period(self._fb, self._ib, rows, len(rows), self._noise_row(), self.t, h, dt, n)
        self.seq += 1
        self.t = self.seq * dt if dt == self.period else self.t + dt
        self.period = dt
        self._latch(command)
        if len(rows):
            forces.prune(self.t)
        self._flags = flags | FLAG_LATE_COMMAND if self._late else flags
        self._sample = None

    @property
    def _period(self):
        return self.engine.k.period

    def _latch(self, command) -> None:
        opt = self.options
        u = self.b.u
        if command is None:
            self.missing_commands += 1
            self._late = True
            return
        self._late = False
        enable = bool(command.enable)
        e = float(command.coil_voltage)
        sv = command.slider_velocity
        uy, uz = float(sv[0]), float(sv[1])
        if not (math.isfinite(e) and math.isfinite(uy) and math.isfinite(uz)):
            self.invalid_commands += 1
            enable = False
        if enable:
            lo, hi = opt.coil_voltage_limits
            vmax = opt.slider_speed_limit
            u[0] = lo if e < lo else (hi if e > hi else e)
            u[1] = -vmax if uy < -vmax else (vmax if uy > vmax else uy)
            u[2] = -vmax if uz < -vmax else (vmax if uz > vmax else uz)
        else:
            u[:] = 0.0
        self._enabled = enable
        if opt.amplifier_mode == "current":
            i_ref = u[0] / self.engine.R0
            lim = opt.current_limit
            self.engine.state[6] = min(max(i_ref, -lim), lim)

    def _take_sample(self) -> None:
        """Sample the present state without advancing (at reset)."""
        rows = self._forces.rows
        flags = self._period(self._fb, self._ib, rows, len(rows), self._noise_row(), self.t, 0.0,
                             self.period, 0)
        self._flags = flags | FLAG_LATE_COMMAND if self._late else flags
        self._sample = None

    # --- outputs ------------------------------------------------------------------------------
    def sample(self) -> Sample:
        """The sample taken at the present tick ``t_k`` (the same object until the next step)."""
        smp = self._sample
        if smp is None:
            v = self._out.copy()  # meas (5), enc (4), u (3): contiguous in the buffer
            smp = self._sample = Sample(
                self.seq, self.t, self.period, float(v[0]), v[1:5], v[5:7], v[7:9], float(v[9]),
                v[10:12], self._enabled, self._flags)
        return smp

    def truth(self, with_faults: bool = True) -> Truth:
        """The true state at the present tick (a copy); ``faults`` empty unless ``with_faults``."""
        eng = self.engine
        return Truth(self.seq, self.t, eng.state.copy(), eng.forces.at(self.t),
                     self.b.drift.copy(), eng.resistance, eng.pole_contact, eng.on_support,
                     self.faults() if with_faults else [])

    @property
    def hall_drift(self) -> np.ndarray:
        """Thermal drift presently added to h1..h4 (V)."""
        return self.b.drift.copy()

    @property
    def thermal_state(self) -> tuple[float, float]:
        """(Hall, coil) thermal states, 0 cold, 1 settled at the levitation loss."""
        sc = self.b.scalars
        return float(sc[K.S_THETA_H]), float(sc[K.S_THETA_R])

    def faults(self) -> list[str]:
        """Active faults and fault events, human readable."""
        out = []
        ev = self.engine.events()
        if self.engine.pole_contact:
            out.append("pole contact: the ball sticks to the pole face")
        elif ev.pole_contacts:
            out.append(f"pole contact occurred ({ev.pole_contacts}x since reset)")
        for name, mode in self.options.faults.items():
            if mode != "none":
                out.append(f"sensor {name}: {mode}")
        if ev.travel_stops_y or ev.travel_stops_z:
            out.append("slider hit a travel stop")
        return out

    def events(self) -> EngineEvents:
        """Engine event counters since reset (pole contacts, landings, travel stops)."""
        return self.engine.events()

    @property
    def current_limited(self) -> bool:
        """The amplifier current limit acted during the last period."""
        return bool(self.b.mode[K.M_CURRENT_LIMITED])

    @property
    def state(self) -> np.ndarray:
        """The true 11-state (a view: do not modify)."""
        return self.engine.state


