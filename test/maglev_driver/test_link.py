"""Link supervision: gaps, duplicates, reordering, late/stale, link loss, sources, log rate."""
import pytest

from maglev_driver import protocol as pr
from maglev_driver.config import build_config
from maglev_driver.core import ERR, ERROR, OK, WARN, DriverCore
from maglev_driver.link import LOST, UP, WAITING, Link, RateLimiter

BOARD = ("127.0.0.1", 47002)
DT = 1e-3


def pkt(seq, flags=pr.S_ENABLED, t=None):
    t_ns = seq * 1_000_000 if t is None else int(t * 1e9)
    return pr.encode_sample(pr.SamplePacket(seq, t_ns, 1_000_000, flags, (0, 0), pr.NO_COMMAND, 0, 0,
                                            (0,) * 5, (0,) * 3))


def test_link_sequence_accounting():
    link = Link(link_timeout=0.02, late_tolerance=5e-4, stale_age=0.01, reorder_window=64)
    assert link.state == WAITING
    v = link.classify(100, 100 * DT, 0.0)
    assert v.kind == "accept" and v.resync and link.state == UP and link.counters.resyncs == 0
    assert link.classify(101, 101 * DT, DT).kind == "accept"
    v = link.classify(105, 105 * DT, 5 * DT)
    assert v.kind == "accept" and v.gap == 3
    assert link.counters.gaps == 1 and link.counters.lost_samples == 3
    assert link.classify(105, 105 * DT, 5 * DT).kind == "duplicate"
    assert link.classify(102, 102 * DT, 5 * DT).kind == "out_of_order"
    assert link.classify(105 - 64, 41 * DT, 5 * DT).kind == "out_of_order"
    assert link.last_seq == 105
    # further back than the reorder window: the board restarted
    v = link.classify(0, 0.0, 6 * DT)
    assert v.ok and v.resync and link.counters.resyncs == 1 and link.last_seq == 0


def test_link_late_and_stale_from_the_latency_floor():
    link = Link(link_timeout=0.05, late_tolerance=5e-4, stale_age=0.01)
    latency = 1e-4
    for k in range(10):
        assert link.classify(k, k * DT, k * DT + latency).kind == "accept"
    v = link.classify(10, 10 * DT, 10 * DT + latency + 2e-3)       # 2 ms behind: late, still used
    assert v.kind == "late" and v.latency == pytest.approx(2e-3, abs=1e-6)
    v = link.classify(11, 11 * DT, 11 * DT + latency + 0.02)       # 20 ms behind: stale, dropped
    assert v.kind == "stale" and not v.ok and link.last_seq == 10
    assert link.classify(12, 12 * DT, 12 * DT + latency).kind == "accept"
    assert (link.counters.late, link.counters.stale) == (1, 1)
    # lockstep: the board clock is simulated, no age checks
    assert link.classify(13, 99.0, 12 * DT, timing=False).kind == "accept"


def test_link_follows_slow_clock_drift():
    link = Link(late_tolerance=5e-4, stale_age=0.01, drift=1e-4)
    # the board clock runs 50 ppm slow: the offset grows 50 us per second
    kinds = {link.classify(k, k * DT * (1 - 50e-6), k * DT).kind for k in range(0, 60000, 10)}
    assert kinds == {"accept"}


def test_next_sample_is_due_one_period_after_the_last_on_the_fastest_transport():
    link = Link(link_timeout=0.02, late_tolerance=5e-4, stale_age=0.01)
    assert link.next_due() is None                                 # nothing seen yet
    link.classify(10, 10 * DT, 5.0 + 10 * DT + 3e-4, period=DT)    # 0.3 ms transport
    link.classify(11, 11 * DT, 5.0 + 11 * DT + 1e-4, period=DT)    # 0.1 ms: the floor
    link.classify(12, 12 * DT, 5.0 + 12 * DT + 4e-4, period=DT)    # slower again
    assert link.next_due() == pytest.approx(5.0 + 13 * DT + 1e-4, abs=1e-9)
    lockstep = Link()
    lockstep.classify(1, DT, 100.0, timing=False, period=DT)       # simulated clock: no due time
    assert lockstep.next_due() is None


def test_link_loss_and_recovery():
    link = Link(link_timeout=0.02)
    link.classify(0, 0.0, 0.0)
    assert link.poll(0.019) is None
    assert link.poll(0.0201) == LOST and link.state == LOST and link.counters.link_losses == 1
    assert link.poll(0.05) is None                                  # reported once
    v = link.classify(1, DT, 0.1)                                   # any seq after a loss resynchronises
    assert v.ok and v.resync and link.state == UP


def test_rate_limiter_bounds_log_lines():
    lim = RateLimiter(1.0)
    out = [lim.allow("bad_crc", t * 0.001) for t in range(3000)]
    logged = [o for o in out if o is not None]
    assert len(logged) == 3 and logged[0] == 0 and logged[1] == 999


def test_driver_ignores_foreign_sources():
    core = DriverCore(build_config({}))
    for src in (("127.0.0.2", 47002), ("127.0.0.1", 47003), ("10.0.0.1", 47002)):
        assert core.on_datagram(pkt(0), src, 0.0) is None
    assert core.link.counters.rejected == {"foreign_source": 3}
    assert core.link.state == WAITING
    assert core.on_datagram(pkt(0), BOARD, 0.0) is not None


def test_driver_counts_and_logs_rejections_at_a_bounded_rate():
    core = DriverCore(build_config({"log_interval": 1.0}))
    good = pkt(0)
    bad = good[:-1] + bytes([good[-1] ^ 0xFF])
    for k in range(5000):                                           # 5000 bad CRCs over 0.5 s
        core.on_datagram(bad, BOARD, k * 1e-4)
    core.on_datagram(b"\x00" * 3, BOARD, 0.5)
    core.on_datagram(bytes(500), BOARD, 0.5)
    logs = core.drain_logs()
    assert core.link.counters.rejected == {"bad_crc": 5000, "short": 1, "oversized": 1}
    assert len(logs) == 3                                           # one per reason within the interval
    assert core.counters()["rejected_bad_crc"] == 5000
    for k in range(20):                                             # next interval: one summary line
        core.on_datagram(bad, BOARD, 1.6 + k * 1e-3)
    logs = core.drain_logs()
    assert len(logs) == 1 and "more since the last report" in logs[0][1]


def test_driver_diagnostics_levels():
    core = DriverCore(build_config({}), start_time=0.0)
    assert core.diagnostics(0.001)[0] == WARN                      # waiting for the board
    assert core.diagnostics(0.5)[0] == ERROR                        # still nothing
    for k in range(5):
        core.on_datagram(pkt(k), BOARD, 1.0 + k * DT)
    level, msg, values = core.diagnostics(1.005)
    assert level == OK and msg == "link up"
    assert dict(values)["samples_accepted"] == "5"
    core.on_datagram(pkt(9), BOARD, 1.009)                          # a gap
    level, msg, _ = core.diagnostics(1.0095)
    assert level == WARN and "gaps +1" in msg
    assert core.diagnostics(1.0096)[0] == OK                        # WARN is about what changed
    core.poll(1.5)
    assert core.diagnostics(1.5)[0] == ERROR and core.link.state == LOST
    assert any(level == ERR and "link lost" in m for level, m in core.drain_logs())


def test_board_trip_is_reported_and_reenable_handshake():
    core = DriverCore(build_config({"reenable_attempts": 3}))
    core.on_datagram(pkt(0), BOARD, 0.0)
    s = core.on_datagram(pkt(1, flags=pr.S_TRIPPED), BOARD, DT)
    assert core.board_tripped and core.board_trips == 1 and not s.enabled
    level, msg, _ = core.diagnostics(DT)
    assert level == ERROR and "time-out" in msg
    # without an explicit re-enable the commands never carry the bit
    cmd = pr.decode_command(core.command_datagram(1, 3.0, [0, 0], True, DT))
    assert not cmd.reenable
    core.request_reenable()
    cmds = [pr.decode_command(core.command_datagram(1, 3.0, [0, 0], True, DT)) for _ in range(2)]
    assert all(c.reenable for c in cmds)
    core.on_datagram(pkt(2, flags=pr.S_ENABLED | pr.S_REENABLED), BOARD, 2 * DT)
    assert not core.board_tripped and not core.reenable_pending
    assert not pr.decode_command(core.command_datagram(2, 3.0, [0, 0], True, 2 * DT)).reenable


def test_enable_edge_reenable_only_when_configured():
    core = DriverCore(build_config({}))
    core.on_datagram(pkt(0, flags=pr.S_TRIPPED), BOARD, 0.0)
    core.command_datagram(0, 0.0, [0, 0], False, 0.0)
    assert not pr.decode_command(core.command_datagram(0, 3.0, [0, 0], True, 0.0)).reenable
    core = DriverCore(build_config({"reenable_on_enable_edge": True}))
    core.on_datagram(pkt(0, flags=pr.S_TRIPPED), BOARD, 0.0)
    core.command_datagram(0, 0.0, [0, 0], False, 0.0)
    assert pr.decode_command(core.command_datagram(0, 3.0, [0, 0], True, 0.0)).reenable


def test_commands_for_unknown_samples_are_not_sent():
    core = DriverCore(build_config({}))
    assert core.command_datagram(0, 1.0, [0, 0], True, 0.0) is None       # no sample yet
    core.on_datagram(pkt(5), BOARD, 0.0)
    assert core.command_datagram(6, 1.0, [0, 0], True, 0.0) is None       # from the future
    assert core.command_datagram(4, 1.0, [0, 0], True, 0.0) is not None   # late but sent
    assert (core.commands.no_sample, core.commands.future, core.commands.late) == (1, 1, 1)
    a = pr.decode_command(core.command_datagram(5, 1.0, [0, 0], True, 0.0))
    b = pr.decode_command(core.command_datagram(5, 1.0, [0, 0], True, 0.0))
    assert b.tx_count == a.tx_count + 1
