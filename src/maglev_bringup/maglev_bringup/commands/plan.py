"""``./maglev plan``: the natural-period conveyance profile of one move (SPEC section 8).

Thin command around :func:`maglev_control.trajectory.plan_profile`. Prints the
planned parameters (``cruise_time``, ``max_speed``, ``duration``,
``accel_time``, ...) and the profile sampled at ``--dt`` (``t``, ``a``, ``v``,
``p``; the planned end is appended as the last sample).  ``--period`` defaults
to the model's natural period ``2 pi / w_n`` of the plant file.  Bad input
(NaN, speed <= 0 or above the slider limit, period outside [0.05, 5] s, ...)
prints ``error: <reason>`` and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

HELP = "plan a natural-period conveyance profile (cruise time, effective speed, samples)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--distance", metavar="D", type=float, required=True,
                        help="signed move distance (m)")
    parser.add_argument("--vmax", metavar="V", type=float, required=True,
                        help="maximum slider speed V_m (m/s, > 0)")
    parser.add_argument("--period", metavar="T", type=float, default=None,
                        help="natural period Ty (s, default: 2 pi / w_n of the plant file)")
    parser.add_argument("--dt", metavar="S", type=float, default=1e-3,
                        help="sample period of the printed profile (s, default 0.001)")
    parser.add_argument("--config", metavar="FILE", default="",
                        help="plant parameter file (default: installed/repo config/plant.yaml)")
    parser.add_argument("--speed-limit", metavar="V", type=float, default=None,
                        help="slider speed limit (m/s, default: the conveyor default 0.5)")
    parser.add_argument("--json", action="store_true",
                        help="print {params, samples} as JSON")


def run(args: argparse.Namespace) -> int:
    from maglev_control.conveyor import ConveyorConfig
    from maglev_control.trajectory import plan_profile
    from maglev_model.validation import ParameterError, check_positive

    try:
        if args.period is None:
            from maglev_model.params import load_params

            period = load_params(args.config or None).plant.natural_period
        else:
            period = args.period
        limit = ConveyorConfig().speed_limit if args.speed_limit is None else check_positive(
            "speed_limit", args.speed_limit, "m/s")
        dt = check_positive("dt", args.dt, "s")
        profile = plan_profile(args.distance, args.vmax, period, speed_limit=limit)
        if profile.duration / dt > 1e7:
            raise ParameterError(
                f"dt = {dt!r}: expected at most 1e7 samples over {profile.duration!r} s (s)")
        samples = profile.sample(dt)
    except ParameterError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    params = profile.params.as_dict()
    if args.json:
        out = {"params": params, "samples": {k: v.tolist() for k, v in samples.items()}}
        print(json.dumps(out))
        return 0
    for key, value in params.items():
        unit = {"distance": "m", "requested_speed": "m/s", "max_speed": "m/s"}.get(key, "s")
        text = value if isinstance(value, bool) else f"{value:.6g} {unit}"
        print(f"{key:16s} {text}")
    step = max(1, int(math.ceil(samples["t"].size / 20)))
    print(f"\n{'t (s)':>10} {'a (m/s^2)':>12} {'v (m/s)':>10} {'p (m)':>10}")
    idx = list(range(0, samples["t"].size, step))
    if idx[-1] != samples["t"].size - 1:
        idx.append(samples["t"].size - 1)
    for i in idx:
        print(f"{samples['t'][i]:10.4f} {samples['a'][i]:12.5f} {samples['v'][i]:10.5f} "
              f"{samples['p'][i]:10.6f}")
    return 0
