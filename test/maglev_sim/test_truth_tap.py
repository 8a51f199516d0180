"""maglev_sim.truth_tap: the board emulator's ground truth and disturbances through a shared file."""
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from maglev_model.validation import ParameterError
from maglev_sim.board_emulator import BoardConfig, _make_command, make_rig
from maglev_sim.engine import FORCE_KINDS as KINDS
from maglev_sim.truth_tap import COLUMNS, TruthStore, TruthTap

DT = 1e-3


@pytest.fixture
def store(tmp_path):
    s = TruthStore.create(64, directory=str(tmp_path))
    yield s
    s.close(remove=True)


def _coil_off():
    return _make_command(0.0, (0.0, 0.0), False)


def test_every_tick_is_one_row_equal_to_the_rigs_truth(store):
    tap = TruthTap(make_rig(BoardConfig()), store)
    peer = TruthStore.open(store.path)           # the watcher's own mapping
    truths = [tap.rig.truth(with_faults=False)]
    for _ in range(5):
        tap.step(_coil_off(), DT)
        truths.append(tap.rig.truth(with_faults=False))
    rows = peer.copy()
    assert rows.shape == (6, COLUMNS)
    np.testing.assert_array_equal(rows[:, 0], [tr.t for tr in truths])
    np.testing.assert_array_equal(rows[:, 1], np.arange(6))
    np.testing.assert_array_equal(rows[:, 2:13], np.array([tr.state for tr in truths]))
    np.testing.assert_array_equal(rows[:, 17], 1.0)          # resting on the support, coil off
    np.testing.assert_array_equal(rows[:, 18], rows[:, 0])   # the stamp is board time
    np.testing.assert_array_equal(peer.last(), rows[-1])
    peer.close()


def test_a_full_file_takes_no_more_rows(tmp_path):
    s = TruthStore.create(3, directory=str(tmp_path))
    try:
        for k in range(3):
            assert s.append(np.full(COLUMNS, float(k)))
        assert not s.append(np.full(COLUMNS, 9.0)) and s.full()
        np.testing.assert_array_equal(s.copy()[:, 0], [0.0, 1.0, 2.0])
    finally:
        s.close(remove=True)
    assert not s.path.exists()


def test_a_file_of_the_wrong_size_is_named(tmp_path):
    s = TruthStore.create(4, directory=str(tmp_path))
    with open(s.path, "ab") as f:
        f.write(b"\0" * 8)
    with pytest.raises(ParameterError, match=r"truth file .*: size .* expected .* for its 4 rows"):
        TruthStore.open(s.path)
    s.close(remove=True)


def _ticking(tap, stop):
    def run():
        while not stop.is_set():
            tap.step(_coil_off(), DT)
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_a_disturbance_is_taken_between_ticks_and_acts_at_its_start(tmp_path):
    """A posted impulse is scheduled by the board thread; the truth rows carry its force over
    [start, start + duration) and no other time (SPEC section 7: 0.10 N, 10 ms)."""
    big = TruthStore.create(100_000, directory=str(tmp_path))
    tap = TruthTap(make_rig(BoardConfig()), big)
    stop = threading.Event()
    th = _ticking(tap, stop)
    try:
        while big.count() < 5:
            time.sleep(0.001)
        start = float(big.last()[0]) + 0.0505     # between two ticks: exactly 10 ticks in the pulse
        assert big.post(KINDS.index("impulse"), (0.10, 0.0, 0.0), start, 0.01) == (True, "")
        while big.last()[0] < start + 0.1:
            time.sleep(0.001)
    finally:
        stop.set()
        th.join()
    rows = big.copy()
    big.close(remove=True)
    on = np.flatnonzero(np.any(rows[:, 13:16] != 0.0, axis=1))
    np.testing.assert_array_equal(on, np.arange(on[0], on[0] + 10))    # 10 ticks of 1 ms, in a row
    assert 0.0 < rows[on[0], 0] - start < DT                            # the first tick in it
    np.testing.assert_array_equal(rows[on, 13], 0.10)
    np.testing.assert_array_equal(rows[on, 14:16], 0.0)


def test_a_start_the_rig_has_passed_is_refused_with_the_reason(store):
    tap = TruthTap(make_rig(BoardConfig()), store)
    for _ in range(20):
        tap.step(_coil_off(), DT)
    ok, reason = tap.inject(KINDS.index("impulse"), (0.1, 0.0, 0.0), 0.005, 0.01)
    assert not ok and reason.startswith("start_time = 0.005") and "0.02" in reason
    assert tap.inject(KINDS.index("impulse"), (0.1, 0.0, 0.0), -1.0, 0.01) == (True, "")
    assert tap.inject(7, (0.1, 0.0, 0.0), -1.0, 0.01)[1].startswith("kind = 7")
    # through the file: the board thread answers, the watcher reads the same reason
    stop = threading.Event()
    th = _ticking(tap, stop)
    try:
        got = store.post(KINDS.index("step"), (0.1, 0.0, 0.0), 0.001, 0.0)
    finally:
        stop.set()
        th.join()
    assert got[0] is False and got[1].startswith("start_time = 0.001")


def test_an_unanswered_request_says_so(store):
    ok, reason = store.post(0, (0.1, 0.0, 0.0), -1.0, 0.01, timeout=0.05)
    assert not ok and reason == "no answer from the board emulator within 0.05 s"
    assert store.post(0, (0.1, 0.0, 0.0), -1.0, 0.01, timeout=0.05) == (
        False, "a previous disturbance request is still unanswered")


def test_the_emulator_refuses_a_bad_override_by_its_config_key():
    r = subprocess.run([sys.executable, "-m", "maglev_sim.board_emulator", "--lockstep-wait", "-1",
                        "--duration", "0.01"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert "timing.lockstep_wait = -1" in r.stderr, r.stderr
