"""The board link as the loop's hardware interface (maglev_driver.hardware.BoardLink): no
backlog and no work that grows with lateness (a receive decodes and gives the newest sample;
older ones that waited are counted superseded and dropped undecoded), read gives it at its
stamp's time, write answers the sample read."""

import socket
import time

import pytest

from maglev_driver import protocol as pr
from maglev_driver.config import build_config
from maglev_driver.hardware import BoardLink
from maglev_sim.reference import Command


def _sample(seq: int) -> bytes:
    return pr.encode_sample(pr.SamplePacket(
        seq=seq, board_time_ns=seq * 1_000_000, period_ns=1_000_000, flags=pr.S_LOCKSTEP,
        encoder=(0, 0), cmd_seq=pr.NO_COMMAND, rx_commands=0, rx_rejected=0,
        adc=(1000, 100, 100, 100, 100), dac=(0, 0, 0)))


@pytest.fixture
def link_and_board():
    board = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    board.bind(("127.0.0.1", 0))
    board.settimeout(2.0)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    cfg = build_config({"board_address": "127.0.0.1", "board_port": board.getsockname()[1],
                        "bind_address": "127.0.0.1", "bind_port": port})
    link = BoardLink(cfg, start_time=time.monotonic())
    yield link, board, ("127.0.0.1", port)
    link.close()
    board.close()


def test_a_receive_gives_the_newest_sample_and_drops_the_backlog(link_and_board):
    link, board, to = link_and_board
    for seq in range(5):                       # a late host: five samples wait in the socket
        board.sendto(_sample(seq), to)
    time.sleep(0.05)
    s = link.read(0.0, 1e-3, timeout=1.0)
    assert s.seq == 4 and link.superseded == 4
    c = link.core.link.counters                           # every one accounted by the core:
    assert (c.datagrams, c.accepted, c.superseded) == (5, 1, 4)   # received, one decoded
    assert (c.gaps, c.lost_samples) == (0, 0)             # superseded is not lost on the wire
    assert link.core.counters()["samples_superseded"] == 4        # (in /diagnostics)
    # its time is its stamp's: the board's time on the system clock's axis
    assert s.t == pytest.approx(time.time(), abs=1.0)
    link.write(s.t, 1e-3, Command(2.0, (0.0, 0.0), True))  # the answer to the sample read
    cmd = pr.decode_command(board.recvfrom(pr.RECV_BUFFER_SIZE)[0])
    assert cmd.seq == 4 and cmd.flags & pr.C_ENABLE
    assert link.read(0.0, 1e-3, timeout=0.01) is None     # nothing new: no cycle


def test_a_burst_after_a_gap_counts_the_superseded_apart_from_the_lost(link_and_board):
    link, board, to = link_and_board
    board.sendto(_sample(0), to)
    assert link.read(0.0, 1e-3, timeout=1.0).seq == 0
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # not the board's endpoint
    try:
        for seq in (3, 4, 5):                  # 1 and 2 never sent; 3 and 4 wait behind 5
            board.sendto(_sample(seq), to)
        stranger.sendto(_sample(9), to)
        time.sleep(0.05)
        s = link.read(0.0, 1e-3, timeout=1.0)
    finally:
        stranger.close()
    c = link.core.link.counters
    assert s.seq == 5 and link.superseded == 2 and c.superseded == 2
    assert (c.gaps, c.lost_samples) == (1, 2)             # the two never received
    assert c.rejected == {"foreign_source": 1} and c.datagrams == 5
    assert c.accepted == 2                                # seq 0 and seq 5


def test_wait_returns_when_a_datagram_is_waiting_and_not_before(link_and_board):
    link, board, to = link_and_board
    assert link.wait(0.02) is False                       # silence: the time-out passes
    board.sendto(_sample(0), to)
    assert link.wait(5.0) is True                         # (returns at once, not after 5 s)
    assert link.read(0.0, 1e-3).seq == 0
    assert link.wait(0.0) is False                        # consumed: nothing waits
