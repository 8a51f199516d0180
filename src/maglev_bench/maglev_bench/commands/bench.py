"""``./maglev bench``: real-time performance of the node graph (docs/performance.md).

``./maglev bench [NAME ...] [--json] [--markdown FILE] [--quick]`` runs the
sub-benchmarks by name (default: all, in this order):

``floor``     rclpy ping-pong hop latency with the graph's message types, two
              processes; with the executor / spin / QoS / transport /
              publication-mode / composition / priority matrix
``realtime``  the shipped real-time graph at 1 kHz, for each rig (keys
              ``realtime_1khz``: the simulated rig; ``realtime_1khz_board``: the board
              emulator over UDP through the shipped rig host; ``..._recorded``: the
              same with the recorder on; ``realtime_1khz_console``: the simulated rig with
              the operator's console and a client watching it): on-time fraction, latency p50/p99/max, lost
              samples, CPU, and ``floor``: the machine's timer floor in the same rounds
              (``--stress``: busy processes on every core beside both)
``lockstep``  control steps per wall second through the full lockstep graph
``sim``       the offline simulator against python-control (maglev_sim.bench)
``recorder``  recorder throughput with zero drops
``multirig``  N rigs in separate namespaces at 1 kHz, N raised until deadlines break

``--json`` prints one JSON object: ``machine`` plus the keys of each benchmark
(``floor``, the five ``realtime_1khz*``, ``lockstep``, ``sim``, ``recorder``,
``multirig``). ``./maglev bench sim --json`` prints the simulator's figures
at the top level too (``real_time_factor``, ``python_control_real_time_factor``,
``speedup_vs_python_control``). ``--markdown FILE`` writes a table that names
the machine and its load. Exit status 0 (2 on bad arguments); the targets
are reported, not enforced: ``--check`` makes a missed target exit 1 and
names it on stderr. A real-time key's targets: at least 99.9 % on time, p99 at
most 0.5 ms, no sample lost, the ball never at the pole face; where the same
rounds' timer floor is below 99.9 % (a slow host), on time within 0.5 points
of the floor and never the pole face.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HELP = "benchmark the graph: rclpy floor, real time at 1 kHz, lockstep, simulator, recorder, N rigs"

#: benchmark -> its result key (None: the benchmark gives several, :data:`maglev_bench.realtime.RIGS`)
KEYS = {"floor": "floor", "realtime": None, "lockstep": "lockstep", "sim": "sim",
        "recorder": "recorder", "multirig": "multirig"}

#: each real-time key's targets on a host whose timer floor meets the first
REALTIME_TARGETS = {"on_time_fraction": (">=", 0.999), "latency_p99_ms": ("<=", 0.5),
                    "lost_samples": ("<=", 0), "touched_pole_face": ("==", False)}
#: below the first target, the graph's on-time fraction within this of the same rounds' floor
FLOOR_MARGIN = 0.005

TARGETS = {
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
    parser.add_argument("--rigs", default=None, metavar="A,B",
                        help="realtime: keys to measure (default: all five realtime_1khz*)")
    parser.add_argument("--max-rigs", type=int, default=None, help="multirig: largest N")
    parser.add_argument("--stress", type=int, nargs="?", const=-1, default=0, metavar="N",
                        help="realtime: N busy processes at normal priority beside the graph and "
                             "its floor (default with no N: one per core)")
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


def _judge(key: str, op: str, target, value) -> dict:
    if value is None:
        return {"key": key, "target": f"{op} {target}", "value": None, "met": False}
    met = value >= target if op == ">=" else value <= target if op == "<=" else value == target
    return {"key": key, "target": f"{op} {target}", "value": value, "met": bool(met)}


def check_targets(results: dict) -> list[dict]:
    """Every target of the benchmarks that ran (see the module docstring)."""
    from maglev_bench.realtime import RIGS

    out = []
    for key, (op, target) in TARGETS.items():
        value = _get(results, key)
        if value is not None or key.split(".")[0] in results:
            out.append(_judge(key, op, target, value))
    for rig in RIGS:
        res = results.get(rig)
        if res is None:
            continue
        floor = _get(res, "floor.on_time_fraction")
        if floor is not None and floor < REALTIME_TARGETS["on_time_fraction"][1]:
            # a slow host: no worse than the machine's own floor, and never the pole face
            out.append(_judge(f"{rig}.on_time_fraction", ">=", round(floor - FLOOR_MARGIN, 6),
                              res.get("on_time_fraction")))
            out.append(_judge(f"{rig}.touched_pole_face", "==", False, res.get("touched_pole_face")))
            continue
        for name, (op, target) in REALTIME_TARGETS.items():
            out.append(_judge(f"{rig}.{name}", op, target, res.get(name)))
    return out


def run(args: argparse.Namespace) -> int:
    names = args.names or list(KEYS)
    unknown = [n for n in names if n not in KEYS]
    if unknown:
        print(f"error: benchmark = {unknown[0]!r}: expected one of {', '.join(KEYS)}", file=sys.stderr)
        return 2
    if args.stress < -1:
        print(f"error: --stress = {args.stress}: expected >= 0 busy processes", file=sys.stderr)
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
    options = {"quick": args.quick, "progress": progress,
               "stress": (os.cpu_count() or 1) if args.stress == -1 else args.stress}
    if args.rounds is not None:
        options["rounds"] = args.rounds
    if args.duration is not None:
        options["duration"] = args.duration
    if args.variants:
        options["variants"] = args.variants.split(",")
    if args.max_rigs is not None:
        options["max_rigs"] = args.max_rigs
    if args.rigs:
        from maglev_bench.realtime import RIGS

        options["rigs"] = args.rigs.split(",")
        bad = [k for k in options["rigs"] if k not in RIGS]
        if bad:
            print(f"error: --rigs {bad[0]!r}: expected one of {', '.join(RIGS)}", file=sys.stderr)
            return 2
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
        if name != "realtime":
            opts.pop("stress", None)
            opts.pop("rigs", None)
        try:
            res = _module(name).run(opts)
            results.update(res if KEYS[name] is None else {KEYS[name]: res})
        except Exception as exc:  # noqa: BLE001 - one broken benchmark must not hide the others
            results[KEYS[name] or name] = {"error": f"{type(exc).__name__}: {exc}"}
    results["machine"]["load_average_end"] = list(os.getloadavg())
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
    if args.check:
        for t in missed:
            print(f"bench: target missed: {t['key']} = {t['value']}, expected {t['target']}",
                  file=sys.stderr)
    return 1 if (args.check and missed) else 0
