"""The board's view of the control loop's deadlines: each sample's send, its answer's receipt.

The board emulator (:mod:`maglev_sim.board_emulator`, real time) notes for
every sample datagram the tick it was scheduled for, when the tick's work
began and when the datagram was sent, and for the first accepted command that
answers it (the command's ``seq``) when that datagram reached the board's
socket (the kernel's receive timestamp, ``SO_TIMESTAMPNS``). A window of
samples then gives, as the board sees it:

- ``latency``: the sample datagram's send to the answering command's receipt;
- on time: the answer was received before the next tick was due (the tick
  that latches it, docs/architecture.md); ``lost``: no answer at all;
- ``wake``: the tick's start after its due time, and ``work``: the tick's
  own work (the plant's step, the datagram) up to the send;
- ``sent_late``: samples the board itself sent after their answer was due
  (the board's own lateness: no host can answer them on time), and
  ``skipped_ticks``: ticks the board passed without a sample (it was late by
  more than a period: it keeps its clock and sends the newest sample only).

All times are ``CLOCK_REALTIME`` nanoseconds (the kernel's receive stamps are).
"""

from __future__ import annotations

import numpy as np

#: samples kept (about 262 s at 1 kHz); a window is at most this long
CAPACITY = 1 << 18
#: a window ends this many samples before the newest one: their answers may be in flight
SETTLE_SAMPLES = 100


class AnswerTimes:
    """A ring of per-sample times by seq (see the module docstring)."""

    def __init__(self, period_ns: int, capacity: int = CAPACITY):
        if period_ns <= 0 or capacity <= SETTLE_SAMPLES:
            raise ValueError(f"period_ns = {period_ns!r}, capacity = {capacity!r}: expected "
                             f"period_ns > 0 and capacity > {SETTLE_SAMPLES}")
        self.period_ns = int(period_ns)
        self.capacity = int(capacity)
        self.seq = np.full(capacity, -1, dtype=np.int64)
        self.due = np.zeros(capacity, dtype=np.int64)
        self.woke = np.zeros(capacity, dtype=np.int64)
        self.sent = np.zeros(capacity, dtype=np.int64)
        self.answered = np.zeros(capacity, dtype=np.int64)     # 0: no answer (yet)
        self.newest = -1
        self.window_start = 0

    def on_send(self, seq: int, due_ns: int, woke_ns: int, sent_ns: int) -> None:
        """Sample ``seq``, due at ``due_ns``, its tick begun at ``woke_ns``, sent at ``sent_ns``."""
        i = seq % self.capacity
        self.seq[i], self.due[i], self.woke[i], self.sent[i], self.answered[i] = seq, due_ns, woke_ns, sent_ns, 0
        self.newest = max(self.newest, seq)

    def on_answer(self, seq: int, received_ns: int) -> None:
        """A command answering sample ``seq`` was received at ``received_ns`` (the first counts)."""
        i = seq % self.capacity
        if self.seq[i] == seq and self.answered[i] == 0:
            self.answered[i] = received_ns

    def restart(self) -> None:
        """A new window begins with the next sample sent."""
        self.window_start = self.newest + 1

    def window(self) -> dict:
        """The figures of the samples since :meth:`restart` up to :data:`SETTLE_SAMPLES` before
        the newest (at most :data:`CAPACITY` of them), and a new window from the next sample.

        Returns
        -------
        dict
            ``first_seq``, ``samples``, ``answered``, ``on_time``, ``lost_samples``,
            ``skipped_ticks``, ``sent_late``, ``lost_sent_late`` (lost samples among those),
            ``on_time_fraction`` (over the samples and the skipped ticks), ``latency_p50_ms``, ``latency_p99_ms``, ``latency_max_ms``
            (answered samples), ``wake_p50_us``/``wake_p99_us``/``wake_max_us``,
            ``work_p50_us``/``work_p99_us`` (every sample of the window).
        """
        last = self.newest - SETTLE_SAMPLES
        first = max(self.window_start, self.newest - self.capacity + 1, 0)
        self.restart()
        out: dict = {"first_seq": int(first), "samples": max(0, int(last - first + 1))}
        if last < first:
            return out
        idx = np.arange(first, last + 1) % self.capacity
        idx = idx[self.seq[idx] == np.arange(first, last + 1)]      # (a sample never sent: skipped)
        out["samples"] = int(idx.size)
        if not idx.size:
            return out
        answered = self.answered[idx] > 0
        latency = (self.answered[idx] - self.sent[idx])[answered]
        on_time = answered & (self.answered[idx] < self.due[idx] + self.period_ns)
        skipped = int(last - first + 1 - idx.size)      # ticks the board passed unsent
        sent_late = self.sent[idx] >= self.due[idx] + self.period_ns
        out.update(answered=int(answered.sum()), on_time=int(on_time.sum()),
                   lost_samples=int((~answered).sum()), skipped_ticks=skipped,
                   sent_late=int(sent_late.sum()), lost_sent_late=int((sent_late & ~answered).sum()),
                   # a skipped tick is a period without a command in time, as the floor counts it
                   on_time_fraction=float(on_time.sum() / (idx.size + skipped)))
        if latency.size:
            ms = latency * 1e-6
            out.update(latency_p50_ms=float(np.percentile(ms, 50)), latency_p99_ms=float(np.percentile(ms, 99)),
                       latency_max_ms=float(ms.max()))
        wake = (self.woke[idx] - self.due[idx]) * 1e-3
        work = (self.sent[idx] - self.woke[idx]) * 1e-3
        out.update(wake_p50_us=float(np.percentile(wake, 50)), wake_p99_us=float(np.percentile(wake, 99)),
                   wake_max_us=float(wake.max()), work_p50_us=float(np.percentile(work, 50)),
                   work_p99_us=float(np.percentile(work, 99)))
        return out
