"""The machine's timer floor at 1 kHz, a process of its own (``python -m maglev_bringup.bench.timer_floor``).

The real-time graph's deadlines are bounded by how punctually this machine runs
a thread at all. This process is the same ticking loop as the sim's real-time
mode (absolute deadlines ``t0 + k dt`` on ``CLOCK_MONOTONIC``, ``time.sleep``
to ``--spin-margin`` before each, then a short spin; SCHED_FIFO
``--rt-priority``), with no ROS and no model: each tick only burns ``--work-us``
of CPU (the graph's measured tick -> command time, so that it stands for a
perfect control path of the same length).

A tick is on time when ``wake-up lateness + work`` ends before the next tick,
the graph's own rule for a command. Run side by side with the graph
(interleaved rounds of ``bench realtime``), its on-time fraction is the best any
implementation of that length could reach on this machine at that moment.
Prints one JSON line: ``ticks``, ``on_time_fraction``, ``wake_p50_us``,
``wake_p99_us``, ``wake_p999_us``, ``wake_max_us``, ``stalls_over_500us``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def run(duration: float, period: float, work_us: float, spin_margin: float = 2.0e-4) -> dict:
    """Tick for ``duration`` seconds; returns the figures of the module docstring."""
    if not (duration > 0.0 and period > 0.0 and 0.0 <= work_us * 1e-6 < period):
        raise ValueError(f"duration = {duration!r}, period = {period!r}, work_us = {work_us!r}: "
                         "expected duration > 0, period > 0 and 0 <= work < period")
    period_ns, work_ns, margin_ns = int(period * 1e9), int(work_us * 1e3), int(spin_margin * 1e9)
    n = int(duration / period)
    late = np.zeros(n, dtype=np.int64)
    t0 = time.monotonic_ns()
    for k in range(n):
        deadline = t0 + (k + 1) * period_ns
        now = time.monotonic_ns()
        if deadline - now > margin_ns:
            time.sleep((deadline - now - margin_ns) * 1e-9)
        while time.monotonic_ns() < deadline:
            time.sleep(0)
        woke = time.monotonic_ns()
        late[k] = woke - deadline
        end = woke + work_ns
        while time.monotonic_ns() < end:
            pass
    us = late * 1e-3
    return {
        "ticks": int(n), "period_s": period, "work_us": float(work_us),
        "on_time_fraction": float(np.mean(late + work_ns < period_ns)),
        "wake_p50_us": float(np.percentile(us, 50)), "wake_p99_us": float(np.percentile(us, 99)),
        "wake_p999_us": float(np.percentile(us, 99.9)), "wake_max_us": float(us.max()),
        "stalls_over_500us": int(np.sum(us > 500.0)),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="timer_floor", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=20.0, help="seconds of ticking")
    p.add_argument("--period", type=float, default=1e-3, help="tick period (s)")
    p.add_argument("--work-us", type=float, default=250.0, help="CPU burnt per tick (µs)")
    p.add_argument("--spin-margin", type=float, default=2.0e-4, help="sleep until this long before a tick (s)")
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority (0: normal)")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    out: dict = {"rt_priority": args.rt_priority}
    if args.rt_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except OSError as exc:
            out["rt_error"] = str(exc)
    try:
        out.update(run(args.duration, args.period, args.work_us, args.spin_margin))
    except ValueError as exc:
        print(f"timer_floor: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
