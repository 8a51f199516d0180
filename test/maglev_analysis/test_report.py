"""Metrics (pure), bag reports (``maglev_analysis.report``) and ``./maglev analyze``."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from maglev_analysis import bagio
from maglev_analysis import metrics as M
from maglev_analysis.bagwriter import SplitBagWriter

# ----------------------------------------------------------------------------
# metrics


def test_analysis_max_abs_and_window():
    t = np.linspace(0, 1, 101)
    s = np.sin(2 * np.pi * t)
    assert M.max_abs(s) == pytest.approx(1.0, abs=1e-3)
    assert M.max_abs(s, t, 0.0, 0.1) == pytest.approx(np.sin(0.2 * np.pi))
    assert M.max_abs(s, t, 0.0, 1.0, baseline=-1.0) == pytest.approx(2.0, abs=1e-3)
    assert math.isnan(M.max_abs(s, t, 2.0, 3.0))
    two = np.column_stack([s, 2 * s])
    np.testing.assert_allclose(M.max_abs(two), [1.0, 2.0], atol=2e-3)
    tw, sw = M.window(t, s, 0.5, 0.6)
    assert tw[0] == pytest.approx(0.5) and tw[-1] == pytest.approx(0.6) and sw.size == 11


def test_analysis_settling_time_exponential():
    t = np.arange(0, 5, 1e-3)
    x = np.exp(-t / 0.2)
    # |x| <= 0.01 from t = 0.2 ln 100
    assert M.settling_time(x, t, 0.01, final=0.0) == pytest.approx(0.2 * math.log(100), abs=2e-3)
    assert M.settling_time(x, t, 0.01, final=0.0, t_start=0.5) == pytest.approx(0.2 * math.log(100) - 0.5,
                                                                                 abs=2e-3)
    assert M.settling_time(x, t, 0.01, final=0.0, t_start=1.0) == 0.0  # settled before the window
    assert M.settling_time(np.zeros_like(t), t, 0.01) == 0.0
    assert math.isnan(M.settling_time(t, t, 0.01, final=0.0))  # never settles
    with pytest.raises(ValueError):
        M.settling_time(x, t, 0.0)


def test_analysis_ring_down_time_damped_sine():
    sigma, w = 2.58, 15.0  # the LQR's horizontal poles (SPEC section 7)
    t = np.arange(0, 4, 1e-4)
    y = np.exp(-sigma * (t - 1.0)) * np.sin(w * (t - 1.0)) * (t >= 1.0)
    rd = M.ring_down_time(y, t, 0.1, t_start=1.0)
    peak_t, peak = M.peak(y, t, 1.0)
    # the last time the swing reaches 10 % of the peak: envelope e^{-sigma tau} = 0.1 peak
    tau = math.log(1.0 / (0.1 * peak)) / sigma
    assert abs(rd - tau) < math.pi / w  # within half a period of the envelope crossing
    assert 0.5 < rd < 1.0  # "about 0.9 s" (SPEC section 7)
    assert math.isnan(M.ring_down_time(np.sin(t), t, 0.1))  # never rings down
    assert M.ring_down_time(y + 0.5, t, 0.1, t_start=1.0, baseline=0.5) == pytest.approx(rd)
    with pytest.raises(ValueError):
        M.ring_down_time(y, t, 1.5)


def test_analysis_residual_swing_rms_final():
    t = np.arange(0, 6, 1e-3)
    y = 1e-3 + 2e-4 * np.sin(2 * np.pi * 2.5 * t)
    z = np.zeros_like(t)
    assert M.residual_swing(t, y, 2.0) == pytest.approx(2e-4, rel=1e-3)
    np.testing.assert_allclose(M.residual_swing(t, np.column_stack([y, z]), 2.0), [2e-4, 0.0], rtol=1e-3, atol=1e-9)
    assert math.isnan(M.residual_swing(t, y, 10.0))
    with pytest.raises(ValueError):
        M.residual_swing(t, y, 2.0, window=(2.0, 1.0))
    assert M.rms_error(np.sin(2 * np.pi * t)) == pytest.approx(1 / math.sqrt(2), rel=1e-3)
    assert M.rms_error(y, 1e-3, t, 1.0, 5.0) == pytest.approx(2e-4 / math.sqrt(2), rel=1e-3)
    assert M.final_error(t, 0.0, t, duration=0.5) == pytest.approx(t[-1] - 0.25, abs=1e-3)
    assert M.final_error([1.0, 2.0, 3.0]) == 3.0
    assert M.overshoot([0.0, 1.2, 1.0], 1.0, 0.0) == pytest.approx(0.2)


def test_analysis_sequence_and_latency():
    g = M.sequence_gaps([0, 1, 2, 4, 5, 5, 3, 7])
    assert g == {"received": 8, "first": 0, "last": 7, "missing": 1, "duplicates": 1, "out_of_order": 1,
                 "stride": 1}
    assert M.sequence_gaps([])["received"] == 0
    # a stream published every 10th sample (ground truth, truth_decimation 10): two lost
    d = M.sequence_gaps([0, 10, 20, 50, 60])
    assert d["stride"] == 10 and d["missing"] == 2
    lat = M.latency_stats([1e-4, 2e-4, 3e-4, 2e-3], deadline=1e-3)
    assert lat["count"] == 4 and lat["deadline_misses"] == 1 and lat["max"] == 2e-3
    d = M.deadline_stats([0, 1, 2, 3], [0.0, 0.001, 0.002, 0.003], [0, 1, 3], [0.0002, 0.0012, 0.0041], 1e-3)
    assert d["unanswered"] == 1 and d["commands"]["missing"] == 1
    assert d["latency"]["deadline_misses"] == 1


# ----------------------------------------------------------------------------
# a synthetic run written as a bag, analysed, and checked against the demo's definitions


def _stamp_of(store, t):
    sec = int(math.floor(t + 1e-12))
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 10**9:
        sec, nsec = sec + 1, nsec - 10**9
    return store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), sec + nsec * 1e-9


def synthetic_run(dt=1e-3, T=7.5):
    """Arrays of a run: lift-off, an impulse, a 250 mm move, landing."""
    n = int(round(T / dt))
    k = np.arange(n)
    t_nominal = k * dt
    mode = np.zeros(n, dtype=np.int64)
    mode[t_nominal >= 0.5] = 1
    mode[t_nominal >= 0.8] = 2
    mode[t_nominal >= 7.0] = 3
    truth = np.zeros((n, 11))
    lev = t_nominal >= 0.8
    truth[:, 0] = np.where(t_nominal < 0.5, 1.5e-3, np.where(lev, 2e-4 * np.exp(-(t_nominal - 0.8) / 0.05), 1e-3))
    truth[:, 6] = 0.765
    imp = 1.0
    after = np.clip(t_nominal - imp, 0, None) * (t_nominal >= imp)
    truth[:, 2] = 1.1e-3 * np.exp(-2.58 * after) * np.sin(15.0 * after)
    truth[:, 4] = 1.5e-3 * np.exp(-2.58 * after) * np.sin(15.0 * after)
    t_move, dur, dist = 2.5, 1.9, 0.25
    s = np.clip((t_nominal - t_move) / dur, 0, 1)
    ys = dist * (3 * s**2 - 2 * s**3) + 2.0e-5 * (s >= 1)  # 20 um final error
    truth[:, 7] = ys
    truth[:, 8] = np.gradient(ys, dt)
    post = np.clip(t_nominal - (t_move + dur), 0, None) * (t_nominal >= t_move + dur)
    truth[:, 2] += 1.5e-4 * np.exp(-1.0 * post) * np.sin(15.7 * post) * (t_nominal >= t_move + dur)
    force = np.zeros((n, 3))
    force[(t_nominal >= imp - 1e-9) & (t_nominal < imp + 0.01 - 1e-9)] = [0.10, 0.15, 0.20]
    rng = np.random.default_rng(0)
    est = np.zeros((n, 9))
    est[:, [0, 1, 2, 3, 4, 5]] = truth[:, [0, 1, 2, 3, 4, 5]] + rng.normal(0, 1e-5, (n, 6))
    ref = np.where(t_nominal < t_move, 0.0, np.where(t_nominal >= t_move + dur, dist, ys))
    return dict(n=n, dt=dt, k=k, t_nominal=t_nominal, mode=mode, truth=truth, force=force, est=est,
                ref=ref, t_move=t_move, dur=dur, dist=dist, imp=imp)


def write_synthetic_bag(path, run, topics=("raw_sample", "ground_truth", "state_estimate",
                                             "actuator_command", "controller_status", "move_progress")):
    store = bagio.typestore()
    T = store.types
    w = SplitBagWriter(path, store)
    h = {name: w.add_topic(f"/{name}", f"maglev_msgs/msg/{cls}") for name, cls in (
        ("raw_sample", "RawSample"), ("ground_truth", "GroundTruth"), ("state_estimate", "StateEstimate"),
        ("actuator_command", "ActuatorCommand"), ("controller_status", "ControllerStatus"),
        ("move_progress", "MoveProgress")) if name in topics}
    Header = T["std_msgs/msg/Header"]
    f64 = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
    stamps = np.zeros(run["n"])
    wall0 = 1.7e9
    for k in range(run["n"]):
        tn = run["t_nominal"][k]
        st, t = _stamp_of(store, tn)
        stamps[k] = t
        hdr = Header(stamp=st, frame_id="magnet")
        recv = int((wall0 + tn) * 1e9)
        tr = run["truth"][k]
        if "raw_sample" in h:
            m = T["maglev_msgs/msg/RawSample"](
                header=hdr, seq=k, period=run["dt"], current=tr[6], hall=f64([1.25] * 4),
                slider_position=f64([tr[7], 0.0]), slider_velocity=f64([tr[8], 0.0]), coil_voltage=3.5,
                slider_command=f64([tr[8], 0.0]), enabled=True, flags=0)
            w.write(h["raw_sample"], recv, store.serialize_cdr(m, "maglev_msgs/msg/RawSample"))
        if "ground_truth" in h:
            m = T["maglev_msgs/msg/GroundTruth"](
                header=hdr, seq=k, state=f64(tr), disturbance_force=f64(run["force"][k]),
                hall_drift=f64([0.0] * 4), resistance=4.57, pole_contact=False,
                on_support=bool(run["mode"][k] == 0))
            w.write(h["ground_truth"], recv + 1000, store.serialize_cdr(m, "maglev_msgs/msg/GroundTruth"))
        if "state_estimate" in h:
            m = T["maglev_msgs/msg/StateEstimate"](
                header=hdr, seq=k, state=f64(run["est"][k]), state_std=f64([1e-5] * 9), current=tr[6],
                slider_position=f64([tr[7], 0.0]), hall_bias=f64([0.0] * 4), resistance_drift=0.0, nis=1.0,
                nis_threshold=20.0, valid=True, fault=0, fault_detail="")
            w.write(h["state_estimate"], recv + 150_000, store.serialize_cdr(m, "maglev_msgs/msg/StateEstimate"))
        if "actuator_command" in h and k != 1234:  # one unanswered sample
            m = T["maglev_msgs/msg/ActuatorCommand"](header=hdr, seq=k, coil_voltage=3.5,
                                                     slider_velocity=f64([0.0, 0.0]), enable=True)
            w.write(h["actuator_command"], recv + 300_000 + (900_000 if k == 2000 else 0),
                    store.serialize_cdr(m, "maglev_msgs/msg/ActuatorCommand"))
        if "controller_status" in h:
            active = run["t_move"] <= tn < run["t_move"] + run["dur"]
            m = T["maglev_msgs/msg/ControllerStatus"](
                header=hdr, seq=k, mode=int(run["mode"][k]), mode_name="", levitation_law="lqg",
                servo_law="two_dof", move_active=bool(active), move_id=1 if tn >= run["t_move"] else 0,
                tracking_error=f64([run["ref"][k] - tr[7], 0.0]), slider_reference=f64([run["ref"][k], 0.0]),
                gap_reference=0.0, voltage_saturated=False, current_limited=False, integrator_clamped=False,
                faults=[], late_estimates=0)
            w.write(h["controller_status"], recv + 310_000, store.serialize_cdr(m, "maglev_msgs/msg/ControllerStatus"))
        if "move_progress" in h and tn >= run["t_move"] and k % 10 == 0:
            end = run["t_move"] + run["dur"]
            running = tn < end + 3.0
            m = T["maglev_msgs/msg/MoveProgress"](
                header=hdr, move_id=1, state=0 if running else 1, fraction=min(1.0, (tn - run["t_move"]) / run["dur"]),
                position_error=f64([run["ref"][k] - tr[7], 0.0]), residual_swing=f64([0.0, 0.0]),
                time_left=max(0.0, end - tn), message="")
            w.write(h["move_progress"], recv + 320_000, store.serialize_cdr(m, "maglev_msgs/msg/MoveProgress"))
        if k % 1500 == 0:
            w.rotate()  # several files, as the recorder writes them
    w.close()
    return stamps


def _offline_metrics(run, stamps):
    from maglev_bringup.offline import Event, OfflineResult, compute_metrics

    n = run["n"]
    mv = {"t": run["t_move"], "accepted": True, "reason": "", "distance": [run["dist"], 0.0],
          "planned_end": run["t_move"] + run["dur"], "start_slider": [0.0, 0.0]}
    events = [Event(0.5, "levitate", {}), Event(run["imp"], "force",
                                                 {"kind": "impulse", "force": [0.10, 0.15, 0.20], "duration": 0.01}),
              Event(run["t_move"], "move", {}), Event(7.0, "land", {})]
    res = OfflineResult(scenario="synthetic", dt=run["dt"], t=stamps, truth=run["truth"], estimate=run["est"],
                        command=np.zeros((n, 3)), enable=np.ones(n, bool), mode=run["mode"].astype(np.int8),
                        current=run["truth"][:, 6], flags=np.zeros(n, np.uint32), force=run["force"],
                        events=events, moves=[mv], requests=[(0.5, "levitate", True, ""), (7.0, "land", True, "")],
                        steps=n, wall_time=1.0)
    return compute_metrics(res)


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory):
    run = synthetic_run()
    path = tmp_path_factory.mktemp("analysis") / "synthetic"
    stamps = write_synthetic_bag(path, run)
    return path, run, stamps


def _assert_same_summary(got, want, where="summary"):
    """``got == want`` key by key, numbers to 1e-9 (the bag's stamps are nanosecond integers)."""
    if isinstance(want, dict):
        assert isinstance(got, dict), where
        assert set(got) == set(want), (where, sorted(set(got) ^ set(want)))
        for key in want:
            _assert_same_summary(got[key], want[key], f"{where}.{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for k, (g, w) in enumerate(zip(got, want)):
            _assert_same_summary(g, w, f"{where}[{k}]")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-9, abs=1e-15), where
    else:
        assert got == want and type(got) is type(want), where


def test_analysis_report_matches_offline_definitions(synthetic_bag):
    """One run, two paths: ``analyze`` of its bag and the offline runner's ``compute_metrics``
    of its arrays give the same summary (same keys, same numbers)."""
    from maglev_analysis.report import analyze

    path, run, stamps = synthetic_bag
    rep = analyze(path)
    s = dict(rep["summary"])
    assert s.pop("source") == "ground_truth"
    assert s.pop("definitions") == "maglev_analysis.metrics.run_summary"
    ref = dict(_offline_metrics(run, stamps))
    assert math.isfinite(ref.pop("steps_per_second"))
    _assert_same_summary(s, ref)
    # ... and they are the run's numbers
    assert s["residual_swing_after"] == "move"
    for axis in ("y", "z"):
        assert 0.5 < s["ring_down_time_s"][axis] < 1.0
    assert s["final_position_error_m"] == pytest.approx(2.0e-5, rel=1e-6)
    assert s["rms_estimation_error_m"]["x"] == pytest.approx(1e-5, rel=0.1)
    d = rep["details"]
    assert d["deadlines"]["raw_sample"]["missing"] == 0
    assert d["deadlines"]["unanswered_samples"] == 1
    lat = d["deadlines"]["latency_receive_s"]
    assert lat["median"] == pytest.approx(3e-4, abs=1e-6)
    assert lat["deadline_misses"] == 1  # the command at k = 2000 came 1.2 ms after its sample
    assert d["deadlines"]["latency_stamp_s"] is None  # sim-time stamps
    assert d["moves"][0]["distance"] == pytest.approx([0.25, 0.0])
    assert d["moves"][0]["planned_end"] == pytest.approx(4.4)
    assert d["tracking_error_m"]["final"]["y"] == pytest.approx(-2.0e-5, rel=1e-6)
    assert d["estimation_error"]["x"]["rms"] == pytest.approx(1e-5, rel=0.1)
    json.dumps(rep, allow_nan=False)


def test_analysis_run_summary_estimation_error_over_finite_estimates():
    """Rows without an estimate (nan) are left out of the rms error; none at all gives None."""
    from maglev_bringup.offline import Event

    run = synthetic_run(T=3.0)
    t, truth, mode = run["t_nominal"], run["truth"], run["mode"]
    events = [Event(0.5, "levitate", {}),
              Event(run["imp"], "force", {"kind": "impulse", "force": [0.10, 0.15, 0.20], "duration": 0.01})]
    requests = [(0.5, "levitate", True, "")]
    flags = np.zeros(t.size, np.uint32)

    def summary(est, **kw):
        return M.run_summary(t, truth, est, mode, kw.pop("flags", flags), events, [], requests, **kw)

    full = summary(run["est"])
    est = run["est"].copy()
    est[::3] = np.nan  # a client that fell behind
    est[t < 1.0, 2] = np.nan  # and no y estimate before 1 s
    part = summary(est)
    lev = (mode == 2) & (t <= t[-1])
    for axis, k in (("x", 0), ("y", 2), ("z", 4)):
        ok = lev & np.isfinite(est[:, k])
        want = math.sqrt(np.mean((est[ok, k] - truth[ok, k]) ** 2))
        assert part["rms_estimation_error_m"][axis] == pytest.approx(want, rel=1e-12)
        assert part["rms_estimation_error_m"][axis] == pytest.approx(full["rms_estimation_error_m"][axis], rel=0.1)
    # everything else is the truth's
    for key in full:
        if key not in ("rms_estimation_error_m", "steady_estimation_error_m"):  # the estimate's
            assert repr(part[key]) == repr(full[key]), key
    none = {"x": None, "y": None, "z": None}
    assert summary(np.full_like(est, np.nan))["rms_estimation_error_m"] == none
    assert summary(None)["rms_estimation_error_m"] == none
    assert summary(run["est"], flags=None)["touched_pole_face"] is None
    assert summary(run["est"], flags=flags | 2 * (t > 2.0))["touched_pole_face"] is True
    assert summary(run["est"], pole_contacts=1)["touched_pole_face"] is True
    with pytest.raises(ValueError, match="estimate shape"):
        summary(run["est"][:, :6])


def test_analysis_plots(synthetic_bag, tmp_path):
    from maglev_analysis.report import load_run, plot_run

    path, _run, _ = synthetic_bag
    files = plot_run(load_run(path), tmp_path / "fig")
    names = {f.rsplit("/", 1)[-1] for f in files}
    assert {"displacement_xyz.png", "conveyance.png", "coil.png", "hall.png", "tracking_error.png",
            "latency.png"} <= names
    for f in files:
        with open(f, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_analysis_robust_to_missing_topics(tmp_path):
    from maglev_analysis.report import analyze

    run = synthetic_run(T=3.0)
    run["mode"][:] = np.where(run["t_nominal"] >= 0.8, 2, 0)
    only_raw = tmp_path / "raw_only"
    write_synthetic_bag(only_raw, run, topics=("raw_sample",))
    rep = analyze(only_raw, plots=tmp_path / "p1")
    assert rep["summary"]["source"] == "state_estimate"
    assert rep["summary"]["rms_estimation_error_m"]["x"] is None
    assert rep["details"]["deadlines"]["raw_sample"]["received"] == run["n"]
    est_status = tmp_path / "est_status"
    write_synthetic_bag(est_status, run, topics=("state_estimate", "controller_status", "raw_sample"))
    rep = analyze(est_status)
    assert rep["summary"]["max_abs_x_m"] == pytest.approx(np.max(np.abs(run["est"][run["mode"] == 2, 0])),
                                                          rel=1e-9)
    assert rep["summary"]["residual_swing_after"] is None  # no ground truth: no impulse, no progress
    with pytest.raises(FileNotFoundError):
        analyze(tmp_path / "nothing")


def test_analysis_cli_json_and_plots(synthetic_bag, tmp_path, ros_env):
    path, run, stamps = synthetic_bag
    out = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "analyze", str(path), "--json",
                          "--plots", str(tmp_path / "figs")], env=ros_env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    ref = _offline_metrics(run, stamps)
    assert rep["summary"]["residual_swing_m"]["y"] == pytest.approx(ref["residual_swing_m"]["y"], rel=1e-9)
    assert rep["summary"]["final_position_error_m"] == pytest.approx(ref["final_position_error_m"], rel=1e-9)
    assert len(rep["plots"]) >= 5
    text = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "analyze", str(path)], env=ros_env,
                          capture_output=True, text=True, timeout=300)
    assert text.returncode == 0 and "residual swing" in text.stdout
    bad = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "analyze", str(tmp_path / "none")],
                         env=ros_env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(1500)  # the demo's own limit is 900 s; on a loaded machine it needs more than 300
def test_analysis_demo_bag_matches_demo_summary(demo_bag, ros_env):
    """./maglev analyze on the demo's bag: the demo's residual swing and final error."""
    bag, demo_summary = demo_bag
    summary = demo_summary["metrics"]
    out = subprocess.run([sys.executable, "-m", "maglev_bringup.cli", "analyze", str(bag), "--json"],
                         env=ros_env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)["summary"]
    # Same functions, same data; the one difference is the move's timing: the demo takes its
    # planned end from the client's sim time at the service call, the bag from the
    # controller's move_progress (stamp + time_left), which can be one sample later. A
    # 1 ms shift of the 0.5-2.5 s window changes the swing by ~0.3 %.
    exact = json.loads(out.stdout)["details"]["moves"][0]["t"] == pytest.approx(
        demo_summary["moves"][0]["t"], abs=1e-9)
    tol = 1e-9 if exact else 0.02
    # the client may miss a few ground_truth samples under load (it is not in the lockstep
    # loop), and so may the recorder's subscription (upstream of the recorder): agree
    # within 1 % of the 0.1 mm targets
    AGREE = 1.0e-6
    for axis in ("y", "z"):
        assert rep["residual_swing_m"][axis] == pytest.approx(summary["residual_swing_m"][axis], rel=tol, abs=AGREE)
    assert rep["final_position_error_m"] == pytest.approx(summary["final_position_error_m"], rel=tol, abs=AGREE)
    details = json.loads(out.stdout)["details"]
    truth = details["deadlines"]["ground_truth"]
    # the peak of |x| is one sample of the 100 Hz ground truth: the same value when neither
    # side lost a sample; when one did (a loaded machine), it may have lost the peak's
    # sample, and the next one is within 5 % of it (x'' dt^2 / 2 at the lift-off overshoot)
    complete = truth["missing"] == 0 and demo_summary["samples"] >= truth["received"]
    assert rep["max_abs_x_m"] == pytest.approx(summary["max_abs_x_m"], rel=1e-9 if complete else 0.05)
    assert int(details["recorder"]["dropped"]) == 0    # the recorder itself wrote all it received


def _old_events(run):
    """Mode requests and force events as ``load_run`` found them before the bulk decoding:
    a Python loop over every sample (the reference of the vectorised search)."""
    from maglev_analysis.report import MODE_ESTOP, MODE_IDLE, MODE_LANDING, MODE_LIFTOFF

    out = []
    prev = int(run.mode[0])
    for k in range(1, run.mode.size):
        m = int(run.mode[k])
        if m == prev:
            continue
        name = {MODE_LIFTOFF: "levitate", MODE_LANDING: "land", MODE_ESTOP: "estop"}.get(m)
        if name == "levitate" and prev != MODE_IDLE:
            name = None
        if name is not None:
            out.append((float(run.t[k]), name))
        prev = m
    active = np.any(run.force != 0.0, axis=1)
    k, n = 0, active.size
    while k < n:
        if not active[k]:
            k += 1
            continue
        start = k
        while k < n and active[k] and np.array_equal(run.force[k], run.force[start]):
            k += 1
        out.append((float(run.t[start]), "force", (float(run.t[k]) - float(run.t[start])) if k < n else 0.0))
    return sorted(out)


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_analysis_fast_path_equals_old_results_on_demo_bag(demo_bag):
    """The bulk-decoded ``analyze`` of the demo's bag is the per-message (rosbags) one to the
    last bit, and its vectorised event and deadline searches equal the old loops."""
    from maglev_analysis.report import analyze, load_run, to_jsonable

    bag, _ = demo_bag
    fast, old = analyze(bag), analyze(bag, reader="rosbags")
    assert json.dumps(fast, sort_keys=True) == json.dumps(old, sort_keys=True)
    run = load_run(bag)
    got = sorted([(e.t, e.action) if e.action != "force" else (e.t, e.action, e.args["duration"])
                  for e in run.events if e.action != "move"])
    assert got == _old_events(run) and any(g[1] == "force" for g in got) and any(g[1] == "land" for g in got)
    # the sample -> command latency and the unanswered samples by dictionaries, as before
    raw, cmd = run.raw, run.command
    recv_of = dict(zip(raw["seq"].tolist(), raw["recv"].tolist()))
    lat = [r - recv_of[q] for q, r in zip(cmd["seq"].tolist(), cmd["recv"].tolist()) if q in recv_of]
    assert fast["details"]["deadlines"]["latency_receive_s"] == to_jsonable(
        M.latency_stats(lat, deadline=run.period))
    answered = set(cmd["seq"].tolist())
    assert fast["details"]["deadlines"]["unanswered_samples"] == sum(1 for q in raw["seq"].tolist()
                                                                     if q not in answered)


def test_moving_average_closed_forms():
    from maglev_analysis.metrics import moving_average

    t = np.arange(0.0, 5.0, 1e-3)
    np.testing.assert_allclose(moving_average(np.full(t.size, 3.0), t, 1.0), 3.0)
    ma = moving_average(2.0 * t, t, 1.0)
    # a ramp's trailing 1 s mean lags it by half the window (n = 1000 samples: 0.4995 s)
    np.testing.assert_allclose(ma[1000:], 2.0 * (t[1000:] - 0.4995), atol=1e-9)
    assert ma[0] == 0.0 and ma[9] == pytest.approx(2.0 * t[:10].mean())
