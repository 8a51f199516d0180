"""``./maglev faults``: fault injection against the running graph (:mod:`maglev_bench.faults`).

Cases (``--list``; select with ``--case NAME``, repeatable): kill the
estimator, the controller, the recorder; Hall sensor h1 stuck, saturated,
open; the current sensor open; 5 % and 30 % sample loss; late commands;
board link loss; malformed packets; bad service inputs; bad YAML. Graph cases
run in lockstep with the recorder on. For each: the expected and the
observed outcome (the ball never touches the pole face; levitation goes on
or a controlled landing; nothing recorded before the fault is lost; a clear
diagnostic) and ``passed``.

``--json``: one object ``{"cases": [{name, expected, observed, passed, ...}],
"passed", "total"}``. Exit status 0 when every selected case passed, 1 when
one failed, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys

HELP = "inject faults into the running graph (kills, sensor faults, loss, link loss, bad inputs) and judge"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--case", action="append", default=[], metavar="NAME", help="run only this case")
    parser.add_argument("--list", action="store_true", help="list the cases")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--keep", action="store_true", help="keep the bags and logs (path in the output)")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    from maglev_bench import faults
    from maglev_bench.common import finite, machine

    names = faults.names()
    if args.list:
        print(json.dumps({"cases": names}) if args.json else "\n".join(names))
        return 0
    bad = [c for c in args.case if c not in names]
    if bad:
        print(f"error: case = {bad[0]!r}: expected one of {', '.join(names)}", file=sys.stderr)
        return 2
    progress = None if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    result = faults.run(args.case or None, progress or (lambda _m: None), keep=args.keep)
    result["machine"] = machine()
    result = finite(result)
    if args.json:
        print(json.dumps(result, indent=1, default=str))
    else:
        for c in result["cases"]:
            print(f"{'PASS' if c.get('passed') else 'FAIL'}  {c['name']}")
            print(f"      expected: {c.get('expected')}")
            print(f"      observed: {c.get('observed')}")
        print(f"{result['passed']} of {result['total']} passed")
    return 0 if result["passed"] == result["total"] else 1
