"""``./maglev design``: derived plant constants, LQR and Kalman designs, PBH.

Thin command: the report is :func:`maglev_control.design.design_report`.
A parameter problem (missing key, wrong type, non-physical value, missing
file) prints ``error: <message naming the key>`` and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys

HELP = "print the derived plant constants and the LQR/Kalman designs (continuous and discrete)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config", metavar="FILE", default="",
        help="plant parameter file (default: installed/repo config/plant.yaml)",
    )
    parser.add_argument(
        "--controller-config", metavar="FILE", default="",
        help="controller parameter file with lqr.q_diag/r_diag (default: config/controller.yaml)",
    )
    parser.add_argument(
        "--estimator-config", metavar="FILE", default="",
        help="estimator parameter file with kalman.q_diag/r_diag (default: config/estimator.yaml)",
    )
    parser.add_argument(
        "--period", metavar="S", type=float, default=None,
        help="discrete design period in s (default: loop_period of controller.yaml)",
    )
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument(
        "--plots", metavar="DIR", default="",
        help="write Nyquist and Bode PNGs of the loops broken at each plant input (Figs 4.5-4.8, 6.11)",
    )


def run(args: argparse.Namespace) -> int:
    from maglev_control.design import design_report, format_report, load_controller_weights
    from maglev_estimator.design import load_estimator_weights
    from maglev_model.params import load_params
    from maglev_model.validation import ParameterError

    try:
        params = load_params(args.config or None)
        controller = load_controller_weights(args.controller_config or None)
        estimator = load_estimator_weights(args.estimator_config or None)
        report = design_report(params, controller, estimator, args.period)
    except ParameterError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if getattr(args, "plots", ""):
        from maglev_control import margins

        loops = margins.design_loops(params, controller, estimator, args.period)
        for path in margins.plot_loops(loops, args.plots):
            print(f"wrote {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        from maglev_control.margins import format_margin_table

        print(format_report(report))
        print("Loop margins at the plant input (discrete, delay included; ISO 14839-3 zone A: |S| < 3)")
        print(format_margin_table(report["margins"]))
    return 0
