"""./maglev faults judging (pure parts of maglev_bench.faults): the fault's effect is
computed from the recorded samples, never assumed; every graph case injects through the
real graph (sim parameters or a kill), no relay."""

import inspect

import numpy as np
import pytest

from maglev_bench import faults as F


class _Probe:
    """Stand-in for the probe's latest sim diagnostics (plain data, no ROS)."""

    def __init__(self, sim):
        self._sim = sim

    def diag(self, part):
        return self._sim if part == "simulator" else {}


def bag(seq, flags, coil=None, enabled=None):
    seq = np.asarray(seq, dtype=np.int64)
    n = len(seq)
    return {"seq": seq, "stamp": seq * 1e6, "flags": np.asarray(flags, dtype=np.int64),
            "coil_voltage": np.full(n, 3.5) if coil is None else np.asarray(coil, float),
            "enabled": np.ones(n, bool) if enabled is None else np.asarray(enabled, bool)}


def case(**effect):
    return F.Case("x", "", lambda ctx: ("", True), effect=effect)


def watchdog_bag(n_wd, held):
    """Fresh samples to 1000, `held` late-flagged holds, then the safe output to 1500."""
    seq = np.arange(0, 1500)
    flags = np.zeros(1500, int)
    trip = 1001 + held
    flags[1001:trip] = F.FLAG_LATE_COMMAND
    flags[trip:] = F.FLAG_LATE_COMMAND | F.FLAG_LINK_LOSS
    coil = np.where(seq >= trip, 0.0, 3.5)
    return bag(seq, flags, coil, seq < trip)


def test_watchdog_effect_needs_exactly_n_held_periods_then_latched_safe_output():
    probe = _Probe({"command_watchdog_periods": "50"})
    ok, text = F._effect(case(watchdog=True), watchdog_bag(50, 50), 900, probe)
    assert ok, text
    assert "held 50 periods" in text and "safe output from seq 1051" in text
    ok, text = F._effect(case(watchdog=True), watchdog_bag(50, 80), 900, probe)   # tripped late
    assert not ok and "held 80 periods" in text
    b = watchdog_bag(50, 50)
    b["coil_voltage"][1200] = 3.5                                                # not the safe output
    assert not F._effect(case(watchdog=True), b, 900, probe)[0]
    b = watchdog_bag(50, 50)
    b["flags"][1300:] = 0                                                        # recovered by itself
    assert not F._effect(case(watchdog=True), b, 900, probe)[0]
    b = bag(np.arange(1500), np.zeros(1500))                                     # never tripped
    ok, text = F._effect(case(watchdog=True), b, 900, probe)
    assert not ok and "did not trip" in text


def loss_bag(p_sim, p_rec, seed=1, n=4000, fault=1000):
    """Seqs lost at the sim (the next sample flagged late: no one answered) with probability
    p_sim, and published-but-not-recorded ones (no flag) with probability p_rec, after the fault."""
    rng = np.random.default_rng(seed)
    seq = np.arange(n)
    lost_sim = (seq > fault) & (rng.random(n) < p_sim)
    flags = np.where(np.roll(lost_sim, 1), F.FLAG_LATE_COMMAND, 0)
    keep = ~lost_sim & ~((seq > fault) & (rng.random(n) < p_rec))
    return bag(seq[keep], flags[keep])


def test_sample_loss_effect_counts_the_losses_at_the_sim():
    ok, text = F._effect(case(sample_loss=0.3), loss_bag(0.3, 0.0), 1000, _Probe({}))
    assert ok, text
    # recorder drops (no late flag on the next sample) are reported apart, not counted
    ok, text = F._effect(case(sample_loss=0.05), loss_bag(0.05, 0.05), 1000, _Probe({}))
    assert ok and "lost on the way to the recorder" in text, text
    assert not F._effect(case(sample_loss=0.05), loss_bag(0.3, 0.0), 1000, _Probe({}))[0]
    assert not F._effect(case(sample_loss=0.3), loss_bag(0.0, 0.3), 1000, _Probe({}))[0]
    assert not F._effect(case(sample_loss=0.3), bag(np.arange(4000), np.zeros(4000)), 1000, _Probe({}))[0]


def test_late_effect_is_the_fraction_of_late_flagged_samples():
    rng = np.random.default_rng(2)
    flags = np.where(rng.random(4000) < 0.1, F.FLAG_LATE_COMMAND, 0)
    flags[:1001] = 0
    ok, text = F._effect(case(late=0.1), bag(np.arange(4000), flags), 1000, _Probe({}))
    assert ok, text
    assert not F._effect(case(late=0.3), bag(np.arange(4000), flags), 1000, _Probe({}))[0]
    # genuine lockstep time-outs add late flags: allowed up to the sim's own late count
    more = flags.copy()
    more[2000:2400] = F.FLAG_LATE_COMMAND
    assert not F._effect(case(late=0.1), bag(np.arange(4000), more), 1000, _Probe({}))[0]
    assert F._effect(case(late=0.1), bag(np.arange(4000), more), 1000, _Probe({"late_commands": "400"}))[0]


@pytest.mark.parametrize("k, n, p, ok", [(50, 1000, 0.05, True), (100, 1000, 0.05, False),
                                         (300, 1000, 0.3, True), (0, 1000, 0.05, False)])
def test_binomial_tolerance(k, n, p, ok):
    assert F._binomial_ok(k, n, p) is ok


def test_link_fault_cases_inject_through_the_sim_node(repo_root):
    cases = {c.name: c for c in F.graph_cases()}
    assert set(cases) >= {"sample_loss_5pct", "sample_loss_30pct", "late_commands", "kill_controller"}
    assert cases["sample_loss_5pct"].effect == {"sample_loss": 0.05}
    assert cases["sample_loss_30pct"].effect == {"sample_loss": 0.30}
    assert cases["late_commands"].effect == {"late": 0.10}
    assert cases["kill_controller"].outcome == "safe_output" and cases["kill_controller"].effect
    # no process stands between nodes: the sim injects the faults itself
    assert "relay" not in inspect.getsource(F)


def test_malformed_packets_verdict_is_computed_from_the_counts():
    res = F.case_malformed_packets(count=3000)
    assert res["passed"] is True and all(res["checks"].values()), res["observed"]
    assert "3000 datagrams: 3002 accounted" in res["observed"]


def test_recorder_counters_are_read_from_its_diagnostics():
    values = {"topic /ns/raw_sample": "received=6000 dropped=0 gaps=12", "received": "9000"}
    assert F._recorder_topic(values, "/ns/raw_sample") == {"received": 6000, "dropped": 0, "gaps": 12}
    assert F._recorder_topic(values, "/ns/ground_truth") == {}
