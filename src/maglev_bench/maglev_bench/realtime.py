"""(b) The real-time graph at 1 kHz, as it ships, for each rig.

Keys (:data:`RIGS`), each the shipped configuration of ``sim_rig --mode realtime``
(:func:`.graphrun.shipped`), never a best-of selection:

``realtime_1khz``          the simulated rig (``sim`` hosts the loop);
``realtime_1khz_board``    the board emulator as a process of its own at 1 kHz on the wall
                           clock, over UDP, through the shipped rig host (driver, estimator,
                           controller as ``sim_rig --board emulator`` starts them);
``..._recorded``           the same with the recorder recording every topic;
``realtime_1khz_console``  the simulated rig with the operator's console on it (``./maglev
                           console``, its own process at normal priority, as it ships) and
                           a client watching it (:mod:`maglev_console.watch`: every frame
                           read and decoded, as a page does): issue 22's target, the
                           console adds nothing to the control path (``console_*``: the
                           frames the watcher got).

For each, the graph is started, the ball lifted off (``controller/set_mode``), and
for ``duration`` wall seconds of levitation:

- ``on_time_fraction``: commands in before the next sample tick, over the ticks of
  the window. Simulated rig: from the sim's own ``/diagnostics`` (its latency
  histogram: a command held over or answered after its period is not on time).
  Board: as the board sees it (:mod:`maglev_sim.answer_times`: the answer's
  receipt at the board's socket before the next tick was due);
- ``latency_p50/p99/max_ms``: simulated rig: the sample's scheduled tick to the
  arrival in the sim of the command answering it; board: the sample datagram's
  send to the answering command's receipt;
- ``wake_*_us``: the tick's due time to its thread running; ``work_*_us``: the
  tick's own work (the sim's whole tick; the board's step up to the send);
- ``lost_samples``: samples that got no command at all; ``estimator_seq_gaps``;
  board: ``skipped_ticks`` (the board ran late: ticks stepped, not sent), ``sent_late``
  (samples it sent after their answer was due), and the driver's counters over the
  window, ``driver_*`` (``driver_samples_superseded``: received, dropped for a newer one);
- ``probe_*``: a probe process (:mod:`.latency_probe`, below the graph's priority)
  reading ``actuator_command`` and ``raw_sample``: the commands' DDS copies
  (``probe_missing_commands``: seqs missing there) and ``touched_pole_face``;
- ``cpu``: CPU of each process (``/proc/<pid>/stat``, 1.0 = one core).

After each measurement, in the same round: the machine's timer floor
(:mod:`.timer_floor`), the same ticking loop with no ROS and no model, running
calibrated Python work as long as that graph's median work before its command
and after it (:func:`floor_work`; together at most 90 % of the period), at the
graph's priority: ``floor`` in the key, the best on-time fraction any
implementation of that length could reach on this machine at that time.

``stress``: that many busy processes at normal priority run beside the graph's
window and beside its floor (:class:`.common.Stress`): starvation reproduced on
a quiet machine, floor and graph side by side. ``rounds`` rounds (default 3),
each key's figures the medians over them (``runs``: each round's).
"""

from __future__ import annotations

import signal
import time

from maglev_bringup.graph import on_time_fraction

from .common import CpuMeter, Proc, Stress, dds_env, finite, last_json_line, load_average, median, python_module
from .graphrun import GraphConfig, measure_graph, probe_priority, shipped

PERIOD = 1.0e-3
#: the timer floor's work per tick (before and after its command) is at most this fraction of the period
FLOOR_MAX_WORK = 0.9
#: result key -> (board, recorded, console)
RIGS = {
    "realtime_1khz": ("sim", False, False),
    "realtime_1khz_recorded": ("sim", True, False),
    "realtime_1khz_board": ("emulator", False, False),
    "realtime_1khz_board_recorded": ("emulator", True, False),
    "realtime_1khz_console": ("sim", False, True),
}
#: s, wait for the console's address and for its watcher's hello
CONSOLE_WAIT = 60.0
#: the board emulator's line with its view of a window (maglev_sim.board_emulator)
BOARD_WINDOW = "board_emulator: answers "


def _sim_counters(probe) -> dict | None:
    from maglev_bringup.graph import sim_counters

    series = probe.diag_series("simulator")
    return sim_counters(series[-1][1]) if series else None


def _est_counters(probe) -> dict:
    v = probe.diag("state estimate")
    try:
        return {"seq_gaps": int(v.get("seq_gaps", 0)), "samples": int(v.get("samples", 0))}
    except ValueError:
        return {}


def start_latency_probe(ns: str, cfg: GraphConfig) -> Proc:
    """The latency probe process (:mod:`.latency_probe`) on ``ns``, ready, at the probes'
    priority: a reader of ``raw_sample`` and ``actuator_command`` in another process."""
    lat = Proc(python_module("maglev_bench.latency_probe", "--ns", ns, "--period", str(PERIOD),
                             "--rt-priority", str(probe_priority(cfg.rt_priority))), dds_env())
    lat.wait_for_line("latency_probe: ready", 20.0)
    return lat


def _fresh_diagnostics(probe, name: str, timeout: float) -> bool:
    """Wait for a ``/diagnostics`` status of ``name`` made after this call."""
    n = len(probe.diag_series(name))
    return probe.wait_for(lambda: len(probe.diag_series(name)) > n, timeout)


def _sim_window(run, probe, duration: float, stress: int) -> dict:
    """The simulated rig's window: the sim's counters and histograms (reset at its start)."""
    out: dict = {}
    probe.wait_for(lambda: _sim_counters(probe) is not None, 5.0)
    out["statistics_reset"] = probe.trigger("reset_statistics") is not None
    _fresh_diagnostics(probe, "simulator", 3.0)
    c0 = _sim_counters(probe)
    with Stress(stress):
        time.sleep(duration)
    _fresh_diagnostics(probe, "simulator", 3.0)
    c1 = _sim_counters(probe)
    if not (c0 and c1):
        return out
    ticks = c1["seq"] - c0["seq"]
    missing = c1["missing_commands"] - c0["missing_commands"]
    late = c1["late_commands"] - c0["late_commands"]
    out.update(samples=ticks, missing_commands=missing, late_commands=late,
               overruns=c1["overruns"] - c0["overruns"],
               # a missing command that never arrived late either: its sample was lost
               lost_samples=max(0, missing - late))
    if ticks > 0:
        out["on_time_fraction"] = 1.0 - missing / ticks
        if "late_answers" in c1 and "late_answers" in c0:
            # the sim's own clock (also when the chain ran in the sim's thread, where no
            # command is ever "missing")
            out["on_time_fraction"] = min(out["on_time_fraction"], on_time_fraction(c0, c1))
    # tick -> command arrival in the sim, since the reset before the window
    for k in ("p50", "p99", "max"):
        if f"latency_{k}_us" in c1:
            out[f"latency_{k}_ms"] = c1[f"latency_{k}_us"] * 1e-3
        for name in ("wake", "work"):
            if f"{name}_{k}_us" in c1:
                out[f"{name}_{k}_us"] = c1[f"{name}_{k}_us"]
    return out


#: the driver's counters (its ``/diagnostics``) a board window reports as ``driver_<name>``
DRIVER_COUNTERS = ("datagrams", "samples_accepted", "samples_superseded", "samples_late",
                   "samples_stale", "gaps", "samples_lost", "commands_sent")


def _driver_counters(probe) -> dict:
    v = probe.diag("board link")
    out = {}
    for k in DRIVER_COUNTERS:
        try:
            out[k] = int(v[k])
        except (KeyError, ValueError):
            pass
    return out


def _board_window(run, probe, duration: float, stress: int) -> dict:
    """The board's own view of the window (SIGUSR1 to the board emulator at its start and
    end: :meth:`maglev_sim.board_emulator.BoardEmulator.answer_window`), and the driver's
    counters over it (``driver_*``: what the host received, superseded, found late)."""
    board = run.graph.child("board_emulator")

    def windows() -> list[str]:
        return [line for line in board.output().splitlines() if line.startswith(BOARD_WINDOW)]

    def ask() -> str | None:
        n = len(windows())
        board.signal_group(signal.SIGUSR1)
        if not probe.wait_for(lambda: len(windows()) > n, 5.0):
            return None
        return windows()[-1]

    _fresh_diagnostics(probe, "board link", 3.0)
    if ask() is None:        # (the samples before the window)
        return {"error": "the board emulator gave no window of answers"}
    d0 = _driver_counters(probe)
    with Stress(stress):
        time.sleep(duration)
    line = ask()
    if line is None:
        return {"error": "the board emulator gave no window of answers"}
    _fresh_diagnostics(probe, "board link", 3.0)
    d1 = _driver_counters(probe)
    import json

    w = json.loads(line[len(BOARD_WINDOW):])
    out = {k: w[k] for k in ("samples", "on_time_fraction", "latency_p50_ms", "latency_p99_ms",
                             "latency_max_ms", "lost_samples", "wake_p50_us", "wake_p99_us",
                             "wake_max_us", "work_p50_us", "work_p99_us", "skipped_ticks",
                             "sent_late", "lost_sent_late") if k in w}
    out.update({f"driver_{k}": d1[k] - d0[k] for k in DRIVER_COUNTERS if k in d0 and k in d1})
    return out


def start_console_watcher(run) -> Proc:
    """A watcher of the graph's console (:mod:`maglev_console.watch`), connected."""
    import re

    console = run.graph.child("console")
    deadline = time.monotonic() + CONSOLE_WAIT
    while not (found := re.search(r"at (http://\S+)", console.output())):
        if time.monotonic() > deadline or console.returncode is not None:
            raise RuntimeError(f"the console gave no address: {console.output()[-300:]}")
        time.sleep(0.1)
    watcher = Proc(python_module("maglev_console.watch", found.group(1)), dds_env())
    if not watcher.wait_for_line("watch: hello", CONSOLE_WAIT):
        watcher.stop()
        raise RuntimeError(f"the console watcher did not connect: {watcher.output()[-300:]}")
    return watcher


def measure(cfg: GraphConfig, duration: float = 60.0, stress: int = 0) -> dict:
    """One measurement of the shipped graph ``cfg`` (see the module docstring)."""
    window = _board_window if cfg.board == "emulator" else _sim_window

    def body(run, probe, out: dict) -> None:
        lat = start_latency_probe(run.namespace, cfg)
        watcher = start_console_watcher(run) if cfg.console else None
        try:
            time.sleep(1.0)   # discovery
            e0 = _est_counters(probe)
            pids = run.pids()
            if watcher is not None:
                pids["console_watcher"] = watcher.popen.pid
            meter = CpuMeter(pids).start()
            load0 = load_average()
            out.update(window(run, probe, duration, stress))
            cpu = meter.stop()
            _fresh_diagnostics(probe, "state estimate", 3.0)
            e1 = _est_counters(probe)
        finally:
            lat.stop()
            if watcher is not None:
                watcher.stop()
                watched = last_json_line(watcher.output()) or {}
                out.update({"console_" + k: v for k, v in watched.items()
                            if k in ("frames", "frames_per_s", "points")})
                if "sample_to_watcher_ms" in watched:
                    out["console_sample_to_watcher_median_ms"] = watched["sample_to_watcher_ms"]["median"]
        lat_res = last_json_line(lat.output()) or {}
        out.update({"duration_s": duration, "stress_processes": stress,
                    "load_average": [load0, load_average()], "cpu": cpu,
                    "cpu_total": round(sum(v for v in cpu.values() if v), 3), "dead": run.dead(),
                    "mode_at_end": probe.mode()})
        out.update({"probe_" + k: v for k, v in lat_res.items()})
        if "pole_contact_samples" in lat_res:
            out["touched_pole_face"] = lat_res["pole_contact_samples"] > 0
        if e0 and e1:
            out["estimator_seq_gaps"] = e1.get("seq_gaps", 0) - e0.get("seq_gaps", 0)
        out["ok"] = "on_time_fraction" in out

    # (a start-up budget: the recorded board graph took more than 30 s to offer its services)
    return measure_graph(cfg, body, "rt", use_sim_time=False, levitate_timeout=120.0)


KEYS = ("on_time_fraction", "latency_p50_ms", "latency_p99_ms", "latency_max_ms",
        "wake_p50_us", "wake_p99_us", "wake_max_us", "work_p50_us", "work_p99_us", "work_max_us",
        "lost_samples", "skipped_ticks", "sent_late", "lost_sent_late",
        *(f"driver_{k}" for k in DRIVER_COUNTERS),
        "late_commands", "missing_commands", "overruns", "samples",
        "estimator_seq_gaps", "probe_commands", "probe_samples", "probe_missing_commands",
        "probe_pole_contact_samples", "cpu_total",
        "probe_latency_p50_ms", "probe_latency_p90_ms", "probe_latency_p99_ms", "probe_latency_max_ms",
        "probe_arrived_within_period", "console_frames_per_s", "console_sample_to_watcher_median_ms")
FLOOR_KEYS = ("on_time_fraction", "wake_p50_us", "wake_p99_us", "wake_p999_us", "wake_max_us",
              "stalls_over_500us", "work_us", "rest_us", "work_p50_us", "work_p99_us", "work_max_us",
              "slowdown_p99")


def _medians(runs: list[dict], keys) -> dict:
    """``{"ok": True, "rounds": n}`` and the median over the runs that are ``ok`` of each of
    ``keys`` that they report as a number; ``{"ok": False, "error": ...}`` without one."""
    ok = [r for r in runs if r.get("ok")]
    if not ok:
        return {"ok": False, "error": "; ".join(str(r.get("error")) for r in runs)}
    out: dict = {"ok": True, "rounds": len(ok)}
    for key in keys:
        vals = [r[key] for r in ok if isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)]
        if vals:
            out[key] = median(vals)
    return out


def summarize(runs: list[dict], floors: list[dict]) -> dict:
    """The medians of one key's rounds, its floor's, and each round's figures side by side."""
    out = _medians(runs, KEYS)
    out["floor"] = _medians(floors, FLOOR_KEYS)
    if not out["ok"]:
        return out
    ok = [r for r in runs if r.get("ok")]
    out["config"] = ok[0]["config"]
    out["touched_pole_face"] = any(r.get("touched_pole_face") for r in ok)
    names = set()
    for r in ok:
        names.update(r.get("cpu", {}))
    out["cpu"] = {n: median([r["cpu"][n] for r in ok if r.get("cpu", {}).get(n) is not None])
                  for n in sorted(names)}
    out["load_average"] = [r.get("load_average") for r in ok]
    out["runs"] = [{**{k: r.get(k) for k in ("on_time_fraction", "latency_p99_ms", "lost_samples")},
                    "floor_on_time_fraction": f.get("on_time_fraction")} for r, f in zip(runs, floors)
                   if r.get("ok")]
    return out


def run(options: dict | None = None) -> dict:
    """``options``: ``rounds`` (3), ``duration`` (60 s), ``stress`` (busy processes, 0),
    ``rigs`` (keys of :data:`RIGS`, default all). Returns one entry per key."""
    options = dict(options or {})
    rounds = int(options.get("rounds", 3))
    duration = float(options.get("duration", 60.0))
    stress = int(options.get("stress", 0))
    rigs = list(options.get("rigs") or RIGS)
    unknown = [k for k in rigs if k not in RIGS]
    if unknown:
        raise ValueError(f"rigs = {unknown}: expected keys of {list(RIGS)}")
    progress = options.get("progress") or (lambda _m: None)
    runs: dict[str, list[dict]] = {k: [] for k in rigs}
    floors: dict[str, list[dict]] = {k: [] for k in rigs}
    for r in range(rounds):
        control_us = None      # the simulated rig's tick -> command work this round
        for key in rigs:
            board = RIGS[key][0]
            cfg = shipped("realtime", *RIGS[key])
            progress(f"realtime: round {r + 1}/{rounds} {key} ({cfg.label()})"
                     + (f", {stress} busy processes beside it" if stress else ""))
            runs[key].append(measure(cfg, duration, stress))
            work_us, rest_us = floor_work(runs[key][-1], control_us)
            if board == "sim" and runs[key][-1].get("latency_p50_ms") is not None:
                control_us = work_us
            progress(f"realtime: round {r + 1}/{rounds} {key}: timer floor ({work_us:.0f} + "
                     f"{rest_us:.0f} us of work per tick)")
            floors[key].append(timer_floor(duration, work_us, cfg.rt_priority, rest_us, stress))
    return finite({key: {**summarize(runs[key], floors[key]), "period_s": PERIOD, "duration_s": duration,
                         "stress_processes": stress}
                   for key in rigs})


def floor_work(measured: dict, control_us: float | None = None) -> tuple[float, float]:
    """The timer floor's work per tick (µs) before and after its "command", from one graph
    measurement. Simulated rig: its median tick -> command latency less its median wake-up
    (250 µs without figures), and the rest of its median tick's work. Board (``config``
    names the emulator): the board's median tick work up to the send plus the control
    path's work, ``control_us`` (the simulated rig's tick -> command work of the same
    round: the same estimator and controller; 250 µs without it), and nothing after. Not
    the board's latency: most of it is waiting (the datagrams, the driver, DDS), not work.
    A graph slower than its period (e.g. unprivileged on a loaded machine) would make no
    floor at all: both together at most :data:`FLOOR_MAX_WORK` of the period, the rest
    cut first."""
    latency, wake = finite(measured.get("latency_p50_ms")), finite(measured.get("wake_p50_us"))
    work = finite(measured.get("work_p50_us"))
    if "/emulator/" in str(measured.get("config", "")):
        pre = (250.0 if control_us is None else control_us) + (work or 0.0)
        rest = 0.0
    else:
        pre = 250.0 if latency is None else max(0.0, 1e3 * latency - (wake or 0.0))
        rest = 0.0 if work is None else max(0.0, work - pre)
    cap = FLOOR_MAX_WORK * PERIOD * 1e6
    pre = min(pre, cap)
    return pre, min(rest, cap - pre)


def timer_floor(duration: float, work_us: float, rt_priority: int, rest_us: float = 0.0,
                stress: int = 0) -> dict:
    """One run of :mod:`.timer_floor` (``work_us`` + ``rest_us`` per tick, SCHED_FIFO
    ``rt_priority``; ``stress`` busy processes beside it)."""
    with Stress(stress):
        proc = Proc(python_module("maglev_bench.timer_floor", "--duration", str(duration),
                                  "--period", str(PERIOD), "--work-us", f"{work_us:.1f}",
                                  "--rest-us", f"{rest_us:.1f}",
                                  "--rt-priority", str(rt_priority)), dds_env())
        code = proc.wait(duration + 30.0)
    if code is None:
        proc.stop()
    proc.wait_for_line('"ticks"', 2.0)   # the reader thread has the last line
    res = last_json_line(proc.output()) or {}
    if code != 0 or not res:
        return {"ok": False, "error": f"timer_floor exit {code}: {proc.output()[-300:]}"}
    res["ok"] = True
    return res
