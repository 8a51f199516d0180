"""The console's latency measurement (maglev_console.measure): a click's latency and its hops
from the times the page recorded."""

import pytest

from types import SimpleNamespace

from maglev_console.measure import CLICK_HOPS, _trouble, click_latencies, summary


def test_click_latency_is_the_first_different_mode_after_the_click_and_its_hops_add_up():
    stats = {
        "clicks": [
            {"action": "liftoff", "t": 1000.0, "request": 1003.0, "answered": 1010.0},
            {"action": "move", "t": 2000.0},                   # not a mode change: not counted
            {"action": "estop", "t": 3000.0},                  # no answer recorded: hops None
        ],
        "modeShown": [
            {"mode": "IDLE", "t": 500.0},
            {"mode": "LIFTOFF", "t": 1040.0, "got": 1030.0, "sent": 1020.0, "stamp": 1005.0, "rx": 1012.0},
            {"mode": "LEVITATE", "t": 1500.0},
            {"mode": "ESTOP", "t": 3100.0, "got": 3090.0, "sent": 3080.0, "stamp": 3050.0, "rx": 3060.0},
        ],
    }
    total, hops = click_latencies(stats)
    assert total == [40.0, 100.0]
    names = [name for name, _, _ in CLICK_HOPS]
    assert [hops[n][0] for n in names] == [3.0, 2.0, 7.0, 8.0, 10.0, 10.0]
    assert sum(hops[n][0] for n in names) == total[0]
    assert hops["click -> console"][1] is None and hops["status -> console node"][1] == 10.0
    assert hops["request -> service answered"] == [7.0]


def test_summary():
    s = summary([float(v) for v in range(1, 12)])
    assert s["median"] == 6.0 and s["n"] == 11 and s["p90"] == pytest.approx(10.8)
    assert summary([None]) == {"median": None, "p90": None, "n": 0}
    assert summary([5.0]) == {"median": 5.0, "p90": 5.0, "n": 1}


def test_a_landing_or_fault_of_the_rig_itself_is_named_with_the_controllers_reasons():
    reason = "no state_estimate for 0.043 s (> 20 periods)"
    rig = lambda mode, faults: SimpleNamespace(last_status=SimpleNamespace(mode_name=mode, faults=faults))  # noqa: E731
    assert _trouble(rig("idle", [])) is None
    assert _trouble(rig("estop", [])) is None
    assert _trouble(SimpleNamespace(last_status=None)) is None
    assert _trouble(rig("landing", [reason])) == f"rig landing during the cycle: {reason}"
    assert _trouble(rig("fault", [])) == "rig fault during the cycle: no fault reason"
