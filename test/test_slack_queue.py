"""maglev_ros.slack_queue: observers' work runs in a period's slack, in order, never starved."""

import pytest

from maglev_ros.slack_queue import SlackQueue


class Clock:
    """A fake monotonic clock: each item 'takes' ``cost_ns`` (the queue reads it after each)."""

    def __init__(self, cost_ns=0):
        self.t, self.cost_ns = 0, cost_ns

    def __call__(self):
        return self.t

    def work(self, _arg=None):
        self.t += self.cost_ns


def test_items_run_in_order_where_they_are_expected_to_end_in_time():
    clock = Clock(cost_ns=100_000)           # every item takes 100 µs
    done = []

    def item(arg):
        clock.work()
        done.append(arg)

    q = SlackQueue(min_slack_ns=100_000, max_deferred=20, first_cost_ns=100_000)
    for k in range(5):
        q.put(item, k)
    # 450 µs left, each expected to take 100 and to end 100 before the deadline:
    # 450 -> 350 -> 250 -> 150 (the next would end 50 µs before it: waits)
    assert q.run(450_000, clock) == 3 and done == [0, 1, 2] and len(q) == 2
    assert q.run(150_000, clock) == 0 and len(q) == 2          # no room: they wait
    assert q.run(1_000_000, clock) == 2 and done == [0, 1, 2, 3, 4] and len(q) == 0
    st = q.stats
    assert (st.put, st.run, st.forced, st.max_pending, st.max_wait, st.deferred) == (5, 5, 0, 5, 2, 2)
    assert st.max_item_us == pytest.approx(100.0)


def test_a_slow_run_raises_the_expected_cost_at_once_and_it_decays_slowly():
    """The machine's slow stretches: the same item takes 3x as long; it is not started where
    its new cost would run past the margin, and a quick run lowers the estimate by 5 %
    of the difference only."""
    clock = Clock(cost_ns=100_000)
    q = SlackQueue(min_slack_ns=100_000, max_deferred=1000, first_cost_ns=100_000)
    q.put(clock.work)
    q.run(1_000_000, clock)
    assert q.expected_cost_ns(clock.work) == 100_000
    clock.cost_ns = 300_000                  # slow stretch
    q.put(clock.work)
    q.run(1_000_000, clock)
    assert q.expected_cost_ns(clock.work) == 300_000
    q.put(clock.work)
    assert q.run(350_000, clock) == 0        # 350 - 300 < 100: not started
    clock.cost_ns = 100_000                  # quick again
    assert q.run(1_000_000, clock) == 1
    assert q.expected_cost_ns(clock.work) == pytest.approx(300_000 - 0.05 * 200_000)
    assert q.expected_cost_ns(print) == 100_000      # never run: first_cost_ns


def test_an_item_waits_at_most_max_deferred_periods():
    q = SlackQueue(min_slack_ns=200_000, max_deferred=3)
    done = []
    q.put(done.append, "a")
    for _ in range(3):                        # behind (negative slack) for 3 periods
        assert q.run(-50_000, Clock()) == 0
    q.put(done.append, "b")                   # younger: still waits
    assert q.run(-50_000, Clock()) == 1 and done == ["a"] and q.stats.forced == 1
    assert q.stats.max_wait == 3 and len(q) == 1
    for _ in range(3):
        q.run(-50_000, Clock())
    assert done == ["a", "b"] and q.stats.forced == 2


def test_a_key_coalesces_pending_items_in_place():
    q = SlackQueue(min_slack_ns=0, max_deferred=10)
    done = []
    q.put(done.append, "raw 1")
    q.put(done.append, ("status", 1), key="status")
    q.put(done.append, "raw 2")
    assert q.pending("status") == ("status", 1) and q.pending("other") is None
    q.put(done.append, ("status", 2), key="status")      # the newer status, in the older's place
    assert len(q) == 3 and q.stats.coalesced == 1
    q.run(1_000_000, Clock())
    assert done == ["raw 1", ("status", 2), "raw 2"] and q.pending("status") is None
    q.put(done.append, ("status", 3), key="status")      # a new one after the run
    q.run(1_000_000, Clock())
    assert done[-1] == ("status", 3)


def test_a_failing_item_is_reported_and_the_rest_runs():
    errors = []
    q = SlackQueue(min_slack_ns=0, on_error=lambda fn, exc: errors.append(str(exc)))
    done = []
    q.put(lambda _: 1 / 0)
    q.put(done.append, "after")
    assert q.run(1_000_000, Clock()) == 2 and done == ["after"]
    assert errors == ["division by zero"] and q.stats.failed == 1
    strict = SlackQueue(min_slack_ns=0)                  # no handler: the loop sees it
    strict.put(lambda _: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        strict.run(1_000_000, Clock())


def test_an_item_put_while_running_waits_for_the_next_period():
    q = SlackQueue(min_slack_ns=0)
    done = []

    def first(_):
        done.append("first")
        q.put(done.append, "put by first")

    q.put(first)
    assert q.run(1_000_000, Clock()) == 1 and done == ["first"] and len(q) == 1
    assert q.run(1_000_000, Clock()) == 1 and done == ["first", "put by first"]


def test_flush_runs_everything_whatever_the_slack():
    q = SlackQueue(min_slack_ns=500_000, max_deferred=100)
    done = []
    for k in range(4):
        q.put(done.append, k)
    assert q.run(0, Clock()) == 0
    assert q.flush() == 4 and done == [0, 1, 2, 3] and len(q) == 0 and q.stats.forced == 0


def test_summary_and_reset():
    q = SlackQueue(min_slack_ns=0)
    q.put(lambda _: None)
    q.put(lambda _: None)
    q.run(1_000_000, Clock())
    assert q.summary()["slack_queue_run"] == "2" and q.summary()["slack_queue_pending"] == "0"
    q.put(lambda _: None)
    q.reset_stats()
    assert q.stats.run == 0 and q.stats.max_pending == 1


@pytest.mark.parametrize("kwargs,match", [
    ({"min_slack_ns": -1}, r"min_slack_ns = -1: expected an integer >= 0"),
    ({"min_slack_ns": 2.5e5}, r"min_slack_ns = 250000.0: expected an integer >= 0"),
    ({"max_deferred": 0}, r"max_deferred = 0: expected an integer >= 1"),
    ({"first_cost_ns": -5}, r"first_cost_ns = -5: expected an integer >= 0"),
])
def test_bad_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SlackQueue(**kwargs)
