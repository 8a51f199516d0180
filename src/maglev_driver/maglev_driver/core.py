"""The driver's logic without ROS or sockets (pure; time is an argument).

:class:`DriverCore` takes datagrams (bytes, source address, local time) and
returns :class:`SampleSI` (what the node publishes as ``raw_sample``), and
turns commands in SI into command datagrams.  It owns the link accounting
(:class:`~maglev_driver.link.Link`), the board-status tracking (time-out trip,
re-enable handshake) and rate-limited log lines, which the node drains with
:meth:`DriverCore.drain_logs`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

from . import conversions as cv
from . import protocol as pr
from .config import DriverConfig
from .link import LOST, UP, WAITING, Link, RateLimiter

# RawSample.flags bits (maglev_msgs/RawSample.msg); checked against the message in the tests
FLAG_SATURATED_ADC = 1
FLAG_POLE_CONTACT = 2
FLAG_ON_SUPPORT = 4
FLAG_LINK_LOSS = 8
FLAG_LATE_COMMAND = 16

# diagnostic levels (diagnostic_msgs/DiagnosticStatus)
OK, WARN, ERROR = 0, 1, 2

DEBUG, INFO, WARNING, ERR = "debug", "info", "warn", "error"


@dataclass(frozen=True)
class SampleSI:
    """One accepted board sample in SI units (the content of a RawSample)."""

    seq: int
    board_time: float                  # s, board clock at t_k
    period: float                      # s, board sampling period
    current: float                     # A
    hall: Tuple[float, float, float, float]       # V
    slider_position: Tuple[float, float]          # m
    slider_velocity: Tuple[float, float]          # m/s, (2.1) from count differences
    coil_voltage: float                # V applied over [t_k, t_k+1)
    slider_command: Tuple[float, float]           # m/s applied over [t_k, t_k+1)
    enabled: bool
    flags: int                         # RawSample.FLAG_* bits
    board_flags: int                   # protocol S_* bits as received
    late: bool                         # arrived later than late_tolerance
    gap: int                           # samples lost just before this one
    resync: bool                       # first sample of a (re)started stream


@dataclass
class CommandCounters:
    sent: int = 0
    no_sample: int = 0          # a command before any sample: dropped
    future: int = 0             # answers a seq never received: dropped
    late: int = 0               # answers an older sample than the newest one (still sent)
    invalid: int = 0            # non-finite values: replaced by a disable command
    clamped: int = 0            # a limit or the DAC range clamped a value
    reenable_requests: int = 0


class DriverCore:
    """Datagrams <-> SI samples and commands, with link and board supervision."""

    def __init__(self, cfg: DriverConfig, start_time: float = 0.0):
        self.cfg = cfg
        self.link = Link(cfg.link_timeout, cfg.late_tolerance, cfg.stale_age, cfg.reorder_window)
        self.commands = CommandCounters()
        self.board_trips = 0
        self.board_tripped = False
        self.board_flags = 0
        self.board_rx_rejected = 0
        self.last_sample: Optional[SampleSI] = None
        self._start_time = start_time
        self._prev_counts: Optional[Tuple[int, int]] = None
        self._prev_seq: Optional[int] = None
        self._tx_count = 0
        self._reenable_left = 0
        self._reenable_sent = 0
        self._last_enable = False
        self._limiter = RateLimiter(cfg.log_interval)
        self._logs: List[Tuple[str, str]] = []
        self._diag_snapshot: Dict[str, int] = {}

    # -- configuration ----------------------------------------------------------
    def reconfigure(self, cfg: DriverConfig) -> None:
        """Apply a new configuration (network settings are read-only and ignored)."""
        self.cfg = cfg
        self.link.link_timeout = cfg.link_timeout
        self.link.late_tolerance = cfg.late_tolerance
        self.link.stale_age = cfg.stale_age
        self.link.reorder_window = cfg.reorder_window
        self._limiter.interval = cfg.log_interval

    # -- logging ------------------------------------------------------------------
    def _log(self, level: str, key: str, message: str, now: float) -> None:
        held = self._limiter.allow(key, now)
        if held is None:
            return
        if held:
            message += f" ({held} more since the last report)"
        self._logs.append((level, message))

    def drain_logs(self) -> List[Tuple[str, str]]:
        """(level, message) lines produced since the last call, already rate-limited."""
        logs, self._logs = self._logs, []
        return logs

    # -- samples --------------------------------------------------------------------
    def on_datagram(self, data: bytes, source: Tuple[str, int], now: float,
                    superseded: int = 0) -> Optional[SampleSI]:
        """Process one received datagram; returns the sample to publish or None.

        ``superseded``: board datagrams received before this one in the same drain and
        dropped undecoded (:meth:`maglev_driver.hardware.BoardLink.receive`): counted as
        received, as ``samples_superseded``, and not as lost in the seq gap they leave."""
        link = self.link
        for _ in range(superseded + 1):
            link.count_datagram()
        if tuple(source[:2]) != self.cfg.board_endpoint:
            link.reject("foreign_source")
            self._log(WARNING, "foreign_source",
                      f"dropped a datagram from {source[0]}:{source[1]} (board is "
                      f"{self.cfg.board_address}:{self.cfg.board_port})", now)
            return None
        try:
            pkt = pr.decode_sample(data)
        except pr.DecodeError as exc:
            link.reject(exc.reason)
            self._log(WARNING, exc.reason, f"rejected a board datagram ({len(data)} bytes): {exc}", now)
            return None
        timing = not (pkt.flags & pr.S_LOCKSTEP)
        board_time = pkt.board_time_ns * 1e-9
        previous_period = link.period
        verdict = link.classify(pkt.seq, board_time, now, timing=timing, superseded=superseded,
                                period=pkt.period_ns * 1e-9)
        if not verdict.ok:
            self._log(WARNING, verdict.kind,
                      f"dropped {verdict.kind} sample seq {pkt.seq} (last {link.last_seq}"
                      + (f", {verdict.latency * 1e3:.2f} ms behind" if verdict.kind == "stale" else "")
                      + ")", now)
            return None
        if verdict.resync:
            self._prev_counts = None
            if link.counters.resyncs:
                self._log(INFO, "resync", f"board stream resynchronised at seq {pkt.seq}", now)
        if verdict.gap:
            self._log(WARNING, "gap", f"{verdict.gap} sample(s) lost before seq {pkt.seq}", now)
        if verdict.kind == "late":
            self._log(WARNING, "late", f"sample seq {pkt.seq} {verdict.latency * 1e3:.2f} ms late", now)
        sample = self._convert(pkt, verdict.kind == "late", verdict.gap, verdict.resync)
        self._track_board(pkt, now, previous_period)
        self.last_sample = sample
        return sample

    def _convert(self, pkt: pr.SamplePacket, late: bool, gap: int, resync: bool) -> SampleSI:
        s, cal = self.cfg.scales, self.cfg.calibration
        period = pkt.period_ns * 1e-9
        if self._prev_counts is None or self._prev_seq is None or pkt.seq <= self._prev_seq:
            velocity = (0.0, 0.0)
        else:
            n = pkt.seq - self._prev_seq
            velocity = tuple(cv.slider_speed(cv.count_delta(c, p) / n, period, s)
                             for c, p in zip(pkt.encoder, self._prev_counts))
        self._prev_counts, self._prev_seq = pkt.encoder, pkt.seq
        flags = 0
        bf = pkt.flags
        if bf & pr.S_ADC_SATURATED or any(cv.adc_saturated(c) for c in pkt.adc):
            flags |= FLAG_SATURATED_ADC
        if bf & pr.S_SIM_POLE_CONTACT:
            flags |= FLAG_POLE_CONTACT
        if bf & pr.S_SIM_ON_SUPPORT:
            flags |= FLAG_ON_SUPPORT
        if bf & pr.S_TRIPPED:
            flags |= FLAG_LINK_LOSS
        if bf & pr.S_LATE_COMMAND:
            flags |= FLAG_LATE_COMMAND
        return SampleSI(
            seq=pkt.seq, board_time=pkt.board_time_ns * 1e-9, period=period,
            current=cv.current_from_code(pkt.adc[0], s, cal),
            hall=tuple(cv.hall_from_code(pkt.adc[1 + n], n, s, cal) for n in range(4)),
            slider_position=tuple(cv.slider_position(c, a, s, cal) for a, c in enumerate(pkt.encoder)),
            slider_velocity=velocity,
            coil_voltage=cv.coil_voltage_from_code(pkt.dac[0], s),
            slider_command=(cv.speed_from_code(pkt.dac[1], s), cv.speed_from_code(pkt.dac[2], s)),
            enabled=bool(bf & pr.S_ENABLED), flags=flags, board_flags=bf,
            late=late, gap=gap, resync=resync)

    def _track_board(self, pkt: pr.SamplePacket, now: float, previous_period: Optional[float]) -> None:
        tripped = bool(pkt.flags & pr.S_TRIPPED)
        if tripped and not self.board_tripped:
            self.board_trips += 1
            self._log(ERR, "board_trip", f"board command time-out at seq {pkt.seq}: coil at its safe "
                      "output, waiting for an explicit re-enable", now)
        elif self.board_tripped and not tripped:
            self._log(INFO, "board_reenabled", f"board re-enabled at seq {pkt.seq}", now)
        self.board_tripped = tripped
        if self._reenable_left and self._reenable_sent and not tripped:
            self._reenable_left = 0
        if pkt.rx_rejected != self.board_rx_rejected and pkt.flags & pr.S_CMD_REJECTED:
            self._log(WARNING, "board_rejected", f"board rejected command packets "
                      f"({pkt.rx_rejected} since its boot)", now)
        self.board_rx_rejected = pkt.rx_rejected
        self.board_flags = pkt.flags
        period = pkt.period_ns * 1e-9
        if previous_period != period and abs(period - self.cfg.period) > 1e-3 * self.cfg.period:
            self._log(WARNING, "period", f"board period {period * 1e3:.4f} ms differs from the "
                      f"configured {self.cfg.period * 1e3:.4f} ms", now)

    @property
    def board_period(self) -> Optional[float]:
        """s, the sampling period the board's last accepted sample reported (None before one)."""
        return self.link.period

    def poll(self, now: float) -> Optional[str]:
        """Call periodically: detects link loss (returns LOST once on the transition)."""
        event = self.link.poll(now)
        if event == LOST:
            self._log(ERR, "link_lost", f"no valid board sample for {self.cfg.link_timeout * 1e3:.1f} ms: "
                      "link lost", now)
        return event

    # -- commands -------------------------------------------------------------------
    def request_reenable(self) -> str:
        """Explicit re-enable: the next commands carry the re-enable bit."""
        self.commands.reenable_requests += 1
        self._reenable_left = self.cfg.reenable_attempts
        self._reenable_sent = 0
        if not self.board_tripped:
            return "board not tripped; re-enable bit sent anyway"
        return "re-enable requested"

    @property
    def reenable_pending(self) -> bool:
        return self._reenable_left > 0

    def command_datagram(self, seq: int, coil_voltage: float, slider_velocity: Sequence[float],
                         enable: bool, now: float) -> Optional[bytes]:
        """The command datagram answering sample ``seq``, or None when it must not be sent."""
        c = self.commands
        last = self.last_sample
        if last is None:
            c.no_sample += 1
            self._log(WARNING, "cmd_no_sample", "command before any board sample: dropped", now)
            return None
        if not (0 <= seq <= last.seq):
            c.future += 1
            self._log(WARNING, "cmd_future", f"command answers seq {seq}, newest sample is "
                      f"{last.seq}: dropped", now)
            return None
        if seq < last.seq:
            c.late += 1
        s = self.cfg.scales
        values = [coil_voltage] + list(slider_velocity)
        if len(values) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            c.invalid += 1
            self._log(ERR, "cmd_invalid", f"non-finite or malformed command for seq {seq}: "
                      "sent a disable instead", now)
            enable, values = False, [0.0, 0.0, 0.0]
        coil, k0 = cv.clamp(float(values[0]), self.cfg.coil_voltage_min, self.cfg.coil_voltage_max)
        vmax = self.cfg.slider_speed_max
        uy, k1 = cv.clamp(float(values[1]), -vmax, vmax)
        uz, k2 = cv.clamp(float(values[2]), -vmax, vmax)
        code_e, k3 = cv.coil_voltage_to_code(coil, s)
        code_y, k4 = cv.speed_to_code(uy, s)
        code_z, k5 = cv.speed_to_code(uz, s)
        if k0 or k1 or k2 or k3 or k4 or k5:
            c.clamped += 1
        if self.cfg.reenable_on_enable_edge and enable and not self._last_enable and self.board_tripped:
            self.request_reenable()
        self._last_enable = bool(enable)
        flags = pr.C_ENABLE if enable else 0
        if self._reenable_left > 0:
            flags |= pr.C_REENABLE
            self._reenable_left -= 1
            self._reenable_sent += 1
        pkt = pr.CommandPacket(seq=seq, tx_count=self._tx_count, flags=flags,
                               dac=(code_e, code_y, code_z))
        self._tx_count = (self._tx_count + 1) & pr.UINT32_MAX
        c.sent += 1
        return pr.encode_command(pkt)

    # -- diagnostics ----------------------------------------------------------------
    def counters(self) -> Dict[str, int]:
        lc, cc = self.link.counters, self.commands
        out = {
            "datagrams": lc.datagrams, "samples_accepted": lc.accepted, "samples_late": lc.late,
            "samples_stale": lc.stale, "samples_duplicate": lc.duplicates,
            "samples_out_of_order": lc.out_of_order, "gaps": lc.gaps, "samples_lost": lc.lost_samples,
            "samples_superseded": lc.superseded,
            "resyncs": lc.resyncs, "link_losses": lc.link_losses,
            "rejected_total": lc.rejected_total,
            "commands_sent": cc.sent, "commands_late": cc.late, "commands_dropped_no_sample": cc.no_sample,
            "commands_dropped_future": cc.future, "commands_invalid": cc.invalid,
            "commands_clamped": cc.clamped, "reenable_requests": cc.reenable_requests,
            "board_trips": self.board_trips, "board_rx_rejected": self.board_rx_rejected,
        }
        for reason in pr.REJECT_REASONS + ("foreign_source",):
            out[f"rejected_{reason}"] = lc.rejected.get(reason, 0)
        return out

    def diagnostics(self, now: float) -> Tuple[int, str, List[Tuple[str, str]]]:
        """(level, message, key/values) for /diagnostics; WARN counts what changed since the last call."""
        counters = self.counters()
        changed = {k: counters[k] - self._diag_snapshot.get(k, 0) for k in counters}
        self._diag_snapshot = counters
        link = self.link
        silence = link.silence(now)
        problems: List[str] = []
        level = OK
        if link.state == LOST:
            level, problems = ERROR, ["link lost"]
        elif link.state == WAITING:
            if now - self._start_time > self.cfg.link_timeout:
                level, problems = ERROR, ["no sample from the board yet"]
            else:
                level, problems = WARN, ["waiting for the board"]
        if self.board_tripped:
            level = ERROR
            problems.append("board command time-out: safe output until re-enable")
        warn_keys = ("gaps", "samples_late", "samples_stale", "samples_duplicate", "samples_out_of_order",
                     "rejected_total", "commands_late", "commands_invalid", "commands_clamped",
                     "commands_dropped_future", "board_rx_rejected", "resyncs")
        fresh = [f"{k} +{changed[k]}" for k in warn_keys if changed[k] > 0]
        if fresh:
            level = max(level, WARN)
            problems.append(", ".join(fresh))
        if self.board_period is not None and abs(self.board_period - self.cfg.period) > 1e-3 * self.cfg.period:
            level = max(level, WARN)
            problems.append("board period differs from the configured one")
        message = "; ".join(problems) if problems else "link up"
        values = [("link_state", link.state), ("last_seq", str(link.last_seq)),
                  ("silence_s", "n/a" if silence is None else f"{silence:.6f}"),
                  ("board_period_s", str(self.board_period)), ("board_flags", f"0x{self.board_flags:x}"),
                  ("board_tripped", str(self.board_tripped)), ("reenable_pending", str(self.reenable_pending))]
        values += [(k, str(v)) for k, v in counters.items()]
        return level, message, values

    @property
    def link_up(self) -> bool:
        return self.link.state == UP
