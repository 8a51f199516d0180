"""Link accounting of the board sample stream (pure; time is an argument).

:class:`Link` classifies each decoded sample by its sequence number and its
age, and tracks whether the link is up:

- ``accept``: next sample (``gap`` > 0 when samples were lost in between);
- ``late``: accepted, but it arrived more than ``late_tolerance`` after the
  earliest arrival seen for its board time (transport latency above the floor);
- ``stale``: older than ``stale_age`` -- rejected (a command answering it
  would come far too late);
- ``duplicate`` (same seq) and ``out_of_order`` (older seq) -- rejected;
- a seq more than ``reorder_window`` *below* the last one, or any seq after
  the link was lost, is taken as a board restart: the stream resynchronises.

Link loss: no accepted sample for ``link_timeout`` seconds (``poll(now)``).
Board and local clocks are related through the minimum observed offset
``now - board_time``, which may creep by ``drift`` (s/s) to follow clock drift.
When the board's clock is simulated (lockstep), ``timing=False`` disables the
late/stale checks; ordering and link loss still apply.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Optional

WAITING = "waiting"   # no sample yet
UP = "up"
LOST = "lost"

VERDICTS = ("accept", "late", "stale", "duplicate", "out_of_order")


@dataclass
class LinkCounters:
    """Monotonic counters since start (reported in /diagnostics)."""

    datagrams: int = 0          # everything that reached the socket
    accepted: int = 0           # published samples (incl. late ones)
    late: int = 0
    stale: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    gaps: int = 0               # gap events
    lost_samples: int = 0       # samples missing in those gaps (never received)
    superseded: int = 0         # samples received but dropped undecoded for a newer one
    resyncs: int = 0            # stream restarts (board reset or after link loss)
    link_losses: int = 0
    rejected: Dict[str, int] = field(default_factory=dict)   # decode/source rejections by reason

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


@dataclass(frozen=True)
class Verdict:
    kind: str                   # one of VERDICTS
    gap: int = 0                # samples missing before this one
    resync: bool = False
    latency: float = 0.0        # s, arrival delay above the floor (0 without timing)

    @property
    def ok(self) -> bool:
        return self.kind in ("accept", "late")


class Link:
    """Sequence/age/link-loss state machine of one board stream."""

    def __init__(self, link_timeout: float = 0.02, late_tolerance: float = 5e-4,
                 stale_age: float = 0.01, reorder_window: int = 64, drift: float = 1e-4):
        if not (0 < late_tolerance <= stale_age):
            raise ValueError(f"late_tolerance = {late_tolerance}, stale_age = {stale_age}: "
                             "expected 0 < late_tolerance <= stale_age")
        if link_timeout <= 0 or reorder_window < 1 or drift < 0:
            raise ValueError("link_timeout > 0, reorder_window >= 1, drift >= 0 expected")
        self.link_timeout = float(link_timeout)
        self.late_tolerance = float(late_tolerance)
        self.stale_age = float(stale_age)
        self.reorder_window = int(reorder_window)
        self.drift = float(drift)
        self.counters = LinkCounters()
        self.state = WAITING
        self.last_seq: Optional[int] = None
        self.last_board_time: Optional[float] = None
        self.last_accept_time: Optional[float] = None
        self.period: Optional[float] = None       # s, as the last accepted sample reported it
        self._offset_floor: Optional[float] = None
        self._floor_time: Optional[float] = None

    # -- datagrams that never became samples ---------------------------------
    def count_datagram(self) -> None:
        self.counters.datagrams += 1

    def reject(self, reason: str) -> None:
        """Count a datagram rejected before sequencing (decode error, foreign source)."""
        self.counters.rejected[reason] = self.counters.rejected.get(reason, 0) + 1

    # -- samples -----------------------------------------------------------------
    def classify(self, seq: int, board_time: float, now: float, timing: bool = True,
                 superseded: int = 0, period: float = 0.0) -> Verdict:
        """Classify one decoded sample received at local time ``now`` [s] and update state.

        ``superseded``: datagrams received before this one in the same drain and dropped
        undecoded (the host was late); they fill the seq gap before it first, so only what
        is left of the gap counts as ``lost_samples`` (never received). ``period``: the
        board's sampling period [s] that the sample reports (for :meth:`next_due`)."""
        c = self.counters
        resync = self.last_seq is None or self.state != UP
        gap = 0
        if not resync:
            if seq == self.last_seq:
                c.duplicates += 1
                return Verdict("duplicate")
            if seq < self.last_seq:
                if self.last_seq - seq <= self.reorder_window:
                    c.out_of_order += 1
                    return Verdict("out_of_order")
                resync = True            # far behind: the board restarted
            else:
                gap = max(0, seq - self.last_seq - 1 - superseded)
        c.superseded += superseded
        latency = 0.0
        kind = "accept"
        if timing:
            offset = now - board_time
            if resync or self._offset_floor is None or self._floor_time is None:
                self._offset_floor, self._floor_time = offset, now
            else:
                floor = self._offset_floor + self.drift * max(0.0, now - self._floor_time)
                if offset <= floor:
                    self._offset_floor, self._floor_time = offset, now
                    floor = offset
                latency = offset - floor
                if latency > self.stale_age:
                    c.stale += 1
                    return Verdict("stale", latency=latency)
                if latency > self.late_tolerance:
                    kind = "late"
        else:
            self._offset_floor = self._floor_time = None
        if resync and self.last_seq is not None:
            c.resyncs += 1
        if gap > 0:
            c.gaps += 1
            c.lost_samples += gap
        if kind == "late":
            c.late += 1
        c.accepted += 1
        self.last_seq = seq
        self.last_board_time = board_time
        self.last_accept_time = now
        self.period = period if period > 0 else self.period
        self.state = UP
        return Verdict(kind, gap=gap, resync=resync, latency=latency)

    def next_due(self) -> Optional[float]:
        """Local time (s) at which the next sample would arrive on the fastest transport
        seen: the last accepted sample's board time plus one period, on the offset floor.
        None before a timed sample, or when the period is not known yet."""
        if self._offset_floor is None or self.last_board_time is None or self.period is None:
            return None
        return self.last_board_time + self.period + self._offset_floor

    def poll(self, now: float) -> Optional[str]:
        """Check for link loss at ``now``; returns LOST on the transition, else None."""
        if self.state == UP and self.last_accept_time is not None \
                and now - self.last_accept_time > self.link_timeout:
            self.state = LOST
            self.counters.link_losses += 1
            return LOST
        return None

    def silence(self, now: float) -> Optional[float]:
        """Seconds since the last accepted sample (None before the first)."""
        return None if self.last_accept_time is None else now - self.last_accept_time


class RateLimiter:
    """At most one message per key per ``interval`` s; counts what it held back."""

    def __init__(self, interval: float = 1.0):
        self.interval = float(interval)
        self._last: Dict[str, float] = {}
        self._held: Dict[str, int] = {}

    def allow(self, key: str, now: float) -> Optional[int]:
        """None: stay quiet. Otherwise log now; the value is how many were suppressed."""
        last = self._last.get(key)
        if last is None or now - last >= self.interval:
            self._last[key] = now
            return self._held.pop(key, 0)
        self._held[key] = self._held.get(key, 0) + 1
        return None
