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
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report))
    return 0
