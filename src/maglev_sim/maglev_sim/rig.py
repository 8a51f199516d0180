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
from maglev_model.validation import ParameterError, check_choice, check_int

from . import kernel as K
from .engine import Engine, EngineEvents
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
        self.engine = Engine(params, self.options)
        self._applied = np.zeros(3)
        self._enabled = False
        self._filter_h = None
        self._sample: Sample | None = None
        self.reset()

    # --- configuration ---------------------------------------------------------------
    def configure(self, options: SimOptions) -> None:
        """Change options at run time (state, time and noise stream are kept)."""
        self.options = options
        self.engine.configure(options)
        self.engine.resistance = self._resistance()
        self.sensors.configure(options)
        self._prepare_filter(self.engine.substeps(self.period)[1])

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

    def schedule_force(self, kind: str, force, start: float, duration: float) -> None:
        """Schedule an external force on the ball (N, x down), SPEC section 7.

        ``kind``: ``"impulse"`` (rectangular pulse of ``duration`` s),
        ``"step"`` (``duration`` 0 = forever) or ``"clear"``. ``start`` (s, sim
        time); a negative start means now.
        """
        if isinstance(kind, (int, np.integer)) and not isinstance(kind, bool):
            kind = ("impulse", "step", "clear")[check_int("kind", kind, 0, 2)]
        start = self.t if start is not None and start < 0.0 else start
        self.engine.forces.add(kind, force, start, duration)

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
        self.t = 0.0
        self.seq = 0
        self.period = 1.0e-3
        self.missing_commands = 0
        self.invalid_commands = 0
        self._late = False
        self._applied[:] = 0.0
        self._enabled = False
        self.engine.forces.clear()
        self.engine.reset(state)
        noise_seq, pwm_seq = np.random.SeedSequence(self.seed).spawn(2)
        self.sensors = SensorChain(self.options, np.random.default_rng(noise_seq),
                                   np.random.default_rng(pwm_seq))
        self.theta_hall = self.theta_r = self.options.thermal_initial
        self.engine.resistance = self._resistance()
        self.hall_drift = np.asarray(self.options.hall_drift) * self.theta_hall
        s = self.engine.state
        self.sensors.reset_encoders(s[7], s[9])
        if command is not None:
            self._latch(command)
            self.missing_commands = 0
        elif self.options.amplifier_mode == "current":
            s[6] = 0.0
        self._prepare_filter(self.engine.substeps(self.period)[1], settle=True)
        self._ana = np.zeros(5)
        self._analog_now(self._ana)
        if self.options.anti_alias_filter:
            self._ana[:] = self._fu  # settled filter: output = input
        self._make_sample(1.0)

    def _resistance(self) -> float:
        return self.engine.R0 + self.options.resistance_drift * self.theta_r

    def _analog_now(self, out) -> None:
        sc = np.zeros(4)
        self.engine.k.analog_channels(self.engine.state, self.engine.hall_kind, self.engine.hc,
                                      self.hall_drift, sc, out)

    def _prepare_filter(self, h: float, settle: bool = False) -> None:
        """Discretise G5 for the substep ``h`` (cached) and, if ``settle``, start it settled."""
        if self._filter_h != h:
            self._phi, self._ga, self._gb, self._cf, self._xunit = g5_discretise(h)
            self._filter_h = h
        if settle or not hasattr(self, "_fx"):
            self._fu = np.zeros(5)
            self._analog_now(self._fu)
            self._fx = np.outer(self._fu, self._xunit)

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
        dt : control period (s), > 0; split into RK4 substeps of about
            ``internal_step``.
        """
        if not dt > 0.0:
            raise ParameterError(f"dt = {dt!r}: expected a finite value > 0 (s)")
        eng = self.engine
        n, h = eng.substeps(dt)
        if h != self._filter_h:
            self._prepare_filter(h)
        opt = self.options
        stats = eng.advance(self._applied, self.t, dt,
                            (self.hall_drift, opt.anti_alias_filter, self._phi, self._ga, self._gb,
                             self._cf, self._fx, self._fu, self._ana))
        # thermal states (first order, exact over the period)
        if opt.thermal_drive == "power":
            drive = stats[0] / self.params.plant.I_eq ** 2
        else:
            drive = 1.0
        self.theta_hall += (drive - self.theta_hall) * -math.expm1(-dt / opt.hall_drift_tau)
        self.theta_r += (drive - self.theta_r) * -math.expm1(-dt / opt.resistance_drift_tau)
        eng.resistance = eng.R0 + opt.resistance_drift * self.theta_r
        self.hall_drift = np.multiply(opt.hall_drift, self.theta_hall)
        self.t = (self.seq + 1) * dt if dt == self.period else self.t + dt
        self.seq += 1
        self.period = dt
        self._latch(command)
        eng.forces.prune(self.t)
        self._make_sample(dt)

    def _latch(self, command) -> None:
        opt = self.options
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
            self._applied[0] = min(max(e, lo), hi)
            self._applied[1] = min(max(uy, -vmax), vmax)
            self._applied[2] = min(max(uz, -vmax), vmax)
        else:
            self._applied[:] = 0.0
        self._enabled = enable
        if opt.amplifier_mode == "current":
            i_ref = self._applied[0] / self.engine.R0
            lim = opt.current_limit
            self.engine.state[6] = min(max(i_ref, -lim), lim)

    def _make_sample(self, dt: float) -> None:
        sens = self.sensors
        sens.advance_carrier(dt) if self.seq > 0 else None
        s = self.engine.state
        flags = self.engine.k.sense(
            self._ana, s, sens.noise_row(), sens.sigma, sens.pwm_amp, sens.pwm_gain,
            sens.pwm_shift, sens.pwm_phase, sens.pwm_theta, self.options.pwm_full_speed,
            sens.faults, sens.stuck, sens.adc_lsb, sens.adc_gain, sens.adc_max_code, sens.enc_q,
            dt, sens.counts, sens.meas, sens.enc)
        mode = self.engine.mode
        if mode[K.M_POLE]:
            flags |= FLAG_POLE_CONTACT
        if mode[K.M_ON_SUPPORT]:
            flags |= FLAG_ON_SUPPORT
        if self._late:
            flags |= FLAG_LATE_COMMAND
        meas, enc, a = sens.meas, sens.enc, self._applied
        self._sample = Sample(self.seq, self.t, dt, float(meas[0]), meas[1:5].copy(),
                              enc[0:2].copy(), enc[2:4].copy(), float(a[0]), a[1:3].copy(),
                              self._enabled, int(flags))

    # --- outputs ------------------------------------------------------------------------------
    def sample(self) -> Sample:
        """The sample taken at the present tick ``t_k`` (the same object until the next step)."""
        return self._sample

    def truth(self) -> Truth:
        """The true state at the present tick (a copy)."""
        eng = self.engine
        force = eng.forces.at(self.t)
        return Truth(self.seq, self.t, eng.state.copy(), force, np.array(self.hall_drift, dtype=float),
                     eng.resistance, eng.pole_contact, eng.on_support, self.faults())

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
    def state(self) -> np.ndarray:
        """The true 11-state (a view: do not modify)."""
        return self.engine.state
