"""``./maglev analyze BAG [--json] [--plots DIR]``: metrics and figures of a recorded run.

Thin: the logic is :func:`maglev_analysis.report.analyze` (docs/recording.md).
Exit status 0, 2 on a bad bag/arguments.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

HELP = "metrics (swing, settling, tracking, estimation, deadlines) and thesis-style plots of a bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="rosbag2 directory (or a single .mcap/.db3 file)")
    parser.add_argument("--json", action="store_true", help="print the whole report as JSON")
    parser.add_argument("--plots", metavar="DIR", default=None, help="write the figures (PNG) into DIR")
    parser.add_argument("--ns", metavar="NS", default=None,
                        help="namespace of the rig when the bag holds several")
    parser.add_argument("--move-distance", type=float, default=None, metavar="M",
                        help="requested move distance along y (m) when the bag cannot tell it")


def _fmt(v, scale=1e3, unit="mm") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v * scale:.4g} {unit}"


def run(args: argparse.Namespace) -> int:
    from maglev_analysis.report import analyze

    try:
        report = analyze(args.bag, plots=args.plots, namespace=args.ns, move_distance=args.move_distance)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"analyze: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report, allow_nan=False))
        return 0
    s, d = report["summary"], report["details"]
    rs = s.get("residual_swing_m") or {}
    rd = s.get("ring_down_time_s") or {}
    print(f"bag {report['bag']}: {d['samples']} samples over {d['duration_s']:.3f} s ({s['source']})")
    print(f"  max |x| while levitating   {_fmt(s.get('max_abs_x_m'))}")
    print(f"  settling time              {_fmt(s.get('settling_time_s'), 1, 's')}")
    print(f"  ring-down to 10 %          y {_fmt(rd.get('y'), 1, 's')}, z {_fmt(rd.get('z'), 1, 's')}")
    print(f"  residual swing             y {_fmt(rs.get('y'))}, z {_fmt(rs.get('z'))}"
          f" (after the {s.get('residual_swing_after')})")
    print(f"  final error                {_fmt(s.get('final_position_error_m'))}")
    est = s.get("rms_estimation_error_m") or {}
    print(f"  rms estimation error       x {_fmt(est.get('x'))}, y {_fmt(est.get('y'))}, z {_fmt(est.get('z'))}")
    dl = d.get("deadlines") or {}
    if "raw_sample" in dl:
        print(f"  raw_sample seqs missing    {dl['raw_sample']['missing']}")
    lat = dl.get("latency_receive_s")
    if lat:
        print(f"  sample->command latency    median {_fmt(lat['median'], 1e3, 'ms')}, p99 "
              f"{_fmt(lat['p99'], 1e3, 'ms')}, over one period: {lat.get('deadline_misses')}")
    if d.get("recorder"):
        print(f"  recorder drops             {d['recorder'].get('dropped')}")
    for f in report.get("plots", []):
        print(f"  figure {f}")
    return 0
