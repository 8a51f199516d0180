"""``./maglev soak``: long lockstep run at 1 kHz (:mod:`maglev_bench.soak`).

``./maglev soak --minutes 60 --json``: 60 min of simulated time in lockstep
with the ball levitating; reports memory growth (RSS of each process after
lift-off vs at the end; target <= 5 %), estimate drift (estimate - truth per
window), deadline statistics (missing/late commands, seq gaps, steps per wall
second) and whether the ball is still levitating. ``--bag DIR`` records the
run (every topic of ``config/recorder.yaml``) into a new bag directory and
reports its files, size, counts and the recorder's losses (dropped in the
recorder, lost upstream); ``--pace N`` sets the sim's lockstep pace (periods
per wall second at most, 0 = unpaced; default: as the graph ships, 500/s when
recording). Exit status 0 when the run completed, stayed levitating, never
touched the pole face, no process grew more than 5 % and (with ``--bag``) the
bag was closed complete; 1 otherwise; 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys

HELP = "soak the lockstep graph for --minutes of sim time: memory growth, estimate drift, deadlines"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, default=60.0, help="simulated minutes (default 60)")
    parser.add_argument("--window", type=float, default=60.0, metavar="S",
                        help="statistics window in simulated seconds (default 60)")
    parser.add_argument("--bag", default=None, metavar="DIR",
                        help="record the run into this new bag directory (every topic of config/recorder.yaml)")
    parser.add_argument("--pace", type=float, default=None, metavar="N",
                        help="lockstep periods per wall second at most, 0 = unpaced "
                             "(default: the shipped graph's, 500 when recording)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    from maglev_bench import soak
    from maglev_bench.common import machine

    if not args.minutes > 0:
        print(f"error: --minutes = {args.minutes}: expected > 0", file=sys.stderr)
        return 2
    if not args.window > 0:
        print(f"error: --window = {args.window}: expected > 0", file=sys.stderr)
        return 2
    from maglev_model.validation import ParameterError

    progress = (lambda _m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    try:
        res = soak.run(args.minutes, min(args.window, args.minutes * 60.0), progress=progress,
                       bag=args.bag, pace=args.pace)
    except ParameterError as exc:
        print(f"error: --{exc}", file=sys.stderr)
        return 2
    res["machine"] = machine()
    growth = (res.get("memory") or {}).get("max_growth_percent")
    bag = res.get("bag")
    ok = bool(res.get("ok") and res.get("levitating_at_end") and not res.get("touched_pole_face")
              and growth is not None and growth <= 5.0
              and (args.bag is None or (bag is not None and bag.get("complete"))))
    res["passed"] = ok
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        mem = res.get("memory") or {}
        est = res.get("estimate") or {}
        dl = res.get("deadlines") or {}
        print(f"soak {res.get('config')}: {res.get('sim_minutes_done')} of {args.minutes:g} sim min in "
              f"{res.get('wall_minutes')} wall min; {res.get('error', '')}")
        print(f"  memory growth %: {mem.get('growth_percent')}")
        print(f"  estimate drift (m, x y z): {est.get('drift_m')}")
        print(f"  deadlines: {dl}")
        print(f"  levitating at end {res.get('levitating_at_end')}, pole touched {res.get('touched_pole_face')}")
        if bag is not None:
            rec = bag.get("recorder") or {}
            print(f"  bag {bag.get('bag')}: {bag.get('files')} files, {bag.get('size_bytes', 0) / 1e6:.1f} MB, "
                  f"{bag.get('message_count')} messages over {bag.get('duration_s', 0.0):.1f} s, "
                  f"complete {bag.get('complete')}; recorder dropped {rec.get('dropped')}, "
                  f"lost upstream {rec.get('middleware_gaps')} {bag.get('error', '')}")
        print("PASS" if ok else "FAIL")
    return 0 if ok else 1
