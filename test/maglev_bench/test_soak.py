"""./maglev soak machinery: a short soak reports memory, drift and deadline keys (no timing asserted)."""

import json
import os
import signal
import threading
import time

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
