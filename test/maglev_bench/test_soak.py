"""./maglev soak machinery: a short soak reports memory, drift and deadline keys (no timing asserted)."""

import json
import os
import signal
import threading
import time

import numpy as np
import pytest

from maglev_bringup import cli


@pytest.mark.graph
@pytest.mark.slow
def test_soak_reports_memory_drift_and_deadlines(ros_env, capsys):
    cli.main(["soak", "--minutes", "0.1", "--window", "2", "--json", "-q"])
    res = json.loads(capsys.readouterr().out)
    assert res.get("ok"), res
    mem = res["memory"]
    assert set(mem["rss_start_bytes"]) == set(mem["rss_end_bytes"]) and mem["growth_percent"]
    assert len(res["estimate"]["drift_m"]) == 3
    for key in ("missing_commands", "late_commands", "estimator_seq_gaps", "steps"):
        assert key in res["deadlines"], key
    assert "levitating_at_end" in res and "touched_pole_face" in res


@pytest.mark.graph
@pytest.mark.slow
def test_soak_records_the_run_into_a_bag(ros_env, capsys, tmp_path):
    """``--bag``: the recorder records every configured topic for the whole soak; the
    bag is closed complete and its raw samples span the soaked sim time."""
    bag = tmp_path / "soak_bag"
    rc = cli.main(["soak", "--minutes", "0.1", "--window", "2", "--json", "-q", "--bag", str(bag)])
    res = json.loads(capsys.readouterr().out)
    assert res.get("ok"), res
    info = res["bag"]
    assert info["complete"] and info["problems"] == [], info
    assert info["files"] == 1  # 16 s of sim time < split_duration 60 s
    raw = next(v["count"] for k, v in info["topics"].items() if k.endswith("/raw_sample"))
    # lift-off + 10 s warm-up + 6 s soaked, at 1 kHz (the recorder may lose a few upstream
    # on a loaded machine: counted, not asserted)
    assert raw >= 16_000 * 0.9
    assert info["duration_s"] >= 16.0
    for name in ("raw_sample", "ground_truth", "state_estimate", "actuator_command", "controller_status"):
        assert any(k.endswith("/" + name) and v["count"] > 0 for k, v in info["topics"].items()), name
    rec = info["recorder"]
    assert rec["source"].startswith("metadata.yaml") and {"dropped", "middleware_gaps"} <= set(rec)
    assert info["size_bytes"] == sum(p.stat().st_size for p in bag.iterdir())
    # the estimate windows come from the bag (the soak subscribed to no 1 kHz topic):
    # 6 s soaked in windows of 2 s, each of at most its 2000 samples (fewer by what was lost
    # upstream, which a loaded machine makes); levitating, the estimate's error is its
    # noise, ~33 um RMS per axis
    wins = res["estimate"]["windows"]
    assert len(wins) == 3 and all(0 < w["n"] <= 2000 for w in wins), wins
    assert max(res["estimate"]["max_rms_error_m"]) < 1e-4
    assert res["touched_pole_face"] is False and res["deadlines"]["steps_per_second_median"] > 0
    assert rc in (0, 1) and res["passed"] == (rc == 0)


@pytest.mark.graph
@pytest.mark.slow
def test_soak_stops_cleanly_on_sigterm(ros_env, capsys, tmp_path):
    """SIGTERM while recording: the soak ends early, stops the graph (every node exits
    by itself), and reports; the bag is closed complete, no recovery needed."""
    bag = tmp_path / "soak_bag"
    handler = signal.getsignal(signal.SIGTERM)

    def terminate_once_recording():
        deadline = time.monotonic() + 300.0
        while not (bag / "metadata.yaml").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)
        os.kill(os.getpid(), signal.SIGTERM)

    killer = threading.Thread(target=terminate_once_recording, daemon=True)
    killer.start()
    rc = cli.main(["soak", "--minutes", "30", "--json", "-q", "--bag", str(bag)])
    killer.join(5.0)
    res = json.loads(capsys.readouterr().out)
    assert rc == 1 and res["interrupted"] == "SIGTERM" and not res["ok"], res
    assert res["sim_minutes_done"] < 30
    assert all(code == 0 for code in res["exit_codes"].values()), res["exit_codes"]
    info = res["bag"]
    assert info["complete"] and info["problems"] == [] and info["recorder"]["dropped"] == 0, info
    assert info["message_count"] > 0
    assert signal.getsignal(signal.SIGTERM) is handler  # the soak's handler is gone again


def test_stop_request_takes_one_signal_then_the_defaults():
    """The first SIGINT/SIGTERM is recorded, a second one interrupts; the handlers are restored."""
    from maglev_bench.soak import StopRequest

    before = signal.getsignal(signal.SIGINT)
    with StopRequest() as stop:
        assert not stop
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)
        assert stop and stop.signal == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
    assert signal.getsignal(signal.SIGINT) is before
    with StopRequest() as stop:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        assert stop.signal == "SIGINT"
    assert signal.getsignal(signal.SIGINT) is before


@pytest.mark.graph
@pytest.mark.slow
def test_soak_rejects_bad_arguments(capsys, tmp_path):
    assert cli.main(["soak", "--minutes", "0"]) == 2
    assert cli.main(["soak", "--window", "0"]) == 2
    assert cli.main(["soak", "--pace", "-1"]) == 2
    assert "pace = -1.0: expected a finite value >= 0" in capsys.readouterr().err
    assert cli.main(["soak", "--bag", str(tmp_path)]) == 2  # exists
    assert "expected a directory that does not exist yet" in capsys.readouterr().err


def _recorded_soak(path, store, errors, lost_estimates=(), contact_at=None, jitter_ns=lambda k: 0):
    """A bag as a soak's recorder leaves it: ``ground_truth`` and ``state_estimate`` of
    rig ``rig`` at 1 kHz from sim time 1 s (each stamp off its period's grid by
    ``jitter_ns(k)``), the estimate off the truth by ``errors(k)`` (x, y, z) at sample k."""
    from maglev_analysis.bagwriter import SplitBagWriter

    T = store.types
    w = SplitBagWriter(path, store, fsync=False, clock=lambda: 0.0)
    hg = w.add_topic("/rig/ground_truth", "maglev_msgs/msg/GroundTruth")
    he = w.add_topic("/rig/state_estimate", "maglev_msgs/msg/StateEstimate")
    for k in range(3000):
        ns = 1_000_000_000 + k * 1_000_000 + jitter_ns(k)
        header = T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id="")
        truth = np.zeros(11)
        truth[[0, 2, 4]] = (-5e-3 + 1e-6 * k, 2e-4, -1e-4)
        g = T["maglev_msgs/msg/GroundTruth"](
            header=header, seq=k, state=truth, disturbance_force=np.zeros(3), hall_drift=np.zeros(4),
            resistance=10.0, pole_contact=k == contact_at, on_support=False)
        w.write(hg, ns, bytes(store.serialize_cdr(g, "maglev_msgs/msg/GroundTruth")))
        if k in lost_estimates:
            continue
        est = np.zeros(9)
        est[[0, 2, 4]] = truth[[0, 2, 4]] + np.asarray(errors(k))
        e = T["maglev_msgs/msg/StateEstimate"](
            header=header, seq=k, state=est, state_std=np.zeros(9), current=0.9,
            slider_position=np.zeros(2), hall_bias=np.zeros(4), resistance_drift=0.0, nis=1.0,
            nis_threshold=9.0, valid=True, fault=0, fault_detail="")
        w.write(he, ns + 1, bytes(store.serialize_cdr(e, "maglev_msgs/msg/StateEstimate")))
        if k == 1500:
            w.rotate()                    # a split: a window spans two files
    w.close()


def test_estimate_windows_from_the_bag_join_truth_and_estimate_by_seq(tmp_path):
    """``--bag``: the windows come from the recorded truth and estimates, joined by seq;
    a sample whose estimate was lost upstream is left out, a split changes nothing."""
    from maglev_analysis import bagio
    from maglev_bench.soak import estimate_windows

    store = bagio.typestore()
    bag = tmp_path / "soak_bag"
    # x error 10 um before sample 1500 (sim time 2.5 s), 30 um after; y -20 um; z +-50 um
    lost = set(range(1700, 1750))
    _recorded_soak(bag, store, lambda k: (1e-5 if k < 1500 else 3e-5, -2e-5, 5e-5 * (-1) ** k),
                   lost_estimates=lost)
    # measured from 1.5 s (after "warm-up") to 3.5 s, 1 s windows; wall clock 2 s per sim second
    progress = [(100.0 + 2.0 * (t - 1.0), t) for t in (1.0, 2.0, 3.0, 4.0)]
    wins, touched = estimate_windows(bag, "rig", 1.5, 3.5, 1.0, 1e-3, progress)
    assert touched is False
    assert [w["t0"] for w in wins] == [1.5, 2.5]
    assert [w["n"] for w in wins] == [1000, 1000 - len(lost)]   # samples 500..1499, 1500..2499
    np.testing.assert_allclose(wins[0]["mean_m"], [1e-5, -2e-5, 0.0], atol=1e-12)
    np.testing.assert_allclose(wins[0]["rms_m"], [1e-5, 2e-5, 5e-5], rtol=1e-9)
    np.testing.assert_allclose(wins[1]["mean_m"], [3e-5, -2e-5, 0.0], atol=1e-12)
    np.testing.assert_allclose(wins[1]["rms_m"], [3e-5, 2e-5, 5e-5], rtol=1e-9)
    # 1000 steps in 2 s of wall time
    assert [w["steps_per_second"] for w in wins] == pytest.approx([500.0, 500.0], rel=1e-9)
    # the second window's first stamp a nanosecond before its edge (the sim's time is a sum
    # of periods): each window still holds exactly its 1000 samples
    bag3 = tmp_path / "jitter"
    _recorded_soak(bag3, store, lambda k: (0.0, 0.0, 0.0), jitter_ns=lambda k: -1 if k == 1500 else 0)
    assert [w["n"] for w in estimate_windows(bag3, "rig", 1.5, 3.5, 1.0, 1e-3)[0]] == [1000, 1000]
    bag2 = tmp_path / "touched"
    _recorded_soak(bag2, store, lambda k: (0.0, 0.0, 0.0), contact_at=2999)
    assert estimate_windows(bag2, "rig", 1.5, 3.5, 1.0, 1e-3)[1] is True
    assert estimate_windows(bag2, "other_rig", 1.5, 3.5, 1.0, 1e-3) == ([], False)
