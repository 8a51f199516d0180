"""``./maglev fidelity``: the thesis's results, the product's linear predictions, the non-linear runs.

Thin command around :mod:`maglev_analysis.fidelity`: one row per quantity
(``source``, ``quantity``, ``law``, ``thesis`` with its conditions,
``predicted`` from the linear model and the discrete designed loop,
``measured`` from the non-linear simulation through the offline loop
:mod:`maglev_bringup.offline`, ``tolerance``, ``passed``,
``deviation_from_thesis`` with its reason). ``--json`` prints ``{"rows": [...],
"total", "passed", "failed"}``; ``--markdown FILE`` writes the table;
``--plots DIR`` writes the predicted against the measured time histories;
``--group`` runs a subset. Exit status 0 when every row passes, 1 when one
fails, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

HELP = ("the thesis's results against the product's linear predictions and the non-linear "
        "simulation, one row per quantity; exit 1 when a row fails")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print {rows, total, passed, failed} as JSON")
    parser.add_argument("--markdown", metavar="FILE", default=None, help="write the table as Markdown")
    parser.add_argument("--plots", metavar="DIR", default=None,
                        help="write predicted-against-measured plots (PNG) into DIR")
    parser.add_argument("--group", action="append", default=[], metavar="NAME",
                        help="run only this group of rows (repeatable; see --list)")
    parser.add_argument("--list", action="store_true", help="list the groups and exit")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def context(progress=None):
    """The :class:`maglev_analysis.fidelity.FidelityContext` of the configuration in ``config/``."""
    from maglev_analysis import fidelity as F
    from maglev_bringup import offline
    from maglev_model.params import load_params

    def run(name, **kw):
        t0 = time.monotonic()
        res = offline.run(name, **kw)
        if progress is not None:
            sim = kw.get("sim")
            progress(f"{name}{' ' + str(sim) if sim else ''}: {time.monotonic() - t0:.1f} s")
        return res

    return F.FidelityContext(load_params(), offline._node_parameters("controller", {}),
                             offline._node_parameters("estimator", offline.SIMULATED_RIG_ESTIMATOR),
                             run, offline.load_scenario, offline.sim_options)


def run(args: argparse.Namespace) -> int:
    from maglev_analysis import fidelity as F

    if args.list:
        print("\n".join(F.GROUPS))
        return 0
    unknown = [g for g in args.group if g not in F.GROUPS]
    if unknown:
        print(f"error: --group {unknown[0]!r}: expected one of {', '.join(F.GROUPS)}", file=sys.stderr)
        return 2
    say = None if args.quiet else (lambda text: print(f"fidelity: {text}", file=sys.stderr, flush=True))
    ctx = context(say)
    t0 = time.monotonic()
    rows = F.build_rows(ctx, args.group or None)
    out = F.summary(rows)
    out["wall_time_s"] = time.monotonic() - t0
    if args.markdown:
        with open(args.markdown, "w", encoding="utf-8") as fh:
            fh.write(F.format_markdown(rows))
    if args.plots:
        written = F.plot_histories(ctx, args.plots)
        if say:
            say(f"{len(written)} plots in {args.plots}")
    if args.json:
        print(json.dumps(out, allow_nan=False))
    else:
        print(F.format_table(rows))
        print(f"\n{out['passed']} of {out['total']} rows passed ({out['wall_time_s']:.0f} s)")
    return 0 if not out["failed"] else 1
