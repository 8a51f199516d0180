"""The console's server-side decimation (maglev_console.frames): what a 50 Hz frame keeps
of a 1 kHz topic."""

import threading

import numpy as np

from maglev_console.frames import Series, decimate


def test_decimate_keeps_each_bucket_extremes_in_their_order():
    t = np.arange(20) * 1e-3
    rising = np.linspace(0.0, 1.0, 20)
    spike = np.zeros(20)
    spike[7] = -5.0  # a 1-sample dip between two frames must still show
    rows = np.column_stack([t, rising, spike, rising[::-1]])
    out = decimate(rows)
    assert out.shape == (2, 4)
    assert out[:, 0].tolist() == [0.0, 0.019]  # first and last sample time
    assert out[:, 1].tolist() == [0.0, 1.0]    # min came first
    assert out[:, 2].tolist() == [0.0, -5.0]   # the dip (sample 7) came after the max (sample 0): max first
    assert out[:, 3].tolist() == [1.0, 0.0]    # max came first


def test_decimate_passes_one_or_two_samples_through():
    rows = np.array([[0.0, 1.0], [0.001, 2.0]])
    assert np.array_equal(decimate(rows), rows)
    assert np.array_equal(decimate(rows[:1]), rows[:1])


def test_series_window_restart_and_threaded_adds():
    s = Series(("a",), window=1.0)
    writer = threading.Thread(target=lambda: [s.add(k * 1e-3, float(k)) for k in range(3000)])
    writer.start()
    writer.join()
    new = s.flush()
    assert new.shape == (2, 2) and new[-1].tolist() == [2.999, 2999.0] and new[0, 1] == 0.0
    for k in range(3000, 4000):
        s.add(k * 1e-3, 0.0)
    s.flush()
    h = s.history()
    assert h[0, 0] >= h[-1, 0] - 1.0 and h[-1, 0] == 3.999  # only the last window kept
    assert not s.restarted
    s.add(0.0, 7.0)  # the rig restarted: its clock begins again
    s.flush()
    assert s.restarted and s.history().tolist() == [[0.0, 7.0]]
    assert s.flush().shape == (0, 2) and not s.restarted
