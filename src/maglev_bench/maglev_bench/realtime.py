"""(b) The real-time graph at 1 kHz.

The graph (``sim`` in ``mode: realtime``, estimator, controller) is started,
the ball lifted off (``controller/set_mode``), the sim's latency histograms
started afresh (``sim/reset_statistics``), and for ``duration`` wall seconds
of levitation:

- ``on_time_fraction``: commands in the sim before the next sample tick, over
  the ticks of the window, from the sim's own ``/diagnostics`` (its latency
  histogram: a command held over or answered after its period is not on
  time; without one, ``1 - missing / ticks``);
- ``latency_p50/p99/max_ms``: the sample's scheduled tick to the arrival in the
  sim of the command answering it (the plant's view, where the deadline
  applies), over the window;
- ``wake_p50/p99/max_us``: the tick's deadline to the sim's ticking thread
  running: the machine's and the GIL's share of that latency;
- ``probe_latency_*``: the sample's stamp to the arrival of the command's DDS copy
  at a probe process (:mod:`.latency_probe`, EventsExecutor, SCHED_FIFO 10 below
  the graph) subscribed to ``actuator_command``, a cross-check that the
  commands also go out on the graph;
- ``lost_samples``: samples that got no command at all (seqs missing at the
  probe within the measured window), plus the estimator's ``seq_gaps``;
- ``late_commands``: answers that arrived after their tick (sim);
- ``overruns``: periods whose own work ended after the next deadline (sim);
- ``cpu``: CPU of each process (``/proc/<pid>/stat``, 1.0 = one core).

After each round, side by side: the machine's timer floor (:mod:`.timer_floor`),
the same ticking loop with no ROS and no model, running calibrated Python work
as long as the graph's median tick -> command time before its "command" and the
rest of the graph's median tick after it (together at most 90 % of the period),
at the graph's priority: ``floor`` in the result, the best on-time fraction any
implementation of that length could reach on this machine in that round. Its
``work_p99_us`` and ``slowdown_p99`` show how much slower the same work ran in
the slow stretches of the machine.

The graph measured is the one that ships (:func:`.graphrun.shipped`: ``sim_rig --mode
realtime`` with no option), ``rounds`` times; every figure is the median over the rounds.
"""

from __future__ import annotations

import time
from pathlib import Path


from maglev_bringup.graph import on_time_fraction

from .common import Proc, dds_env, finite, last_json_line, load_average, median, python_module, unique_ns
from .graphrun import GraphConfig, GraphRun, levitate, shipped
from .probe import Probe

PERIOD = 1.0e-3
#: the timer floor's work per tick (before and after its command) is at most this fraction of the period
FLOOR_MAX_WORK = 0.9

def probe_priority(graph_priority: int) -> int:
    """The measuring processes run below the graph (SCHED_FIFO 10 lower): at the graph's own
    priority they took the CPU from it, on 2 cores, at the moments it was due."""
    return max(0, int(graph_priority) - 10) if graph_priority else 0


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
                             "--rt-priority", str(probe_priority(cfg.rt_priority))),
               dds_env())
    lat.wait_for_line("latency_probe: ready", 20.0)
    return lat


def measure(cfg: GraphConfig, duration: float = 20.0, log_dir: Path | None = None,
            namespace: str | None = None) -> dict:
    """One measurement of one configuration (see the module docstring)."""
    ns = namespace or unique_ns("rt")
    out: dict = {"config": cfg.label(), "duration_s": duration}
    run = GraphRun(cfg, ns, log_dir=log_dir)
    probe = None
    try:
        run.start()
        probe = Probe(ns, use_sim_time=False, commands=False, status=True, diagnostics=True,
                      rt_priority=probe_priority(cfg.rt_priority))
        err = levitate(probe, timeout=30.0)
        out["levitated"] = err is None
        out["fifo_threads"] = run.promote()
        if err:
            # the latency of the loop is measured all the same (the controller answers
            # every estimate in every mode); the reason is reported
            out["levitate_error"] = err
            st = probe.last_status
            if st is not None:
                out["controller_faults"] = list(st.faults)
            if probe.mode() is None:
                out["error"] = err
                return out
        # wait for a fresh sim diagnostics message, then count from there
        probe.wait_for(lambda: _sim_counters(probe) is not None, 5.0)
        out["statistics_reset"] = probe.trigger("sim_reset_statistics") is not None
        n0 = len(probe.diag_series("simulator"))
        probe.wait_for(lambda: len(probe.diag_series("simulator")) > n0, 3.0)
        lat = start_latency_probe(ns, cfg)
        time.sleep(1.0)   # discovery
        c0, e0 = _sim_counters(probe), _est_counters(probe)
        meter = run.cpu_meter().start()
        load0 = load_average()
        time.sleep(duration)
        lat.stop()
        n1 = len(probe.diag_series("simulator"))
        probe.wait_for(lambda: len(probe.diag_series("simulator")) > n1, 3.0)
        cpu = meter.stop()
        c1, e1 = _sim_counters(probe), _est_counters(probe)
        lat_res = last_json_line(lat.output()) or {}
        out["load_average"] = [load0, load_average()]
        out["cpu"] = cpu
        out["cpu_total"] = round(sum(v for v in cpu.values() if v), 3)
        out["dead"] = run.dead()
        out.update({("probe_" + k if k.startswith(("latency_", "arrived_")) else k): v
                    for k, v in lat_res.items() if k != "missing_commands"})
        if "missing_commands" in lat_res:
            out["probe_missing_commands"] = lat_res["missing_commands"]
        if c0 and c1:
            ticks = c1["seq"] - c0["seq"]
            missing = c1["missing_commands"] - c0["missing_commands"]
            late = c1["late_commands"] - c0["late_commands"]
            out["samples"] = ticks
            out["missing_commands"] = missing
            out["late_commands"] = late
            out["overruns"] = c1["overruns"] - c0["overruns"]
            out["on_time_fraction"] = 1.0 - missing / ticks if ticks > 0 else None
            if "late_answers" in c1 and "late_answers" in c0:
                # the sim's own clock (also when the chain ran in the sim's thread, where no
                # command is ever "missing")
                out["sim_on_time_fraction"] = on_time_fraction(c0, c1) if ticks > 0 else None
                out["on_time_fraction"] = min(out["on_time_fraction"], out["sim_on_time_fraction"])
                # tick -> command arrival in the sim, since the reset before the window (since
                # the start, lift-off included, if the reset failed)
                for k in ("p50", "p99", "max"):
                    if f"latency_{k}_us" in c1:
                        out[f"latency_{k}_ms"] = c1[f"latency_{k}_us"] * 1e-3
                    for name in ("wake", "work"):
                        if f"{name}_{k}_us" in c1:
                            out[f"{name}_{k}_us"] = c1[f"{name}_{k}_us"]
            # a missing command that never arrived late either: its sample was lost
            out["lost_samples"] = max(0, missing - late)
        if e0 and e1:
            out["estimator_seq_gaps"] = e1.get("seq_gaps", 0) - e0.get("seq_gaps", 0)
        mode = probe.mode()
        out["mode_at_end"] = mode
        out["ok"] = "on_time_fraction" in out
        return out
    except Exception as exc:  # noqa: BLE001 - report, do not abort the whole bench
        out["error"] = f"{type(exc).__name__}: {exc}"
        return out
    finally:
        if probe is not None:
            probe.close()
        out["exit_codes"] = run.stop()


KEYS = ("on_time_fraction", "latency_p50_ms", "latency_p99_ms", "latency_max_ms",
        "wake_p50_us", "wake_p99_us", "wake_max_us", "work_p50_us", "work_p99_us", "work_max_us",
        "lost_samples", "late_commands", "missing_commands", "overruns", "samples",
        "estimator_seq_gaps", "probe_missing_commands", "cpu_total", "sim_on_time_fraction",
        "probe_latency_p50_ms", "probe_latency_p90_ms", "probe_latency_p99_ms", "probe_latency_max_ms",
        "probe_arrived_within_period")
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
        vals = [r[key] for r in ok if isinstance(r.get(key), (int, float))]
        if vals:
            out[key] = median(vals)
    return out


def summarize(runs: list[dict]) -> dict:
    out = _medians(runs, KEYS)
    if not out["ok"]:
        return out
    ok = [r for r in runs if r.get("ok")]
    out["config"] = ok[0]["config"]
    names = set()
    for r in ok:
        names.update(r.get("cpu", {}))
    out["cpu"] = {n: median([r["cpu"][n] for r in ok if r.get("cpu", {}).get(n) is not None])
                  for n in sorted(names)}
    out["load_average"] = [r.get("load_average") for r in ok]
    out["runs"] = [{k: r.get(k) for k in ("on_time_fraction", "latency_p99_ms", "lost_samples")}
                   for r in ok]
    return out


def run(options: dict | None = None) -> dict:
    """``options``: ``rounds`` (1), ``duration`` (20 s)."""
    options = dict(options or {})
    rounds = int(options.get("rounds", 1))
    duration = float(options.get("duration", 20.0))
    progress = options.get("progress") or (lambda _m: None)
    cfg = shipped("realtime")
    runs: list[dict] = []
    floors: list[dict] = []
    for r in range(rounds):
        progress(f"realtime: round {r + 1}/{rounds} {cfg.label()}")
        runs.append(measure(cfg, duration))
        work_us, rest_us = floor_work(runs[-1])
        progress(f"realtime: round {r + 1}/{rounds} timer floor ({work_us:.0f} + {rest_us:.0f} us "
                 "of work per tick)")
        floors.append(timer_floor(duration, work_us, cfg.rt_priority, rest_us))
    result = summarize(runs)
    result.update({"period_s": PERIOD, "duration_s": duration, "floor": summarize_floor(floors)})
    return finite(result)


def floor_work(measured: dict) -> tuple[float, float]:
    """The timer floor's work per tick (µs) before and after its "command", from one graph
    measurement: the graph's median tick -> command latency less its median wake-up, and
    the rest of its median tick's work (250 + 0 µs without figures). A graph slower than its
    period (e.g. unprivileged on a loaded machine) would make no floor at all: both together
    at most :data:`FLOOR_MAX_WORK` of the period, the rest cut first."""
    latency, wake = finite(measured.get("latency_p50_ms")), finite(measured.get("wake_p50_us"))
    work = finite(measured.get("work_p50_us"))
    pre = 250.0 if latency is None else max(0.0, 1e3 * latency - (wake or 0.0))
    rest = 0.0 if work is None else max(0.0, work - pre)
    cap = FLOOR_MAX_WORK * PERIOD * 1e6
    pre = min(pre, cap)
    return pre, min(rest, cap - pre)


def timer_floor(duration: float, work_us: float, rt_priority: int, rest_us: float = 0.0) -> dict:
    """One run of :mod:`.timer_floor` (``work_us`` + ``rest_us`` per tick, SCHED_FIFO
    ``rt_priority``)."""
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


def summarize_floor(floors: list[dict]) -> dict:
    out = _medians(floors, FLOOR_KEYS)
    if out["ok"]:
        out["runs"] = [f.get("on_time_fraction") for f in floors if f.get("ok")]
    return out
