"""Emulated I/O board: the simulator behind the real board's UDP link.

It speaks docs/board_protocol.md exactly as the board does, so the driver's
code path (sockets, codec, conversions, supervision) runs for real:

- :class:`BoardCore` (pure, no sockets, time is an argument): the board's
  logic.  ``start()`` gives sample 0; ``receive(datagram, source, now)``
  takes command datagrams; ``tick(now)`` latches the newest valid command at
  the sample tick (docs/architecture.md, one-sample delay), advances the
  simulator one period and returns the next sample datagram.  It implements
  the command watchdog: no valid command for ``command_timeout`` -> coil to
  the safe output, sliders stopped, state TRIPPED until a command with the
  re-enable bit.
- :class:`BoardEmulator`: the UDP endpoint around it, in real time (a pacing
  thread on its own clock, which it keeps: a tick that the process ran late
  for steps the plant over the periods it passed and sends only the newest
  sample, ``skipped_ticks``, never a burst) or lockstep (each tick waits for the command
  answering the previous sample; deterministic).
- ``main()``: the ``board_emulator`` console entry point. In real time, SIGUSR1 prints
  the board's view of the window of samples since the previous SIGUSR1 (one
  line ``board_emulator: answers {json}``, :mod:`maglev_sim.answer_times`: each
  sample datagram's send to its answer's receipt) and starts a new window.
  ``--truth FILE`` shares each tick's ground truth and takes disturbances through a
  :mod:`maglev_sim.truth_tap` file that a watcher created (the demo), which the UDP
  link, like the real board's, cannot carry.

The backend is any object with the ``maglev_sim.rig.Rig`` API
(``reset()``, ``sample()``, ``truth()``, ``step(command, dt)``).
"""
from __future__ import annotations

import argparse
import functools
import select
import json
import os
import signal
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple, Optional, Tuple

from maglev_driver import conversions as cv
from maglev_driver import protocol as pr

from maglev_ros.run import RT_PRIORITY_ENV, promote_self
from maglev_ros.slack_gc import SlackCollector

from .answer_times import AnswerTimes

WAITING, RUN, TRIPPED = "waiting", "run", "tripped"

#: maglev_sim.rig Sample.flags bits (= RawSample FLAG_POLE_CONTACT, FLAG_ON_SUPPORT)
_SIM_POLE, _SIM_SUPPORT = 2, 4

#: Linux's SO_TIMESTAMPNS (a datagram's kernel receive time, CLOCK_REALTIME ns), if Python lacks it
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_TIMESPEC = struct.Struct("qq")

#: s, tolerance of time comparisons (board times are multiples of the period in float)
_TIME_EPS = 1e-9

REALTIME, LOCKSTEP = "realtime", "lockstep"

#: real time: a tick later than this many periods re-anchors the schedule (the process was
#: suspended); a later one by less steps the ticks it passed and sends the newest sample only
MAX_SKIP = 50

#: s, real time at SCHED_FIFO: the board thread sleeps until this long before each tick,
#: then polls its socket until the tick is due (a hardware board's timer does not wake
#: late; a sleep to the tick itself wakes 50-100 us late on this VM)
SPIN_MARGIN = 2.0e-4


@dataclass(frozen=True)
class BoardConfig:
    """config/board.yaml (defaults equal the file's values)."""

    address: str = "127.0.0.1"          # the board's own UDP endpoint
    port: int = 47002
    driver_address: str = "127.0.0.1"   # samples go there; commands accepted only from there
    driver_port: int = 47001
    period: float = 1e-3                # s, sampling period
    command_timeout: float = 0.05       # s without a valid command -> safe output (tripped)
    mode: str = REALTIME
    lockstep_wait: float = 0.5          # s (wall), lockstep: longest wait for the answer to a sample
    safe_coil_voltage: float = 0.0      # V, coil output when disabled or tripped
    plant_file: str = ""                # the simulated rig; "" = the installed plant.yaml
    seed: int = 0
    initial: str = "support"            # "support" (ball resting) or "levitating" (equilibrium)

    @property
    def period_ns(self) -> int:
        return int(round(self.period * 1e9))

    @functools.cached_property
    def scales(self) -> cv.Scales:
        """The rig's converter, amplifier and encoder scales: the plant file's ``scales`` section."""
        from maglev_model.params import load_params
        return load_params(self.plant_file or None).scales


def _get(section: Mapping[str, Any], key: str, default: Any) -> Any:
    return section.get(key, default) if isinstance(section, Mapping) else default


def config_from_dict(d: Mapping[str, Any]) -> BoardConfig:
    """Validated BoardConfig from the board.yaml mapping (absent keys keep defaults)."""
    from maglev_model.validation import (check_choice, check_int, check_mapping,
                                         check_nonnegative, check_positive, check_range,
                                         check_string, check_unknown_keys)
    d = check_mapping("board", d or {})
    check_unknown_keys(d, ("network", "timing", "safe_output", "simulation"), "board")
    b = BoardConfig()
    net = check_mapping("network", d.get("network", {}))
    check_unknown_keys(net, ("address", "port", "driver_address", "driver_port"), "network")
    tim = check_mapping("timing", d.get("timing", {}))
    check_unknown_keys(tim, ("period", "command_timeout", "mode", "lockstep_wait"), "timing")
    safe = check_mapping("safe_output", d.get("safe_output", {}))
    check_unknown_keys(safe, ("coil_voltage",), "safe_output")
    sim = check_mapping("simulation", d.get("simulation", {}))
    check_unknown_keys(sim, ("plant_file", "seed", "initial"), "simulation")
    cfg = BoardConfig(
        address=check_string("network.address", net.get("address", b.address)),
        port=check_int("network.port", net.get("port", b.port), 1, 65535),
        driver_address=check_string("network.driver_address", net.get("driver_address", b.driver_address)),
        driver_port=check_int("network.driver_port", net.get("driver_port", b.driver_port), 1, 65535),
        period=check_range("timing.period", tim.get("period", b.period), 1e-5, 0.1, "s"),
        command_timeout=check_positive("timing.command_timeout", tim.get("command_timeout", b.command_timeout), "s"),
        mode=check_choice("timing.mode", tim.get("mode", b.mode), (REALTIME, LOCKSTEP)),
        lockstep_wait=check_nonnegative("timing.lockstep_wait", tim.get("lockstep_wait", b.lockstep_wait), "s"),
        safe_coil_voltage=check_range("safe_output.coil_voltage", safe.get("coil_voltage", b.safe_coil_voltage),
                                      -100.0, 100.0, "V"),
        plant_file=check_string("simulation.plant_file", sim.get("plant_file", b.plant_file)),
        seed=check_int("simulation.seed", sim.get("seed", b.seed), 0),
        initial=check_choice("simulation.initial", sim.get("initial", b.initial), ("support", "levitating")),
    )
    if cfg.command_timeout < 2 * cfg.period:
        from maglev_model.validation import ParameterError
        raise ParameterError(f"timing.command_timeout = {cfg.command_timeout!r}: expected >= 2 * timing.period")
    return cfg


def load_config(path: Optional[str] = None) -> BoardConfig:
    """Load board.yaml (None/"" = the installed or repository copy)."""
    from maglev_model.params import config_path, load_yaml
    if not path:
        path = config_path("board.yaml", "maglev_sim")
    return config_from_dict(load_yaml(path, "board_config"))


class _Command(NamedTuple):
    """Stand-in with the fields of maglev_model.signals.Command (used if that is absent)."""

    coil_voltage: float
    slider_velocity: Tuple[float, float]
    enable: bool


try:
    from maglev_model.signals import Command as _SimCommand
except ImportError:  # pragma: no cover - older maglev_model
    _SimCommand = _Command


def _make_command(coil_voltage: float, slider_velocity: Tuple[float, float], enable: bool):
    """The simulator's Command (maglev_model.signals.Command)."""
    return _SimCommand(coil_voltage=coil_voltage, slider_velocity=tuple(slider_velocity), enable=enable)


def make_rig(cfg: BoardConfig):
    """The simulator backend described by ``cfg`` (plant file, seed, initial state).

    ``initial: levitating`` puts the ball at the equilibrium with the coil off:
    the board waits for its first command, which must come within a few periods.
    """
    from maglev_model.params import load_params
    from maglev_sim.options import SimOptions
    from maglev_sim.rig import Rig
    params = load_params(cfg.plant_file or None)
    rig = Rig(params, SimOptions(), cfg.seed)
    if cfg.initial == "levitating":
        from maglev_model.dynamics import equilibrium_state
        rig.reset(equilibrium_state(params))
    return rig


@dataclass
class BoardCounters:
    ticks: int = 0
    commands_accepted: int = 0
    commands_rejected: int = 0       # decode errors, foreign source, future or out-of-order seq
    late_ticks: int = 0              # ticks without a new command
    trips: int = 0
    reenables: int = 0
    adc_saturations: int = 0


def _tx_newer(a: int, b: int) -> bool:
    """True when u32 counter ``a`` is after ``b`` (serial-number arithmetic)."""
    return 0 < ((a - b) & 0xFFFFFFFF) < 0x80000000


class BoardCore:
    """The board's logic over a Rig-like backend (pure: no sockets, no clock)."""

    def __init__(self, cfg: BoardConfig, backend, lockstep: Optional[bool] = None):
        self.cfg = cfg
        self.rig = backend
        self.lockstep = (cfg.mode == LOCKSTEP) if lockstep is None else bool(lockstep)
        s = cfg.scales
        self._safe_dac = (cv.coil_voltage_to_code(cfg.safe_coil_voltage, s)[0], 0, 0)
        self.counters = BoardCounters()
        self.seq = 0
        self.state = WAITING
        self.dac = self._safe_dac               # latched over [t_k, t_k+1)
        self.enabled = False
        self.cmd_seq = pr.NO_COMMAND            # seq answered by the latched command
        self._held: Optional[pr.CommandPacket] = None     # command applied in RUN while no newer one
        self._pending: Optional[pr.CommandPacket] = None  # newest valid command since the last tick
        self._last_accepted: Optional[pr.CommandPacket] = None
        self._last_valid_time: Optional[float] = None
        self._reenable_seen = False
        self._rejected_since_tick = False
        self._tick_flags = 0

    @property
    def period(self) -> float:
        return self.cfg.period_ns * 1e-9

    @property
    def time(self) -> float:
        """Board time of the current sample t_k [s]."""
        return self.seq * self.period

    @property
    def driver_endpoint(self) -> Tuple[str, int]:
        return (self.cfg.driver_address, self.cfg.driver_port)

    def start(self) -> bytes:
        """Sample 0 (the backend must already be reset)."""
        return self._sample_datagram()

    # -- commands ----------------------------------------------------------------
    def receive(self, data: bytes, source: Tuple[str, int], now: Optional[float] = None) -> bool:
        """Take one datagram received at board time ``now`` (default t_k); True if accepted."""
        now = self.time if now is None else now
        if tuple(source[:2]) != self.driver_endpoint:
            return self._reject()
        try:
            cmd = pr.decode_command(data)
        except pr.DecodeError:
            return self._reject()
        if cmd.seq > self.seq:
            return self._reject()                    # answers a sample not taken yet
        last = self._last_accepted
        if last is not None and (cmd.seq < last.seq or
                                 (cmd.seq == last.seq and not _tx_newer(cmd.tx_count, last.tx_count))):
            return self._reject()                    # out of order or duplicate
        self._last_accepted = cmd
        self._pending = cmd
        self._last_valid_time = now
        if cmd.reenable:
            self._reenable_seen = True
        self.counters.commands_accepted += 1
        return True

    def _reject(self) -> bool:
        self.counters.commands_rejected += 1
        self._rejected_since_tick = True
        return False

    def answered(self) -> bool:
        """A command answering the current sample has arrived (lockstep's wait condition)."""
        return self._pending is not None and self._pending.seq == self.seq

    # -- the sample tick -------------------------------------------------------------
    def tick(self, now: Optional[float] = None, skip: int = 0) -> bytes:
        """Latch at t_{k+1}, advance the simulator over [t_k, t_k+1), return sample k+1.

        ``skip`` > 0 (real time, the board ran late by that many periods): first the
        ticks it passed, each latching and stepping as a tick does (the plant goes on
        under the held output, the command watchdog counts), without a sample; the
        sample returned is then k+1+skip, its flags those of every tick since the last
        sample sent."""
        n = int(skip)
        if n < 0:
            raise ValueError(f"skip = {skip!r}: expected an integer >= 0 (ticks passed)")
        for j in range(n):
            self._advance(None if now is None else now - (n - j) * self.period)
        self._advance(now)
        return self._sample_datagram()

    def _advance(self, now: Optional[float]) -> None:
        c = self.counters
        now = self.time + self.period if now is None else now
        pending, self._pending = self._pending, None
        flags = 0
        if pending is None or pending.seq != self.seq:
            flags |= pr.S_LATE_COMMAND
            c.late_ticks += 1
        reenable, self._reenable_seen = self._reenable_seen, False
        if self.state == WAITING and pending is not None:
            self.state = RUN
        if self.state == RUN and self._last_valid_time is not None \
                and now - self._last_valid_time > self.cfg.command_timeout + _TIME_EPS:
            self.state = TRIPPED
            self._held = None
            c.trips += 1
        elif self.state == TRIPPED and reenable and pending is not None:
            self.state = RUN
            flags |= pr.S_REENABLED
            c.reenables += 1
        cmd = None
        if self.state == RUN:
            cmd = pending if pending is not None else self._held
            self._held = cmd
        if cmd is not None and cmd.enable:
            self.dac, self.enabled = tuple(cmd.dac), True
        else:
            self.dac, self.enabled = self._safe_dac, False
        if pending is not None:
            self.cmd_seq = pending.seq
        if self._rejected_since_tick:
            flags |= pr.S_CMD_REJECTED
            self._rejected_since_tick = False
        self._tick_flags |= flags       # (cleared by the sample that reports them)
        s = self.cfg.scales
        command = _make_command(cv.coil_voltage_from_code(self.dac[0], s),
                                (cv.speed_from_code(self.dac[1], s), cv.speed_from_code(self.dac[2], s)),
                                self.enabled)
        self.rig.step(command, self.period)
        self.seq += 1
        c.ticks += 1

    def _sample_datagram(self) -> bytes:
        s = self.cfg.scales
        smp = self.rig.sample()
        codes = [cv.current_to_code(float(smp.current), s)]
        codes += [cv.hall_to_code(float(h), s) for h in smp.hall]
        saturated = any(k for _, k in codes)
        flags = self._tick_flags
        self._tick_flags = 0
        if saturated:
            flags |= pr.S_ADC_SATURATED
            self.counters.adc_saturations += 1
        if self.enabled:
            flags |= pr.S_ENABLED
        if self.state == TRIPPED:
            flags |= pr.S_TRIPPED
        if self.state == WAITING:
            flags |= pr.S_WAITING
        if self.lockstep:
            flags |= pr.S_LOCKSTEP
        sim_flags = getattr(smp, "flags", None)
        if sim_flags is None:                      # a backend without flags: ask its truth
            truth = self.rig.truth()
            sim_flags = (_SIM_POLE if truth.pole_contact else 0) | (_SIM_SUPPORT if truth.on_support else 0)
        if sim_flags & _SIM_POLE:
            flags |= pr.S_SIM_POLE_CONTACT
        if sim_flags & _SIM_SUPPORT:
            flags |= pr.S_SIM_ON_SUPPORT
        enc = tuple(cv.slider_position_to_counts(float(p), s) for p in smp.slider_position)
        c = self.counters
        pkt = pr.SamplePacket(seq=self.seq, board_time_ns=self.seq * self.cfg.period_ns,
                              period_ns=self.cfg.period_ns, flags=flags, encoder=enc,
                              cmd_seq=self.cmd_seq, rx_commands=c.commands_accepted & pr.UINT32_MAX,
                              rx_rejected=c.commands_rejected & pr.UINT32_MAX,
                              adc=tuple(k for k, _ in codes), dac=self.dac)
        return pr.encode_sample(pkt)


class BoardEmulator:
    """UDP endpoint of a BoardCore: real-time pacing or lockstep, in a thread or inline."""

    def __init__(self, cfg: BoardConfig, backend=None, lockstep: Optional[bool] = None):
        self.cfg = cfg
        self.core = BoardCore(cfg, make_rig(cfg) if backend is None else backend, lockstep)
        self._spin = False          # real time at SCHED_FIFO: poll the socket before each tick
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((cfg.address, cfg.port))
        self.sock.setblocking(False)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        except OSError:
            pass      # then the receipt is the time the board read the datagram
        self.stop_event = threading.Event()
        self.overruns = 0
        self.skipped_ticks = 0      # real time: ticks stepped but not sent (the board was late)
        #: real time: each sample's send and its answer's receipt (:meth:`answer_window`)
        self.answers = AnswerTimes(cfg.period_ns)
        self.answers_lock = threading.Lock()
        self._thread: Optional[threading.Thread] = None

    @property
    def endpoint(self) -> Tuple[str, int]:
        return self.sock.getsockname()

    def _send(self, datagram: bytes) -> None:
        try:
            self.sock.sendto(datagram, self.core.driver_endpoint)
        except OSError:
            pass   # nobody listening (ECONNREFUSED on loopback): the board keeps sampling

    def _drain(self, timeout: float, now_fn) -> None:
        """Receive commands until ``timeout`` (s, wall) passes; lockstep returns once answered.

        Whatever is queued is always read first, so a late tick never misses
        commands that did arrive in time.
        """
        deadline = time.monotonic() + max(0.0, timeout)
        while not self.stop_event.is_set():
            while True:
                try:
                    data, ancillary, _flags, src = self.sock.recvmsg(pr.RECV_BUFFER_SIZE,
                                                                     socket.CMSG_SPACE(_TIMESPEC.size))
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                if self.core.receive(data, src, now_fn()) and not self.core.lockstep:
                    self._note_answer(ancillary)
            if self.core.lockstep and self.core.answered():
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            wait = remaining - SPIN_MARGIN if self._spin else remaining
            if wait <= 0:
                continue            # real time, the tick is near: poll the socket until it is due
            try:
                select.select([self.sock], [], [], min(wait, 0.05))
            except (OSError, ValueError):
                return

    def _note_answer(self, ancillary) -> None:
        """The accepted command's receipt (kernel stamp, else now) for the sample it answers."""
        received = None
        for level, kind, data in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
                sec, nsec = _TIMESPEC.unpack_from(data)
                received = sec * 1_000_000_000 + nsec
        with self.answers_lock:
            self.answers.on_answer(self.core._last_accepted.seq, received or time.time_ns())

    def answer_window(self) -> dict:
        """The board's view of the samples since the previous call (:meth:`AnswerTimes.window`)."""
        with self.answers_lock:
            return self.answers.window()

    def run(self, duration: Optional[float] = None) -> None:
        """Run until stop() (or ``duration`` board seconds); blocking. In real time, at a
        real-time policy (the ``board_emulator`` process promotes all of its threads), it
        polls its socket before each tick."""
        core, dt = self.core, self.core.period
        # (polling without real-time priority buys no punctuality and costs the others)
        self._spin = not core.lockstep and os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
        self._send(core.start())
        end_seq = None if duration is None else int(round(duration / dt))
        if core.lockstep:
            answered = True
            while not self.stop_event.is_set() and (end_seq is None or core.seq < end_seq):
                self._drain(self.cfg.lockstep_wait if answered else dt, lambda: core.time)
                answered = core.answered()
                self._send(core.tick())
            return
        collector = SlackCollector()      # the cyclic collector after a send, not amid a tick
        collector.start()
        try:
            self._run_realtime(end_seq, collector)
        finally:
            collector.stop()

    def _run_realtime(self, end_seq: Optional[int], collector: SlackCollector) -> None:
        core, dt = self.core, self.core.period
        t0 = time.monotonic()
        wall = time.time_ns() - time.monotonic_ns()     # CLOCK_REALTIME - CLOCK_MONOTONIC
        while not self.stop_event.is_set() and (end_seq is None or core.seq < end_seq):
            deadline = t0 + (core.seq + 1) * dt
            self._drain(deadline - time.monotonic(), lambda: time.monotonic() - t0)
            woke = time.monotonic_ns()
            lag = woke * 1e-9 - deadline
            skip = 0
            if lag > dt:
                self.overruns += 1
                if lag > MAX_SKIP * dt:     # far behind (suspended): re-anchor
                    t0 += lag
                else:
                    # the board keeps its clock: the ticks it passed are stepped (the plant
                    # goes on under the held output) but not sent, the newest sample only
                    # is (no burst of samples that no answer can meet in time)
                    skip = int(lag // dt)
                    self.skipped_ticks += skip
                    deadline += skip * dt
            datagram = core.tick(now=(core.seq + 1 + skip) * dt, skip=skip)
            sent = time.time_ns()
            with self.answers_lock:
                self.answers.on_send(core.seq, int(deadline * 1e9) + wall, woke + wall, sent)
            self._send(datagram)
            collector.collect(int((deadline + dt - SPIN_MARGIN - time.monotonic()) * 1e9))

    def start_thread(self, duration: Optional[float] = None) -> threading.Thread:
        self._thread = threading.Thread(target=self.run, args=(duration,), name="board", daemon=True)
        self._thread.start()
        return self._thread

    def stop(self) -> None:
        self.stop_event.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self.sock.close()


def main(argv=None) -> int:
    """``board_emulator``: the simulated rig behind the board's UDP link."""
    ap = argparse.ArgumentParser(prog="board_emulator", description=main.__doc__)
    ap.add_argument("--config", default="", help="board.yaml (default: installed or repository copy)")
    ap.add_argument("--lockstep", action="store_true", help="wait for each answer (deterministic)")
    ap.add_argument("--realtime", action="store_true", help="pace on the wall clock (overrides the file)")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many board seconds")
    ap.add_argument("--port", type=int, default=None, help="override network.port")
    ap.add_argument("--driver-port", type=int, default=None, help="override network.driver_port")
    ap.add_argument("--command-timeout", type=float, default=None, help="override timing.command_timeout [s]")
    ap.add_argument("--initial", choices=("support", "levitating"), default=None)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--plant-file", default=None, metavar="FILE",
                    help="override simulation.plant_file (the simulated rig's plant)")
    ap.add_argument("--lockstep-wait", type=float, default=None, metavar="S",
                    help="override timing.lockstep_wait [s, wall]")
    ap.add_argument("--truth", default="", metavar="FILE",
                    help="share the ground truth and take disturbances through this "
                         "maglev_sim.truth_tap file (created by the watcher)")
    ap.add_argument("--rt-priority", type=int, default=None, metavar="P",
                    help=f"real time: SCHED_FIFO priority of the board thread, 0 = normal "
                         f"(default: ${RT_PRIORITY_ENV}, else 0)")
    args = ap.parse_args(argv)
    try:
        from maglev_model.params import config_path, load_yaml
        raw = load_yaml(args.config or config_path("board.yaml", "maglev_sim"), "board_config") or {}
        raw = dict(raw) if isinstance(raw, Mapping) else raw     # (else config_from_dict names it)
        for section, key, value in (
                ("network", "port", args.port), ("network", "driver_port", args.driver_port),
                ("timing", "command_timeout", args.command_timeout),
                ("timing", "lockstep_wait", args.lockstep_wait),
                ("timing", "mode", LOCKSTEP if args.lockstep else REALTIME if args.realtime else None),
                ("simulation", "initial", args.initial), ("simulation", "seed", args.seed),
                ("simulation", "plant_file", args.plant_file)):
            if value is not None and isinstance(raw, dict) and isinstance(raw.get(section, {}), Mapping):
                raw[section] = {**raw.get(section, {}), key: value}
        cfg = config_from_dict(raw)         # the overrides checked as the file's values are
        backend = None
        if args.truth:
            from .truth_tap import TruthStore, TruthTap
            backend = TruthTap(make_rig(cfg), TruthStore.open(args.truth))
        emu = BoardEmulator(cfg, backend=backend)
    except (ValueError, TypeError, OSError) as exc:
        print(f"board_emulator: error: {exc}", file=sys.stderr)
        return 1

    window_asked = threading.Event()

    def _on_signal(signum, _frame):
        emu.stop_event.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGUSR1, lambda _s, _f: window_asked.set())
    host, port = emu.endpoint
    print(f"board_emulator: listening on {host}:{port}, sending to {cfg.driver_address}:{cfg.driver_port}, "
          f"period {cfg.period * 1e3:g} ms, {cfg.mode}, command time-out {cfg.command_timeout * 1e3:g} ms",
          flush=True)
    if cfg.mode == REALTIME:
        # every thread (this one too: a thread at normal priority holding the GIL or the
        # answers' lock would hold the board thread), before the board thread starts
        _changed, note = promote_self(args.rt_priority)
        if note:
            print(f"board_emulator: {note}", flush=True)
    thread = emu.start_thread(args.duration)
    last_state = None
    try:
        while thread.is_alive() and not emu.stop_event.is_set():
            thread.join(timeout=0.1)
            core = emu.core
            if window_asked.is_set():
                window_asked.clear()
                print("board_emulator: answers " + json.dumps(emu.answer_window()), flush=True)
            if core.state != last_state:
                last_state = core.state
                print(f"board_emulator: state {core.state} at seq {core.seq}", flush=True)
    finally:
        emu.stop()
        c = emu.core.counters
        print(f"board_emulator: stopped at seq {emu.core.seq}: {c.commands_accepted} commands, "
              f"{c.commands_rejected} rejected, {c.trips} trips, {emu.overruns} overruns, "
              f"{emu.skipped_ticks} skipped ticks", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
