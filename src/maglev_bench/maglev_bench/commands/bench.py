"""``./maglev bench``: real-time performance of the node graph (docs/performance.md).

``./maglev bench [NAME ...] [--json] [--markdown FILE] [--quick]`` runs the
sub-benchmarks by name (default: all, in this order):

``floor``     rclpy ping-pong hop latency with the graph's message types, two
              processes; with the executor / spin / QoS / transport /
              publication-mode / composition / priority matrix
``realtime``  the real-time graph at 1 kHz (key ``realtime_1khz``): on-time
              fraction, sample-to-command latency p50/p99/max, lost samples, CPU
``lockstep``  control steps per wall second through the full lockstep graph
``sim``       the offline simulator against python-control (maglev_sim.bench)
``recorder``  recorder throughput with zero drops
``multirig``  N rigs in separate namespaces at 1 kHz, N raised until deadlines break

``--json`` prints one JSON object: ``machine`` plus one key per benchmark
(``floor``, ``realtime_1khz``, ``lockstep``, ``sim``, ``recorder``,
``multirig``). ``./maglev bench sim --json`` prints the simulator's figures
at the top level too (``real_time_factor``, ``python_control_real_time_factor``,
``speedup_vs_python_control``). ``--markdown FILE`` writes a table that names
the machine and its load. Exit status 0 (2 on bad arguments); the targets
are reported, not enforced (``--check`` makes a missed target exit 1).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

HELP = "benchmark the graph: rclpy floor, real time at 1 kHz, lockstep, simulator, recorder, N rigs"

KEYS = {"floor": "floor", "realtime": "realtime_1khz", "lockstep": "lockstep", "sim": "sim",
        "recorder": "recorder", "multirig": "multirig"}

TARGETS = {
    "realtime_1khz.on_time_fraction": (">=", 0.999),
    "realtime_1khz.latency_p99_ms": ("<=", 0.5),
    "realtime_1khz.lost_samples": ("<=", 0),
    "lockstep.steps_per_second": (">=", 2000.0),
    "sim.real_time_factor": (">=", 50.0),
    "sim.speedup_vs_python_control": (">=", 10.0),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"benchmarks to run: {', '.join(KEYS)} (default: all)")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--markdown", metavar="FILE", help="write a markdown table of the results")
    parser.add_argument("--quick", action="store_true", help="fewer variants, shorter runs (smoke test)")
    parser.add_argument("--rounds", type=int, default=None, help="interleaved rounds per variant")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="wall seconds of each graph measurement")
    parser.add_argument("--variants", default=None, metavar="A,B",
                        help="floor: variant names (default: all)")
    parser.add_argument("--max-rigs", type=int, default=None, help="multirig: largest N")
    parser.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def _module(name: str):
    import importlib

    return importlib.import_module(f"maglev_bench.{name}")


def _get(results: dict, dotted: str):
    x = results
    for part in dotted.split("."):
        x = x.get(part) if isinstance(x, dict) else None
    return x


def check_targets(results: dict) -> list[dict]:
    out = []
    for key, (op, target) in TARGETS.items():
        value = _get(results, key)
        if value is None:
            if key.split(".")[0] in results:
                out.append({"key": key, "target": f"{op} {target}", "value": None, "met": False})
            continue
        met = value >= target if op == ">=" else value <= target
        out.append({"key": key, "target": f"{op} {target}", "value": value, "met": bool(met)})
    return out


def run(args: argparse.Namespace) -> int:
    names = args.names or list(KEYS)
    unknown = [n for n in names if n not in KEYS]
    if unknown:
        print(f"error: benchmark = {unknown[0]!r}: expected one of {', '.join(KEYS)}", file=sys.stderr)
        return 2
    for opt in ("rounds", "max_rigs"):
        v = getattr(args, opt)
        if v is not None and v < 1:
            print(f"error: --{opt.replace('_', '-')} = {v}: expected >= 1", file=sys.stderr)
            return 2
    if args.duration is not None and not args.duration > 0:
        print(f"error: --duration = {args.duration}: expected > 0", file=sys.stderr)
        return 2
    from maglev_bench.common import finite, machine

    progress = None if args.quiet else (lambda m: print(f"bench: {m}", file=sys.stderr, flush=True))
    options = {"quick": args.quick, "progress": progress}
    if args.rounds is not None:
        options["rounds"] = args.rounds
    if args.duration is not None:
        options["duration"] = args.duration
    if args.variants:
        options["variants"] = args.variants.split(",")
    if args.max_rigs is not None:
        options["max_rigs"] = args.max_rigs
    if args.quick:
        options.setdefault("rounds", 1)
        options.setdefault("duration", 5.0)
        options.setdefault("count", 800)
    results: dict = {"machine": machine()}
    t0 = time.monotonic()
    for name in names:
        opts = dict(options)
        if name == "multirig":
            opts.pop("rounds", None)
        try:
            results[KEYS[name]] = _module(name).run(opts)
        except Exception as exc:  # noqa: BLE001 - one broken benchmark must not hide the others
            results[KEYS[name]] = {"error": f"{type(exc).__name__}: {exc}"}
    results["machine"]["load_average_end"] = list(__import__("os").getloadavg())
    results["wall_s"] = round(time.monotonic() - t0, 1)
    results["targets"] = check_targets(results)
    if names == ["sim"] and isinstance(results.get("sim"), dict):
        for k, v in results["sim"].items():
            results.setdefault(k, v)
    results = finite(results)
    if args.markdown:
        from maglev_bench.report import markdown

        with open(args.markdown, "w") as f:
            f.write(markdown(results))
    if args.json:
        print(json.dumps(results, indent=1, allow_nan=False))
    else:
        from maglev_bench.report import markdown

        print(markdown(results))
    missed = [t for t in results["targets"] if not t["met"]]
    return 1 if (args.check and missed) else 0
