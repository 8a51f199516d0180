"""(c) Lockstep throughput: control steps per wall second through the full graph.

The graph in ``mode: lockstep`` (sim, estimator, controller, ``use_sim_time``),
the ball lifted off, then for ``duration`` wall seconds: steps per wall second
= increase of the sim's ``seq`` (from its ``/diagnostics``, published once
per simulated second) over the wall time between the two readings. A probe
with no per-step subscription (only ``/diagnostics`` and the decimated
``controller_status``) keeps the measurement from loading the graph.
"""

from __future__ import annotations

import time

from .common import finite, load_average, median
from .graphrun import GraphConfig, measure_graph, shipped

def _seq(values) -> int | None:
    try:
        return int(values["seq"])
    except (KeyError, ValueError):
        return None


def measure(cfg: GraphConfig, duration: float = 15.0) -> dict:
    """One measurement (see the module docstring), on :func:`.graphrun.measure_graph`."""

    def body(run, probe, out: dict) -> None:
        n0 = len(probe.diag_series("simulator"))
        probe.wait_for(lambda: len(probe.diag_series("simulator")) > n0, 10.0)
        first = probe.diag_series("simulator")[-1]
        meter = run.cpu_meter().start()
        load0 = load_average()
        time.sleep(duration)
        n1 = len(probe.diag_series("simulator"))
        probe.wait_for(lambda: len(probe.diag_series("simulator")) > n1, 10.0)
        cpu = meter.stop()
        last = probe.diag_series("simulator")[-1]
        s0, s1 = _seq(first[1]), _seq(last[1])
        if s0 is None or s1 is None or last[0] <= first[0]:
            out["error"] = "no sim diagnostics with seq"
            return
        out["duration_s"] = duration
        out["steps"] = s1 - s0
        out["wall_s"] = last[0] - first[0]
        out["steps_per_second"] = (s1 - s0) / (last[0] - first[0])
        try:
            out["missing_commands"] = (int(last[1].get("missing_commands", 0))
                                       - int(first[1].get("missing_commands", 0)))
        except ValueError:
            pass
        out["cpu"] = cpu
        out["cpu_total"] = round(sum(v for v in cpu.values() if v), 3)
        out["load_average"] = [load0, load_average()]
        out["mode_at_end"] = probe.mode()
        out["dead"] = run.dead()
        out["ok"] = True

    return measure_graph(cfg, body, "ls", use_sim_time=True, levitate_timeout=90.0, settle_wall=0.5)


def summarize(runs: list[dict]) -> dict:
    ok = [r for r in runs if r.get("ok")]
    if not ok:
        return {"ok": False, "error": "; ".join(str(r.get("error")) for r in runs)}
    out = {"ok": True, "rounds": len(ok), "config": ok[0]["config"],
           "steps_per_second": median([r["steps_per_second"] for r in ok]),
           "cpu_total": median([r["cpu_total"] for r in ok]),
           "levitated": all(r.get("levitated") for r in ok),
           "missing_commands": median([r.get("missing_commands", 0) for r in ok]),
           "load_average": [r.get("load_average") for r in ok],
           "runs": [round(r["steps_per_second"], 1) for r in ok]}
    names = set()
    for r in ok:
        names.update(r.get("cpu", {}))
    out["cpu"] = {n: median([r["cpu"][n] for r in ok if r.get("cpu", {}).get(n) is not None])
                  for n in sorted(names)}
    return out


def run(options: dict | None = None) -> dict:
    """``options``: ``rounds`` (1), ``duration`` (15 s): the shipped lockstep graph
    (:func:`.graphrun.shipped`), the median over the rounds."""
    options = dict(options or {})
    rounds = int(options.get("rounds", 1))
    duration = float(options.get("duration", 15.0))
    progress = options.get("progress") or (lambda _m: None)
    cfg = shipped("lockstep")
    runs: list[dict] = []
    for r in range(rounds):
        progress(f"lockstep: round {r + 1}/{rounds} {cfg.label()}")
        runs.append(measure(cfg, duration))
    out = summarize(runs)
    out["duration_s"] = duration
    return finite(out)
