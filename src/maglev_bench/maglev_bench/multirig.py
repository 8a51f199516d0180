"""(f) N rigs in separate namespaces at 1 kHz, N raised until deadlines break.

For N = 1, 2, ...: N real-time graphs (the configuration of the real-time
benchmark: the shipped one), each in its own namespace ``mrN_i``, all lifted off,
then measured together for ``duration`` wall seconds from each sim's
``/diagnostics`` (on-time fraction by :func:`maglev_bringup.graph.on_time_fraction`:
commands in the sim before the next tick; overruns). The probes subscribe to
no per-sample topic and run below the graph's priority. Stops after the first N
(N >= 2: one rig alone is bounded by the machine's timer floor, see
:mod:`.timer_floor`) whose worst rig is below ``threshold`` (0.999), or at
``max_rigs``.
"""

from __future__ import annotations

import time

from maglev_bringup.graph import RigClient, on_time_fraction

from .common import finite, load_average, unique_ns
from .graphrun import GraphRun, levitate
from .graphrun import shipped
from .graphrun import probe_priority
from .realtime import _sim_counters


def measure_n(n: int, cfg, duration: float) -> dict:
    runs, probes = [], []
    out: dict = {"rigs": n}
    try:
        for i in range(n):
            ns = unique_ns(f"mr{n}_{i}_")
            run = GraphRun(cfg, ns)
            runs.append(run)
            run.start()
        for run in runs:
            probes.append(RigClient(run.namespace, use_sim_time=False, truth=False, estimates=False,
                                    rt_priority=probe_priority(cfg.rt_priority)))
        errors = [levitate(p, timeout=60.0, settle_wall=0.0) for p in probes]
        out["levitated"] = sum(e is None for e in errors)
        for run in runs:
            run.promote()
        time.sleep(1.0)
        for p in probes:
            k = len(p.diag_series("simulator"))
            p.wait_for(lambda p=p, k=k: len(p.diag_series("simulator")) > k, 5.0)
        c0 = [_sim_counters(p) for p in probes]
        meter = {r.namespace: r.cpu_meter().start() for r in runs}
        time.sleep(duration)
        for p in probes:
            k = len(p.diag_series("simulator"))
            p.wait_for(lambda p=p, k=k: len(p.diag_series("simulator")) > k, 5.0)
        c1 = [_sim_counters(p) for p in probes]
        cpu = {ns: m.stop() for ns, m in meter.items()}
        fractions, overruns = [], []
        for a, b in zip(c0, c1):
            if a and b and b["seq"] > a["seq"]:
                fractions.append(on_time_fraction(a, b))
                overruns.append(b["overruns"] - a["overruns"])
            else:
                fractions.append(0.0)
        out.update(on_time_fractions=fractions, worst_on_time_fraction=min(fractions) if fractions else 0.0,
                   overruns=overruns, cpu_total=round(sum(v or 0 for c in cpu.values() for v in c.values()), 3),
                   load_average=load_average())
        return out
    except Exception as exc:  # noqa: BLE001
        out["error"] = f"{type(exc).__name__}: {exc}"
        return out
    finally:
        for p in probes:
            p.close()
        for r in runs:
            r.stop()


def run(options: dict | None = None) -> dict:
    options = dict(options or {})
    cfg = shipped("realtime")
    max_rigs = int(options.get("max_rigs", 2 if options.get("quick") else 4))
    duration = float(options.get("duration", 10.0))
    threshold = float(options.get("threshold", 0.999))
    progress = options.get("progress") or (lambda _m: None)
    results = []
    max_ok = 0
    for n in range(1, max_rigs + 1):
        progress(f"multirig: {n} rig(s)")
        r = measure_n(n, cfg, duration)
        results.append(r)
        if r.get("worst_on_time_fraction", 0.0) >= threshold:
            max_ok = n
        elif n >= 2:
            break
    return finite({"config": cfg.label(), "threshold": threshold, "max_rigs_on_time": max_ok,
                   "duration_s": duration, "runs": results})
