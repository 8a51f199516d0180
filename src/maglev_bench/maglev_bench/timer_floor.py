"""The machine's timer floor at 1 kHz, a process of its own (``python -m maglev_bench.timer_floor``).

The real-time graph's deadlines are bounded by how punctually this machine runs
a thread at all, and how fast it runs it. This process is the same ticking loop
as the sim's real-time mode (absolute deadlines ``t0 + k dt`` on
``CLOCK_MONOTONIC``, ``time.sleep`` to ``--spin-margin`` before each, then a short
spin; SCHED_FIFO ``--rt-priority``), with no ROS and no model: each tick runs a
fixed amount of Python work, ``--work-us`` before its "command" and ``--rest-us``
after it (the graph's measured tick -> command time and the rest of its tick's
work), so that it stands for a perfect control path of the same length.

The work is a count of interpreter loop iterations, calibrated at the start to
last ``--work-us`` / ``--rest-us`` at the machine's best speed (the fastest of
several trials), not a spin on the clock: on this VM the same work takes 1 to 3
times as long from one second to the next (measured in the sim's ticking thread:
CPU time per tick 245 µs at best, 700 µs and more in slow stretches), and a
floor that burnt wall time would not see that.

A tick is on time when ``wake-up lateness + work`` ends before the next tick,
the graph's own rule for a command; the rest of the work can push the next tick
late, as in the graph. At a real-time priority it holds the CPUs awake as the
graph's real-time processes do (:mod:`maglev_ros.cpu_latency`). Run side by side
with the graph (interleaved rounds of ``bench realtime``), its on-time fraction is
the best any implementation of that length could reach on this machine at that
moment.
Prints one JSON line: ``ticks``, ``on_time_fraction``, ``wake_p50_us``,
``wake_p99_us``, ``wake_p999_us``, ``wake_max_us``, ``stalls_over_500us``,
``work_p50_us``, ``work_p99_us``, ``work_max_us`` (the whole tick's work, wall
clock) and ``slowdown_p99`` (``work_p99`` over the calibrated length).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from maglev_ros.cpu_latency import hold_cpus_awake


def _burn(n: int) -> None:
    """``n`` iterations of interpreter work (the calibrated unit)."""
    for _ in range(n):
        pass


def calibrate(trials: int = 30, n: int = 20_000) -> float:
    """Iterations of :func:`_burn` per µs at the machine's best speed: the fastest of
    ``trials`` runs of ``n`` iterations."""
    best = None
    for _ in range(trials):
        t = time.perf_counter_ns()
        _burn(n)
        dt = time.perf_counter_ns() - t
        best = dt if best is None else min(best, dt)
    return n / max(best, 1) * 1e3


def run(duration: float, period: float, work_us: float, spin_margin: float = 2.0e-4,
        rest_us: float = 0.0, per_us: float | None = None) -> dict:
    """Tick for ``duration`` seconds; returns the figures of the module docstring.
    ``per_us``: iterations per µs (default: :func:`calibrate`)."""
    if not (duration > 0.0 and period > 0.0 and work_us >= 0.0 and rest_us >= 0.0
            and (work_us + rest_us) * 1e-6 < period):
        raise ValueError(f"duration = {duration!r}, period = {period!r}, work_us = {work_us!r}, "
                         f"rest_us = {rest_us!r}: expected duration > 0, period > 0 and "
                         "0 <= work + rest < period")
    if per_us is not None and not per_us > 0.0:
        raise ValueError(f"per_us = {per_us!r}: expected > 0 iterations per µs")
    per_us = calibrate() if per_us is None else float(per_us)
    n_work, n_rest = int(work_us * per_us), int(rest_us * per_us)
    period_ns, margin_ns = int(period * 1e9), int(spin_margin * 1e9)
    n = int(duration / period)
    late = np.zeros(n, dtype=np.int64)
    answered = np.zeros(n, dtype=np.int64)
    done = np.zeros(n, dtype=np.int64)
    t0 = time.monotonic_ns()
    for k in range(n):
        deadline = t0 + (k + 1) * period_ns
        now = time.monotonic_ns()
        if deadline - now > margin_ns:
            time.sleep((deadline - now - margin_ns) * 1e-9)
        while time.monotonic_ns() < deadline:
            time.sleep(0)
        woke = time.monotonic_ns()
        _burn(n_work)
        answered[k] = time.monotonic_ns() - deadline
        _burn(n_rest)
        done[k] = time.monotonic_ns() - woke
        late[k] = woke - deadline
    us = late * 1e-3
    work = done * 1e-3
    nominal = work_us + rest_us
    return {
        "ticks": int(n), "period_s": period, "work_us": float(work_us), "rest_us": float(rest_us),
        "iterations_per_us": float(per_us),
        "on_time_fraction": float(np.mean(answered < period_ns)),
        "wake_p50_us": float(np.percentile(us, 50)), "wake_p99_us": float(np.percentile(us, 99)),
        "wake_p999_us": float(np.percentile(us, 99.9)), "wake_max_us": float(us.max()),
        "stalls_over_500us": int(np.sum(us > 500.0)),
        "work_p50_us": float(np.percentile(work, 50)), "work_p99_us": float(np.percentile(work, 99)),
        "work_max_us": float(work.max()),
        "slowdown_p99": float(np.percentile(work, 99) / nominal) if nominal > 0 else 1.0,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="timer_floor", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=20.0, help="seconds of ticking")
    p.add_argument("--period", type=float, default=1e-3, help="tick period (s)")
    p.add_argument("--work-us", type=float, default=250.0,
                   help="work per tick before its command (µs at the machine's best speed)")
    p.add_argument("--rest-us", type=float, default=0.0,
                   help="work per tick after its command (µs at the machine's best speed)")
    p.add_argument("--spin-margin", type=float, default=2.0e-4, help="sleep until this long before a tick (s)")
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority (0: normal)")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    out: dict = {"rt_priority": args.rt_priority}
    if args.rt_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except OSError as exc:
            out["rt_error"] = str(exc)
        else:       # as the graph's real-time processes do (maglev_ros.run.promote_self)
            out["cpu_latency"] = hold_cpus_awake()
    try:
        out.update(run(args.duration, args.period, args.work_us, args.spin_margin, args.rest_us))
    except ValueError as exc:
        print(f"timer_floor: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
