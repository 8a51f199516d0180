"""(d) The offline simulator against python-control: :func:`maglev_sim.bench.run_benchmark`."""

from __future__ import annotations

from .common import finite


def run(options: dict | None = None) -> dict:
    options = dict(options or {})
    from maglev_sim import bench

    if options.get("quick"):
        kw = dict(duration=1.0, python_control_duration=0.1, sampled_duration=0.02)
    else:
        kw = dict(duration=float(options.get("sim_duration", 5.0)), python_control_duration=1.0,
                  sampled_duration=0.1)
    out = bench.run_benchmark(**kw)
    out["targets"] = {"real_time_factor": bench.TARGET_REAL_TIME_FACTOR,
                      "speedup_vs_python_control": bench.TARGET_SPEEDUP}
    return finite(out)
