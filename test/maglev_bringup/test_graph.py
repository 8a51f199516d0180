"""maglev_bringup.graph: the rig client's real-time time base (no graph running)."""

import os

import numpy as np
import pytest

from maglev_bringup import graph as G
from maglev_msgs.msg import MoveProgress, StateEstimate

PERIOD = 1e-3
#: s, wall-clock stamp of the board's sample 0 (the estimates' stamps in real time)
ANCHOR = 1.8e9
#: s, what a float64 wall-clock stamp resolves there (two of its units)
RESOLUTION = 2 * float(np.spacing(ANCHOR))


def _estimate(seq: int, stamp: float) -> StateEstimate:
    msg = StateEstimate()
    msg.seq = seq
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(round(stamp * 1e9)), 10**9)
    return msg


def _progress(stamp: float) -> MoveProgress:
    msg = MoveProgress()
    msg.move_id = 1
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(round(stamp * 1e9)), 10**9)
    return msg


@pytest.fixture
def client():
    c = G.RigClient(f"graph_time_{os.getpid()}", use_sim_time=False, truth=False, period=PERIOD)
    yield c
    c.close()


def test_real_time_stamps_map_to_the_samples_time_with_one_copy_of_the_history(client, monkeypatch):
    """Without a ground truth (the hosted board emulator), a stamp maps to ``seq * period`` of
    the estimate with the nearest stamp, plus the stamp's distance from it. ``progress_reports``
    maps every report from one copy of the estimates: a copy per report held the GIL of the
    process that hosts the board for seconds, and the board sent no sample for 20 ms (the
    real-time board demo landed in FAULT)."""
    # samples 1000..2999, the transport 0.3 ms late on each stamp's own clock
    seqs = np.arange(1000, 3000)
    for s in seqs:
        client._on_estimate(_estimate(int(s), ANCHOR + s * PERIOD + 3e-4))
    stamps = ANCHOR + np.array([1000, 1500.2, 1500.7, 2999, 3010]) * PERIOD + 3e-4
    expect = np.array([1.000, 1.5002, 1.5007, 2.999, 3.010])     # the nearest sample's time + rest
    np.testing.assert_allclose(client.sample_times(stamps), expect, rtol=0, atol=RESOLUTION)
    assert client.sample_time(float(stamps[1])) == pytest.approx(1.5002, abs=RESOLUTION)
    for t in stamps[::2]:
        client._on_progress(_progress(float(t)))
    copies = []
    estimates = client.estimates
    monkeypatch.setattr(client, "estimates", lambda: copies.append(1) or estimates())
    reports = client.progress_reports()
    assert [t for t, _ in reports] == pytest.approx(expect[::2].tolist(), abs=RESOLUTION)
    assert all(isinstance(t, float) for t, _ in reports)
    assert len(copies) == 1


def test_a_stamp_before_any_estimate_has_no_time(client):
    assert np.isnan(client.sample_time(ANCHOR))
    assert np.isnan(client.sample_times([ANCHOR, ANCHOR + 1.0])).all()
