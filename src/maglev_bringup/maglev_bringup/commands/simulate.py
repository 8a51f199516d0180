"""``./maglev simulate``: run a scenario in the offline closed loop (no ROS graph).

Thin command around :mod:`maglev_bringup.offline`: rig -> observer ->
controller (+ conveyor, mode machine) -> rig with the one-sample delay, driven
by ``config/scenarios/<NAME>.yaml``. Prints the metrics (``--json``: one JSON
object with ``metrics``, ``scenario``, ``steps``, ``wall_time_s``,
``steps_per_second``, ``moves``, ``requests``, ``events``; ``--histories``
adds the time histories). ``--list`` names the scenarios. An unknown
scenario name exits with status 2 and lists the valid ones.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

HELP = "run a scenario offline (rig + observer + controller, no ROS) and print its metrics"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", "-s", metavar="NAME", help="scenario name (see --list)")
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated time (s, default: the scenario's)")
    parser.add_argument("--seed", type=int, default=None, help="noise seed (default: the scenario's)")
    parser.add_argument("--record-every", type=int, default=1, metavar="N",
                        help="keep every N-th sample in the histories (long runs)")
    parser.add_argument("--histories", action="store_true",
                        help="with --json: include the time histories")
    parser.add_argument("--sim", action="append", default=[], metavar="NAME=VALUE",
                        help="simulator option override (SimOptions name; YAML value), repeatable")
    parser.add_argument("--controller", action="append", default=[], metavar="NAME=VALUE",
                        help="controller parameter override (flat name of config/controller.yaml)")
    parser.add_argument("--estimator", action="append", default=[], metavar="NAME=VALUE",
                        help="estimator parameter override (flat name of config/estimator.yaml)")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def _overrides(items: list[str], what: str) -> dict:
    import yaml

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--{what} {item!r}: expected NAME=VALUE")
        out[key.strip()] = yaml.safe_load(value)
    return out


def _scenario_names() -> list[str]:
    from maglev_bringup import offline

    return offline.list_scenarios()


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return ", ".join(f"{k} {_fmt(v)}" for k, v in value.items())
    return str(value)


def run(args: argparse.Namespace) -> int:
    try:
        names = _scenario_names()
    except ImportError as exc:
        print(f"error: scenarios are not available ({exc})", file=sys.stderr)
        return 1
    if args.list:
        if args.json:
            print(json.dumps({"scenarios": names}))
        else:
            print("\n".join(names))
        return 0
    if not args.scenario or args.scenario not in names:
        what = f"scenario = {args.scenario!r}" if args.scenario else "no --scenario given"
        print(f"error: {what}: expected one of {', '.join(names)}", file=sys.stderr)
        return 2
    from maglev_bringup import offline
    from maglev_model.validation import ParameterError

    try:
        sim = _overrides(args.sim, "sim")
        ctl = _overrides(args.controller, "controller")
        est = _overrides(args.estimator, "estimator")
        if args.record_every < 1:
            raise ValueError(f"record_every = {args.record_every}: expected >= 1")
        progress = None
        if not args.quiet:
            def progress(t: float) -> None:
                print(f"\rsimulate: t = {t:6.1f} s", end="", file=sys.stderr, flush=True)
        result = offline.run(args.scenario, duration=args.duration, seed=args.seed, sim=sim,
                             controller=ctl, estimator=est, record_every=args.record_every,
                             progress=progress)
        if progress is not None:
            print("", file=sys.stderr)
    except (ParameterError, ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.as_dict(histories=args.histories), allow_nan=False))
        return 0
    print(f"scenario {result.scenario}: {result.steps} steps in {result.wall_time:.2f} s "
          f"({result.steps_per_second:.0f} steps/s)")
    for key, value in result.metrics.items():
        if key == "ring_down":
            for r in value:
                print(f"  {'ring_down @ ' + _fmt(r['t']) + ' s':28s} y {_fmt(r.get('y'))} s, "
                      f"z {_fmt(r.get('z'))} s")
            continue
        print(f"  {key:28s} {_fmt(value)}")
    for mv in result.moves:
        print(f"  move at {mv['t']:.3f} s: {'accepted' if mv['accepted'] else 'refused: ' + mv['reason']}")
    return 0
