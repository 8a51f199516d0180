"""Python's cyclic garbage collector, run in the idle part of a real-time period.

Left automatic, the collector starts whenever 700 more container objects were
allocated than freed, in whichever thread allocates, in the middle of a
sample -> command chain as likely as anywhere: a young-generation collection
costs ~80 µs here, ~30 times a second at 1 kHz (measured: 28-60 overruns per
15 000 ticks with it, 0-22 without, in the same rounds). A real-time loop
instead disables it and calls :meth:`SlackCollector.collect` once its period's
work is done; the same thresholds decide which generation is due (the rule of
CPython's own ``gc``), so memory is reclaimed at the same pace.

Pure Python, no rclpy: the loop decides when there is slack (``time`` is its
argument, as everywhere in the cores).
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass


@dataclass
class SlackCollectorStats:
    """What the collector did: collections per generation and the longest one (µs)."""

    collections: tuple[int, int, int] = (0, 0, 0)
    max_us: float = 0.0
    deferred: int = 0          #: calls with a collection due but no slack left


class SlackCollector:
    """Own the process' cyclic collector while a real-time loop runs.

    ``start()`` disables automatic collection (remembering whether it was on),
    ``collect(slack_ns)`` runs the due generation if ``slack_ns`` is at least
    ``min_slack_ns`` (or after ``force_after`` deferrals in a row: a loop that never
    has slack still reclaims its cycles), ``stop()`` gives collection back to the
    interpreter.
    """

    def __init__(self, min_slack_ns: int = 300_000, force_after: int = 1000):
        if min_slack_ns < 0:
            raise ValueError(f"min_slack_ns = {min_slack_ns!r}: expected >= 0")
        if force_after < 1:
            raise ValueError(f"force_after = {force_after!r}: expected >= 1")
        self.min_slack_ns = int(min_slack_ns)
        self.force_after = int(force_after)
        self.stats = SlackCollectorStats()
        self._was_enabled: bool | None = None
        self._in_a_row = 0

    @property
    def active(self) -> bool:
        """Between start() and stop()."""
        return self._was_enabled is not None

    def start(self) -> None:
        if self._was_enabled is None:
            self._was_enabled = gc.isenabled()
            gc.disable()

    def stop(self) -> None:
        if self._was_enabled is not None:
            if self._was_enabled:
                gc.enable()
            self._was_enabled = None

    def due(self) -> int:
        """The generation CPython would collect now (-1: none): the oldest whose count
        passed its threshold, once the youngest's has."""
        c0, c1, c2 = gc.get_count()
        t0, t1, t2 = gc.get_threshold()
        if t0 <= 0 or c0 <= t0:
            return -1
        return 2 if c2 > t2 else 1 if c1 > t1 else 0

    def collect(self, slack_ns: int) -> int:
        """Collect the due generation if ``slack_ns`` (ns left before the next deadline)
        allows; returns the generation collected, -1 if none was due or it was deferred."""
        gen = self.due()
        if gen < 0:
            return -1
        if slack_ns < self.min_slack_ns and self._in_a_row < self.force_after:
            self.stats.deferred += 1
            self._in_a_row += 1
            return -1
        self._in_a_row = 0
        t = time.monotonic_ns()
        gc.collect(gen)
        us = (time.monotonic_ns() - t) * 1e-3
        counts = list(self.stats.collections)
        counts[gen] += 1
        self.stats.collections = tuple(counts)
        self.stats.max_us = max(self.stats.max_us, us)
        return gen
