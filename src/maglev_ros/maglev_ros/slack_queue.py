"""Work off the control path, run in the idle part of a real-time period.

In the composed real-time graph (``composed sim estimator controller
--direct``) one thread ticks, runs the whole sample -> estimate -> command
chain and steps the plant. The sim's ``/diagnostics`` always waits here for
a period's slack; with the sim's ``publish_in_slack`` (an option: measured,
it did not raise the on-time fraction, docs/performance.md) so does what
else the tick does after the command that only feeds observers: the DDS copies of ``raw_sample``,
``state_estimate`` and ``actuator_command`` for the recorder and probes, the
controller's ``controller_status`` (every 10th period) and ``move_progress``,
the sim's ``ground_truth``. Measured in that thread (docs/performance.md,
fifth pass): a DDS write to a reader in another process costs 60-100 µs
when it runs every period and 160-300 µs when it runs every 10th (its code
is cold by then), so a status period took ~420 µs of work against ~190 µs
for the others, and ~80 % of the ticks over 400 µs were status periods.

A :class:`SlackQueue` holds such work as ``(function, argument)`` items; the
loop calls :meth:`SlackQueue.run` once its period's work is done, with the
time left before the next deadline. Items run first in, first out while
each is expected to end at least ``min_slack_ns`` before the deadline: the
expected cost of an item is what its function last took, or more (a recent
peak, decaying by 5 % of the difference per run), so in the machine's slow
stretches, when the same write takes three times as long, an item is not
started where it would push the next tick late; a fixed margin was not
enough (measured: more overruns than publishing in the tick). An item that
has waited ``max_deferred`` periods runs whatever the slack (an overloaded
loop still publishes, late and in order), so at most ``max_deferred``
periods of items are ever pending. A ``key`` coalesces: a newer item of the
same key replaces the pending one's argument in its place (a status built
later is the newer status).

Pure Python, no rclpy: the loop decides when there is slack and passes the
clock (``time`` is an argument, as everywhere in the cores). Items are put
and run by the loop's own thread.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Hashable

from maglev_model.validation import check_int


@dataclass
class SlackQueueStats:
    """What the queue did (since the start or :meth:`SlackQueue.reset_stats`)."""

    put: int = 0            #: items put (coalesced ones included)
    deferred: int = 0       #: turns that left an item for a later period
    coalesced: int = 0      #: puts that replaced a pending item of the same key
    run: int = 0            #: items run
    forced: int = 0         #: items run after max_deferred periods, whatever the slack
    failed: int = 0         #: items that raised (reported by on_error, not re-raised)
    max_pending: int = 0    #: most items pending at once
    max_wait: int = 0       #: most periods an item waited
    max_item_us: float = 0.0  #: longest item


class _Item:
    __slots__ = ("fn", "arg", "key", "period")

    def __init__(self, fn: Callable[[Any], Any], arg: Any, key: Hashable | None, period: int):
        self.fn, self.arg, self.key, self.period = fn, arg, key, period


class SlackQueue:
    """Deferred work of a real-time loop, run where its period has time left.

    Parameters
    ----------
    min_slack_ns : int
        Start an item only if it is expected to end at least this long before the next
        deadline (ns, >= 0).
    max_deferred : int
        An item pending for this many :meth:`run` calls (periods) runs regardless (>= 1).
    first_cost_ns : int
        The expected cost of a function not run yet (ns, >= 0).
    on_error : callable, optional
        ``on_error(fn, exc)`` for an item that raised; the queue goes on with the next
        (an observer's publish must not stop the loop). Default: re-raise.
    """

    #: decay of an expected cost towards a cheaper run (fraction of the difference per run)
    COST_DECAY = 0.05

    def __init__(self, min_slack_ns: int = 100_000, max_deferred: int = 100,
                 on_error: Callable[[Callable, BaseException], None] | None = None,
                 first_cost_ns: int = 100_000):
        self.min_slack_ns = check_int("min_slack_ns", min_slack_ns, 0)
        self.max_deferred = check_int("max_deferred", max_deferred, 1)
        self.first_cost_ns = check_int("first_cost_ns", first_cost_ns, 0)
        self._cost: dict[Callable, float] = {}   # function -> expected cost (ns)
        self.on_error = on_error
        self.stats = SlackQueueStats()
        self._items: deque[_Item] = deque()
        self._keyed: dict[Hashable, _Item] = {}
        self._period = 0

    def __len__(self) -> int:
        return len(self._items)

    def put(self, fn: Callable[[Any], Any], arg: Any = None, key: Hashable | None = None) -> None:
        """Queue ``fn(arg)``; with ``key``, replace the argument of a pending item of that key."""
        st = self.stats
        st.put += 1
        if key is not None:
            pending = self._keyed.get(key)
            if pending is not None:
                pending.fn, pending.arg = fn, arg
                st.coalesced += 1
                return
            item = self._keyed[key] = _Item(fn, arg, key, self._period)
        else:
            item = _Item(fn, arg, None, self._period)
        items = self._items
        items.append(item)
        if len(items) > st.max_pending:
            st.max_pending = len(items)

    def pending(self, key: Hashable) -> Any:
        """The argument of the pending item of ``key`` (None if there is none)."""
        item = self._keyed.get(key)
        return None if item is None else item.arg

    def run(self, slack_ns: int, clock: Callable[[], int] = time.monotonic_ns) -> int:
        """One period's turn: run items while each is expected to end ``min_slack_ns`` before
        the next deadline (``slack_ns``: ns left before it, less what the items took, by
        ``clock``), and every item that has waited ``max_deferred`` periods. Returns the
        number run."""
        items = self._items
        done = 0
        if items:
            t = clock()
            cost = self._cost
            # (FIFO: once an item may not run, no younger one may; an item may put more,
            # they wait for the next turn)
            for _ in range(len(items)):
                item = items[0]
                waited = self._period - item.period
                forced = waited >= self.max_deferred
                expected = cost.get(item.fn, self.first_cost_ns)
                if slack_ns - expected < self.min_slack_ns and not forced:
                    self.stats.deferred += 1
                    break
                self._run_one(items.popleft(), waited, forced)
                now = clock()
                took = now - t
                cost[item.fn] = took if took >= expected else expected + self.COST_DECAY * (took - expected)
                if took * 1e-3 > self.stats.max_item_us:
                    self.stats.max_item_us = took * 1e-3
                slack_ns -= took
                t = now
                done += 1
        self._period += 1
        return done

    def expected_cost_ns(self, fn: Callable) -> float:
        """What ``fn`` is expected to take (ns): its last run's time, or a recent peak."""
        return self._cost.get(fn, self.first_cost_ns)

    def flush(self) -> int:
        """Run everything pending now, whatever the slack (the loop is stopping); returns
        the number run."""
        n = 0
        while self._items:
            item = self._items.popleft()
            self._run_one(item, self._period - item.period, False)
            n += 1
        return n

    def _run_one(self, item: _Item, waited: int, forced: bool) -> None:
        st = self.stats
        if item.key is not None:
            del self._keyed[item.key]
        st.run += 1
        st.forced += forced
        if waited > st.max_wait:
            st.max_wait = waited
        try:
            item.fn(item.arg)
        except Exception as exc:  # noqa: BLE001 - see on_error
            st.failed += 1
            if self.on_error is None:
                raise
            self.on_error(item.fn, exc)

    def reset_stats(self) -> None:
        self.stats = SlackQueueStats(max_pending=len(self._items))

    def summary(self) -> dict[str, str]:
        """Key/values for /diagnostics."""
        s = self.stats
        return {"slack_queue_run": str(s.run), "slack_queue_forced": str(s.forced),
                "slack_queue_deferred": str(s.deferred),
                "slack_queue_coalesced": str(s.coalesced), "slack_queue_failed": str(s.failed),
                "slack_queue_max_pending": str(s.max_pending), "slack_queue_max_wait_periods": str(s.max_wait),
                "slack_queue_max_item_us": f"{s.max_item_us:.0f}", "slack_queue_pending": str(len(self._items))}
