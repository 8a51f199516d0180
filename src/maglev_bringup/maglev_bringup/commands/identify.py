"""``./maglev identify <procedure> --data FILE | --simulate [--seed N] [--json]``.

Parameter identification of the rig as the source does it (SPEC section 11;
thesis 2.5, 3.3, 6.1). Thin: the procedures are
:mod:`maglev_analysis.procedures` (data columns there and in
docs/recording.md). The result is printed as a YAML snippet with the keys of
``config/plant.yaml`` (``--output FILE`` writes it), or as JSON with the
identified values, the snippet and, with ``--simulate``, the simulator's
true values and the relative errors.

Exit status: 0; 1 when ``--tolerance`` is given and a relative error
exceeds it; 2 on bad arguments or data.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "identify k, X0, Q, L0, Hall a..s, k_y, c_y, T from data (CSV/bag) or a simulated experiment"


def _procedures():
    from maglev_analysis.procedures import PROCEDURES

    return PROCEDURES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    names = ["force", "inductance", "hall", "hall-per-sensor", "horizontal", "slider"]
    parser.add_argument("procedure", choices=names + ["all"],
                        help="force (k, X0), inductance (Q, L0), hall (a, b, p, s, q, r), "
                             "hall-per-sensor (6.1), horizontal (k_y, c_y), slider (T), all")
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="FILE", help="CSV file (header row, SI units) or rosbag2 bag")
    src.add_argument("--simulate", action="store_true",
                     help="run the source's experiment on the simulated rig (noisy) and fit it")
    parser.add_argument("--seed", type=int, default=0, help="noise seed of the simulated experiment")
    parser.add_argument("--plant", metavar="FILE", default="",
                        help="plant.yaml of the simulated rig and of the known constants (m, g, X1, ...)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--output", metavar="FILE", help="write the YAML snippet to FILE")
    parser.add_argument("--save-data", metavar="FILE",
                        help="write the (simulated) data as CSV (all: FILE with the procedure appended)")
    parser.add_argument("--tolerance", type=float, default=None, metavar="REL",
                        help="with --simulate: exit 1 when a relative error exceeds REL (e.g. 0.02)")


def run(args: argparse.Namespace) -> int:
    from maglev_analysis import procedures as P
    from maglev_model.params import load_params
    from maglev_model.validation import ParameterError

    try:
        params = load_params(args.plant or None)
    except ParameterError as exc:
        print(f"identify: error: {exc}", file=sys.stderr)
        return 2
    names = list(P.PROCEDURES) if args.procedure == "all" else [args.procedure]
    if args.procedure == "all" and args.data:
        print("identify: error: 'all' needs --simulate (one data file holds one experiment)", file=sys.stderr)
        return 2
    results = []
    for name in names:
        try:
            data = P.load_data(args.data, name) if args.data else None
            res = P.run(name, params, data=data, simulate=args.simulate, seed=args.seed)
        except (OSError, ValueError, KeyError, RuntimeError) as exc:
            print(f"identify: {name}: error: {exc}", file=sys.stderr)
            return 2
        if args.save_data:
            target = Path(args.save_data)
            if len(names) > 1:
                target = target.with_name(f"{target.stem}_{name}{target.suffix or '.csv'}")
            P.write_columns(target, res["data"], comment=f"maglev identify {name}: {res['summary']}"
                            + (f" (simulated, seed {args.seed})" if args.simulate else ""))
        results.append(res)
    config = P.merge_config([r["config"] for r in results])
    lines = [f"identified by ./maglev identify {args.procedure} "
             + (f"--simulate --seed {args.seed}" if args.simulate else f"--data {args.data}")]
    for r in results:
        if "relative_error" in r:
            worst = max(r["relative_error"].values()) if r["relative_error"] else 0.0
            lines.append(f"{r['procedure']}: largest relative error vs the simulator {worst:.3%}")
    snippet = P.config_yaml(config, "\n".join(lines))
    if args.output:
        Path(args.output).write_text(snippet, encoding="utf-8")
    if args.json:
        out = {"procedures": [{k: v for k, v in r.items() if k != "data"} for r in results],
               "config": config, "yaml": snippet}
        print(json.dumps(P.jsonable(out), allow_nan=False))
    else:
        print(snippet, end="")
    if args.tolerance is not None and args.simulate:
        bad = [(r["procedure"], k, e) for r in results for k, e in r.get("relative_error", {}).items()
               if e > args.tolerance]
        for proc, key, err in bad:
            print(f"identify: {proc}: {key} off by {err:.3%} (> {args.tolerance:.3%})", file=sys.stderr)
        if bad:
            return 1
    return 0
