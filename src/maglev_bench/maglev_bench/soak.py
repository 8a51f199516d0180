"""Soak: ``minutes`` of simulated time in lockstep at 1 kHz (``./maglev soak``).

The shipped lockstep graph (:func:`.graphrun.shipped`) levitates
the ball for the whole run. Reported:

- ``memory``: RSS of every process after lift-off + warm-up vs at the end,
  growth in %, and the RSS trend per window (target: growth <= 5 %);
- ``estimate``: estimate - truth of x, y, z per window of ``window`` s sim
  time (mean, RMS), ``drift`` = last window's mean error - first window's;
- ``deadlines``: in lockstep a deadline miss is a command that did not come
  within ``command_timeout`` (the sim's ``missing_commands``), plus late
  commands, the estimator's seq gaps, the controller's late estimates, and
  steps per wall second per window (min, median);
- ``levitating_at_end``, ``touched_pole_face``;
- with ``bag``: the recorder records every topic of its configuration
  (``config/recorder.yaml``) for the whole run into that bag directory, and
  ``bag`` reports its files, size, message counts and the recorder's losses
  (:func:`maglev_analysis.bagtools.bag_info`), read once the graph stopped
  and the recorder closed the bag. This is how an hour of the simulated rig
  is recorded in lockstep (issue 23: ``./maglev soak --minutes 60 --bag DIR``).

``pace`` sets the sim's ``lockstep_max_rate`` (periods per wall second at most;
0 = as fast as the graph goes); None keeps the shipped graph's pacing
(:data:`maglev_bringup.graph.RECORDING_MAX_RATE` when recording, else none).

Without ``bag`` the errors are computed on the fly in a small node (truth kept by
seq for the last 4096 samples), so memory of the soak itself stays flat. With
``bag`` the soak subscribes to no per-sample topic: it follows the sim time by the
controller's status (100 Hz) and computes the windows from the bag once the
recorder closed it (:func:`estimate_windows`), so that its own client does not load
the graph it measures (on the 1 kHz topics it took 0.4 of a core, as much as the
recorder).

SIGINT (Ctrl-C) or SIGTERM ends the soak early and cleanly (:class:`StopRequest`):
the measurement loop ends at its next check (within a second; a signal during the
lift-off takes effect once the ball levitates, at most ``levitate_timeout``), the
graph is stopped as at the normal end (the recorder closes its bag), and the
report is made of what was measured, with ``interrupted`` naming the signal and
``ok`` false. A second signal is not caught (SIGINT: ``KeyboardInterrupt``, the
graph still stopped; SIGTERM: the default, the children end by their
``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import math
import signal
import threading
import time
from pathlib import Path

import numpy as np

from maglev_ros.stamps import stamp_seconds

from .common import finite, load_average, median
from .graphrun import measure_graph, shipped


class ErrorTap:
    """Subscribes ground_truth and state_estimate; per-window estimate error statistics."""

    def __init__(self, probe, window: float):
        from maglev_msgs.msg import GroundTruth, StateEstimate
        from maglev_ros.qos import CONTROL, STATUS

        self.window = window
        self.lock = threading.Lock()
        self.truth: dict[int, tuple] = {}
        self.order: list[int] = []
        self.windows: list[dict] = []
        self._acc = None
        self.touched = False
        self.last_t = math.nan
        self.last_seq = -1
        probe.node.create_subscription(GroundTruth, "ground_truth", self._on_truth, STATUS)
        probe.node.create_subscription(StateEstimate, "state_estimate", self._on_est, CONTROL)

    def _on_truth(self, msg) -> None:
        s = msg.state
        t = stamp_seconds(msg.header.stamp)
        with self.lock:
            self.truth[msg.seq] = (t, s[0], s[2], s[4])
            self.order.append(msg.seq)
            if len(self.order) > 4096:
                for k in self.order[:1024]:
                    self.truth.pop(k, None)
                del self.order[:1024]
            self.touched = self.touched or bool(msg.pole_contact)
            self.last_t = t
            self.last_seq = msg.seq

    def _on_est(self, msg) -> None:
        with self.lock:
            tr = self.truth.get(msg.seq)
            if tr is None:
                return
            t = tr[0]
            e = np.array([msg.state[0] - tr[1], msg.state[2] - tr[2], msg.state[4] - tr[3]])
            acc = self._acc
            if acc is None or t >= acc["t0"] + self.window:
                if acc is not None and acc["n"]:
                    self.windows.append(self._close(acc))
                acc = self._acc = {"t0": t, "n": 0, "sum": np.zeros(3), "sq": np.zeros(3),
                                   "wall0": time.monotonic(), "seq0": msg.seq, "seq": msg.seq}
            acc["n"] += 1
            acc["sum"] += e
            acc["sq"] += e * e
            acc["seq"] = msg.seq

    @staticmethod
    def _close(acc) -> dict:
        n = acc["n"]
        wall = time.monotonic() - acc["wall0"]
        return {"t0": acc["t0"], "n": n, "mean_m": (acc["sum"] / n).tolist(),
                "rms_m": np.sqrt(acc["sq"] / n).tolist(),
                "steps_per_second": (acc["seq"] - acc["seq0"]) / wall if wall > 0 else None}

    def flush(self) -> None:
        with self.lock:
            if self._acc is not None and self._acc["n"]:
                self.windows.append(self._close(self._acc))
            self._acc = None


def _window_stats(err: np.ndarray) -> dict:
    return {"n": int(err.shape[0]), "mean_m": err.mean(axis=0).tolist(),
            "rms_m": np.sqrt((err * err).mean(axis=0)).tolist()}


def estimate_windows(bag: Path | str, namespace: str, t0: float, t_end: float, window: float,
                     period: float, progress: list[tuple[float, float]] = ()
                     ) -> tuple[list[dict], bool]:
    """Estimate error (x, y, z) per window of sim time, from a recorded soak's bag.

    ``ground_truth`` and ``state_estimate`` are joined by ``seq``; a sample whose
    truth or estimate was lost upstream is left out.

    Parameters
    ----------
    bag : path
        The closed bag directory.
    namespace : str
        The rig's namespace (topics ``/<namespace>/ground_truth``, ...).
    t0, t_end : float
        Sim time (s) of the measured span: windows ``[t0 + k window, ...)`` up to ``t_end``.
    window : float
        Window length (s of sim time).
    period : float
        The rig's sample period (s).
    progress : sequence of (wall time, sim time)
        The soak's own samples of the run's progress (``time.monotonic()``, s), for each
        window's ``steps_per_second``.

    Returns
    -------
    windows : list of dict
        ``t0``, ``n``, ``mean_m`` and ``rms_m`` (3, m), ``steps_per_second`` (or None).
    touched : bool
        The ground truth shows pole-face contact anywhere in the bag.
    """
    from maglev_analysis.bagcolumns import STAMP, read_columns, stamps

    prefix = f"/{namespace}" if namespace else ""
    gt_topic, est_topic = f"{prefix}/ground_truth", f"{prefix}/state_estimate"
    cols = read_columns(bag, {gt_topic: ("seq", *STAMP, "state", "pole_contact"),
                              est_topic: ("seq", "state")})
    gt, est = cols[gt_topic], cols[est_topic]
    if not len(gt) or not len(est):
        return [], False
    touched = bool(np.any(gt.fields["pole_contact"]))
    t = stamps(gt)
    _, gi, ei = np.intersect1d(gt.fields["seq"], est.fields["seq"], assume_unique=False,
                               return_indices=True)
    axes = [0, 2, 4]                                    # x, y, z of both state vectors
    err = est.fields["state"][ei][:, axes] - gt.fields["state"][gi][:, axes]
    t = t[gi]
    # windows by sample index on the period's grid, not by float time: a stamp a nanosecond
    # before a window's edge (the sim's time is a sum of periods) would otherwise fall into
    # the window before it, which then holds one sample more than it can
    i = np.round((t - t0) / period).astype(np.int64)
    keep = (i >= 0) & (i < round((t_end - t0) / period))
    i, err = i[keep], err[keep]
    k = i // max(1, round(window / period))
    wall = np.array([w for w, _ in progress], dtype=np.float64)
    sim = np.array([x for _, x in progress], dtype=np.float64)
    windows = []
    for j in np.unique(k):
        a, b = t0 + j * window, min(t0 + (j + 1) * window, t_end)
        w = {"t0": float(a), **_window_stats(err[k == j]), "steps_per_second": None}
        if sim.size >= 2 and sim[0] <= a and sim[-1] >= b:
            dt_wall = float(np.interp(b, sim, wall) - np.interp(a, sim, wall))
            if dt_wall > 0.0:
                w["steps_per_second"] = (b - a) / period / dt_wall
        windows.append(w)
    return windows, touched


class StopRequest:
    """SIGINT and SIGTERM as a request to end the soak early (a context manager).

    While active, the first of these signals only records its name
    (:attr:`signal`, truthy); the handlers are then the defaults again, so a
    second signal interrupts or terminates as usual. The previous handlers
    are restored on exit. Outside the main thread (where Python cannot set
    signal handlers) it is inert.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signal: str | None = None
        self._previous: dict[int, object] = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame) -> None:
        self.signal = signal.Signals(signum).name
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)

    def __exit__(self, *_exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def __bool__(self) -> bool:
        return self.signal is not None


def _int(values: dict, key: str) -> int:
    try:
        return int(values.get(key, 0))
    except (TypeError, ValueError):
        return 0


def run(minutes: float = 60.0, window: float = 60.0, warmup: float = 10.0,
        progress=lambda _m: None, log_dir: Path | None = None,
        bag: Path | str | None = None, pace: float | None = None) -> dict:
    """See the module docstring; returns the JSON-able result.

    Parameters
    ----------
    minutes, window, warmup : float
        Simulated minutes measured after lift-off plus ``warmup`` s; statistics window (s).
    progress : callable
        Called with a progress line once per window.
    log_dir : Path, optional
        The nodes' logs.
    bag : path, optional
        Record the run into this bag directory (must not exist).
    pace : float, optional
        The sim's ``lockstep_max_rate`` (1/s, 0 = unpaced); None: as the graph ships.
    """
    from maglev_model.validation import ParameterError, check_nonnegative

    if bag is not None and Path(bag).exists():
        raise ParameterError(f"bag = {str(bag)!r}: expected a directory that does not exist yet")
    if pace is not None:
        pace = check_nonnegative("pace", pace, "periods per wall second")
    return finite(_run(minutes, window, warmup, progress, log_dir, bag, pace))


def bag_report(bag: Path | str) -> dict:
    """The recorded bag as :func:`maglev_analysis.bagtools.bag_info` gives it (topics,
    counts, duration, the recorder's ``dropped`` and ``middleware_gaps``), plus its size."""
    from maglev_analysis import bagtools

    info = bagtools.bag_info(bag)
    info["size_bytes"] = sum(p.stat().st_size for p in Path(bag).iterdir() if p.is_file())
    return info


def _run(minutes, window, warmup, progress, log_dir, bag=None, pace=None) -> dict:
    with StopRequest() as stop:
        return _run_graph(minutes, window, warmup, progress, log_dir, bag, pace, stop)


def _estimate_summary(wins: list[dict]) -> dict:
    first, last = np.array(wins[0]["mean_m"]), np.array(wins[-1]["mean_m"])
    return {"first_window_mean_error_m": first.tolist(),
            "last_window_mean_error_m": last.tolist(),
            "drift_m": (last - first).tolist(),
            "max_rms_error_m": np.max([w["rms_m"] for w in wins], axis=0).tolist(),
            "windows": wins}


def _steps_per_second(out: dict, wins: list[dict]) -> None:
    sps = [w["steps_per_second"] for w in wins if w.get("steps_per_second")]
    out["deadlines"]["steps_per_second_min"] = min(sps) if sps else None
    out["deadlines"]["steps_per_second_median"] = median(sps) if sps else None


def _run_graph(minutes, window, warmup, progress, log_dir, bag, pace, stop: StopRequest) -> dict:
    t_wall0 = time.monotonic()
    taps: list[ErrorTap] = []
    span: dict = {}       # with a bag: the measured span and its progress, for the windows

    def body(run_, probe, out: dict) -> None:
        out.update(minutes=minutes, window_s=window)
        tap = taps[0] if taps else None

        def sim_time() -> float:
            if tap is not None:
                return tap.last_t
            st = probe.last_status
            return math.nan if st is None else stamp_seconds(st.header.stamp)

        probe.wait_for(lambda: stop or not math.isnan(sim_time()), 60.0)
        t_start = sim_time()
        probe.wait_for(lambda: stop or sim_time() >= t_start + warmup, 600.0)
        t0 = sim_time()
        rss0 = run_.rss()
        diag0 = {"sim": dict(probe.diag("simulator")), "est": dict(probe.diag("state estimate"))}
        st0 = probe.last_status
        wall0 = time.monotonic()
        rss_trend = []
        walk = [(wall0, t0)]
        end = t0 + minutes * 60.0
        next_report = t0
        stalled = None
        last_seen = (t0, time.monotonic())
        while True:
            t = sim_time()
            if t > walk[-1][1]:
                walk.append((time.monotonic(), t))
            if t >= end:
                break
            if stop:
                out["interrupted"] = stop.signal
                progress(f"soak: {stop.signal}: stopping the graph")
                break
            if run_.dead():
                out["died"] = run_.dead()
                break
            if t > last_seen[0]:
                last_seen = (t, time.monotonic())
            elif time.monotonic() - last_seen[1] > 60.0:
                stalled = f"sim time stopped at {t:.1f} s"
                break
            if t >= next_report:
                rss_trend.append({"t": round(t - t0, 1), **{k: v for k, v in run_.rss().items()}})
                progress(f"soak: {(t - t0) / 60.0:6.2f} / {minutes:g} min sim, "
                         f"{(time.monotonic() - wall0) / 60.0:6.1f} min wall, load {load_average()}")
                next_report = t + window
            time.sleep(1.0)
        wall = time.monotonic() - wall0
        t_last = sim_time()
        rss1 = run_.rss()
        diag1 = {"sim": dict(probe.diag("simulator")), "est": dict(probe.diag("state estimate"))}
        st1 = probe.last_status
        growth = {}
        for name, a in rss0.items():
            b = rss1.get(name)
            if a and b:
                growth[name] = round(100.0 * (b - a) / a, 2)
        out["memory"] = {"rss_start_bytes": rss0, "rss_end_bytes": rss1, "growth_percent": growth,
                         "max_growth_percent": max(growth.values()) if growth else None,
                         "target_percent": 5.0, "trend": rss_trend}
        out["deadlines"] = {
            "missing_commands": _int(diag1["sim"], "missing_commands") - _int(diag0["sim"], "missing_commands"),
            "late_commands": _int(diag1["sim"], "late_commands") - _int(diag0["sim"], "late_commands"),
            "estimator_seq_gaps": _int(diag1["est"], "seq_gaps") - _int(diag0["est"], "seq_gaps"),
            "controller_late_estimates": (int(st1.late_estimates) - int(st0.late_estimates)
                                          if st0 is not None and st1 is not None else None),
            "steps": (_int(diag1["sim"], "seq") - _int(diag0["sim"], "seq")),
        }
        if tap is not None:
            tap.flush()
            if tap.windows:
                out["estimate"] = _estimate_summary(tap.windows)
            _steps_per_second(out, tap.windows)
            out["touched_pole_face"] = tap.touched
        else:
            span.update(namespace=probe.namespace, t0=t0, end=min(t_last, end), period=probe.period,
                        progress=walk)
        out["sim_minutes_done"] = round((t_last - t0) / 60.0, 3)
        out["wall_minutes"] = round(wall / 60.0, 2)
        out["levitating_at_end"] = probe.mode() == 2
        if stalled:
            out["stalled"] = stalled
        out["load_average"] = load_average()
        out["ok"] = out["sim_minutes_done"] >= minutes * 0.999

    cfg = shipped("lockstep", record=bag is not None)
    if bag is not None:
        cfg.bag_dir = str(Path(bag).resolve())
    if pace is not None:
        cfg.sim_parameters = {**cfg.sim_parameters, "lockstep_max_rate": pace}
    out = measure_graph(cfg, body, "soak", use_sim_time=True, levitate_timeout=120.0,
                        settle_wall=0.0, require_levitation=True, log_dir=log_dir,
                        on_client=None if bag is not None else
                        lambda probe: taps.append(ErrorTap(probe, window)))
    out["total_wall_minutes"] = round((time.monotonic() - t_wall0) / 60.0, 2)
    if bag is not None:  # the graph has stopped: the recorder closed the bag
        try:
            out["bag"] = bag_report(bag)
        except (OSError, ValueError) as exc:
            out["bag"] = {"bag": str(bag), "error": f"{type(exc).__name__}: {exc}"}
        if span:
            try:
                wins, touched = estimate_windows(bag, span["namespace"], span["t0"], span["end"],
                                                 window, span["period"], span["progress"])
            except (OSError, ValueError, KeyError) as exc:
                out["estimate"] = {"error": f"{type(exc).__name__}: {exc}"}
            else:
                if wins:
                    out["estimate"] = _estimate_summary(wins)
                _steps_per_second(out, wins)
                out["touched_pole_face"] = touched
    return out
