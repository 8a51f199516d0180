"""maglev_ros.slack_gc: the collector runs only where the loop says there is slack."""

import gc

import pytest

from maglev_ros.slack_gc import SlackCollector


@pytest.fixture
def collector():
    c = SlackCollector(min_slack_ns=300_000, force_after=3)
    was = gc.isenabled()
    c.start()
    yield c
    c.stop()
    assert gc.isenabled() == was


def _make_cycles(n):
    for _ in range(n):
        a = []
        a.append(a)


def test_start_disables_and_stop_restores_automatic_collection(collector):
    assert not gc.isenabled()


def test_a_due_collection_waits_for_slack_then_reclaims_the_cycles(collector):
    _make_cycles(gc.get_threshold()[0] + 50)
    assert collector.due() >= 0
    assert collector.collect(slack_ns=100_000) == -1          # no slack: deferred
    assert collector.stats.deferred == 1
    gen = collector.collect(slack_ns=500_000)
    assert gen >= 0 and collector.stats.collections[gen] == 1
    assert collector.due() == -1 and collector.stats.max_us > 0.0
    assert gc.get_count()[0] < gc.get_threshold()[0]


def test_a_loop_without_slack_still_collects_after_force_after_deferrals(collector):
    _make_cycles(gc.get_threshold()[0] + 50)
    results = [collector.collect(slack_ns=0) for _ in range(4)]
    assert results[:3] == [-1, -1, -1] and results[3] >= 0


def test_bad_arguments_name_the_value_and_the_rule():
    with pytest.raises(ValueError, match=r"min_slack_ns = -1: expected >= 0"):
        SlackCollector(min_slack_ns=-1)
    with pytest.raises(ValueError, match=r"force_after = 0: expected >= 1"):
        SlackCollector(force_after=0)
