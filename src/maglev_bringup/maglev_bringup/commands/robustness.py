"""``./maglev robustness``: how the designs fare on plants other than the one they were designed for.

Thin command around :mod:`maglev_bringup.robustness`: ``--draws N`` random
truth plants (every plant parameter scaled by a factor uniform in ``[1 - F,
1 + F]``, ``--spread F``; the Hall parameters by ``--hall-spread``), each run
offline on ``--scenario`` (default ``robustness_default``: lift-off, the
thesis impulses, 250 mm at 225 mm/s, landing) with the estimator and the
controller designed on ``config/plant.yaml``; ``--sweep``: each parameter
alone, its lowest and highest passing factor in [0.5, 2.0] (bisection to 1 %).
Every draw is judged by the success criteria
(:data:`maglev_bringup.robustness.CRITERIA`) and its linearised plant closed
with the nominal discrete design (stability, sensitivity peaks).

Runs go to the local cores (``--workers``, processes) or, with
``--scheduler ADDRESS``, to a Dask cluster; progress on stderr (tqdm).
``--json``: ``success_fraction``, ``draws``, ``single_parameter_limits``,
``worst`` and the study's settings. Bad arguments exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

HELP = ("plant-error study: random truth plants (--draws, --spread) and one-parameter limits "
        "(--sweep) of the designs on config/plant.yaml, judged by the success criteria")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--draws", type=int, default=0, metavar="N", help="random plants to run (default 0)")
    parser.add_argument("--spread", type=float, default=0.05, metavar="F",
                        help="plant factors uniform in [1-F, 1+F] (default 0.05)")
    parser.add_argument("--hall-spread", type=float, default=0.02, metavar="F",
                        help="Hall model factors uniform in [1-F, 1+F] (default 0.02)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    parser.add_argument("--scenario", default=None, metavar="NAME",
                        help="scenario of every run (default robustness_default)")
    parser.add_argument("--sweep", action="store_true",
                        help="per parameter alone: lowest and highest passing factor in [0.5, 2.0]")
    parser.add_argument("--parameters", default=None, metavar="NAMES",
                        help="comma list of the parameters to sweep (default all)")
    parser.add_argument("--controller", action="append", default=[], metavar="NAME=VALUE",
                        help="controller parameter override, as simulate (e.g. levitation_law=lqi)")
    parser.add_argument("--estimator", action="append", default=[], metavar="NAME=VALUE",
                        help="estimator parameter override, as simulate")
    parser.add_argument("--sim", action="append", default=[], metavar="NAME=VALUE",
                        help="simulator option override, as simulate")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated time of each run (s, default the scenario's)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="local processes (default: the cores; 1: in this process)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on this Dask scheduler (dask.distributed, e.g. tcp://host:8786)")
    parser.add_argument("--worst", type=int, default=5, metavar="N", help="worst draws listed (default 5)")
    parser.add_argument("--no-loops", action="store_true",
                        help="skip the linear loop check (stability, sensitivity) of each draw")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def _check(args) -> tuple:
    """The study, the sweep's parameters and the levitation law from the arguments
    (``ValueError`` naming a bad one)."""
    from maglev_bringup import offline
    from maglev_bringup import robustness as R
    from maglev_bringup.commands.simulate import _overrides
    from maglev_bringup.truth_plant import PARAMETERS
    from maglev_model.params import load_params
    from maglev_model.validation import check_int, check_range

    check_int("draws", args.draws, 0)
    check_int("worst", args.worst, 0)
    if args.workers is not None:
        check_int("workers", args.workers, 1)
    check_range("spread", args.spread, 0.0, 1.0, high_inclusive=False)
    check_range("hall_spread", args.hall_spread, 0.0, 1.0, high_inclusive=False)
    check_int("seed", args.seed, 0)
    if args.draws == 0 and not args.sweep:
        raise ValueError("draws = 0 and no --sweep: expected --draws N > 0 and/or --sweep")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise ValueError(f"duration = {args.duration!r}: expected a finite value > 0 (s)")
    names = list(PARAMETERS)
    if args.parameters:
        names = [n.strip() for n in args.parameters.split(",") if n.strip()]
        for n in names:
            if n not in PARAMETERS:
                raise ValueError(f"parameters: {n!r}: expected names of {', '.join(PARAMETERS)}")
    study = R.Study(scenario=args.scenario or R.DEFAULT_SCENARIO,
                    controller=_overrides(args.controller, "controller"),
                    estimator=_overrides(args.estimator, "estimator"),
                    sim=_overrides(args.sim, "sim"), duration=args.duration, loops=not args.no_loops)
    # build what every run builds once here, so that a bad override exits 2 before any run
    sc = offline.load_scenario(study.scenario)
    design = load_params()
    ctl = offline.make_controller(design, sc.dt, {**sc.controller, **dict(study.controller)})
    offline.make_observer(design, sc.dt, {**sc.estimator, **dict(study.estimator)})
    offline.sim_options({**dict(sc.sim), **dict(study.sim)})
    return study, names, ctl.law


class _Progress:
    """tqdm on stderr (nothing with --quiet)."""

    def __init__(self, total: int, desc: str, quiet: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc=desc, file=sys.stderr, disable=quiet, unit="run",
                        dynamic_ncols=True)

    def __call__(self) -> None:
        self.bar.update(1)

    def close(self) -> None:
        self.bar.total = self.bar.n
        self.bar.refresh()
        self.bar.close()


def run_study(args, study, names, law: str) -> dict:
    """Run the study of ``args`` (levitation law ``law``) and return the JSON result."""
    from maglev_bringup import robustness as R

    t0 = time.perf_counter()
    out: dict = {"scenario": study.scenario, "law": law, "controller": dict(study.controller),
                 "spread": args.spread, "hall_spread": args.hall_spread, "seed": args.seed,
                 "criteria": dict(R.LIMITS), "scheduler": args.scheduler,
                 "workers": None if args.scheduler else args.workers}

    def execute(tasks, progress):
        return R.execute(R.run_task, tasks, workers=args.workers, scheduler=args.scheduler,
                         progress=progress)

    draws: list = []
    if args.draws:
        factors = R.draw_factors(args.draws, args.spread, args.hall_spread, args.seed)
        bar = _Progress(len(factors), "draws", args.quiet)
        try:
            draws = execute([(study, f) for f in factors], bar)
        finally:
            bar.close()
        for i, d in enumerate(draws):
            d["index"] = i
    out["n_draws"] = len(draws)
    out["success_fraction"] = (sum(bool(d["passed"]) for d in draws) / len(draws)) if draws else None
    out["draws"] = draws
    walls = [d["wall_time_s"] for d in draws if d.get("wall_time_s") is not None]
    out["draw_wall_time_s"] = {"mean": sum(walls) / len(walls), "max": max(walls)} if walls else None
    out["worst"] = R.worst(draws, args.worst) if draws else []
    out["single_parameter_limits"] = None
    if args.sweep:
        bar = _Progress(R.sweep_evaluations(len(names)), "sweep", args.quiet)
        try:
            out["single_parameter_limits"] = R.sweep(study, names, run=lambda tasks: execute(tasks, bar))
        finally:
            bar.close()
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def _mm(v, scale=1e3, digits=3) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v * scale:.{digits}f}"


def print_result(out: dict) -> None:
    """The text report: one line per draw, the summary, the sweep's table."""
    if out["draws"]:
        print(f"{'draw':>4}  {'pass':4}  {'failed':24}  {'max|x| mm':>9}  {'offset um':>9}  "
              f"{'swing mm':>8}  {'final mm':>8}  {'stable':6}  {'|S|max':>6}")
        for d in out["draws"]:
            loop = d.get("loop") or {}
            peaks = (loop.get("sensitivity_peak") or {}).values()
            print(f"{d['index']:>4}  {'yes' if d['passed'] else 'no':4}  {str(d['failed'] or '-'):24}  "
                  f"{_mm(d.get('max_abs_x_m')):>9}  {_mm(d.get('offset_m'), 1e6, 1):>9}  "
                  f"{_mm(d.get('residual_swing_m')):>8}  {_mm(d.get('final_error_m')):>8}  "
                  f"{str(loop.get('stable', 'n/a')):6}  {_mm(max(peaks) if peaks else None, 1, 2):>6}")
        print(f"law {out['law']}, spread {out['spread']:g} (Hall {out['hall_spread']:g}), seed {out['seed']}: "
              f"{out['success_fraction'] * 100:.0f} % of {out['n_draws']} draws pass; "
              f"a draw takes {out['draw_wall_time_s']['mean']:.1f} s")
    lim = out.get("single_parameter_limits")
    if lim:
        print(f"{'parameter':9}  {'low':>6}  {'high':>6}  failing beyond (low / high)")
        for name, v in lim.items():
            print(f"{name:9}  {_mm(v.get('low'), 1, 2):>6}  {_mm(v.get('high'), 1, 2):>6}  "
                  f"{v.get('low_failed') or '-'} / {v.get('high_failed') or '-'}"
                  + (f"  (nominal fails: {v['nominal_failed']})" if v.get("nominal_failed") else ""))
    print(f"wall time {out['wall_time_s']:.1f} s")


def run(args: argparse.Namespace) -> int:
    from maglev_model.validation import ParameterError

    try:
        st, names, law = _check(args)
    except (ParameterError, ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = run_study(args, st, names, law)
    if args.json:
        from maglev_bringup.offline import to_jsonable

        print(json.dumps(to_jsonable(out), allow_nan=False))
    else:
        print_result(out)
    return 0
