"""``./maglev simulate``: run scenarios in the offline closed loop or through the real nodes.

Offline (default): thin command around :mod:`maglev_bringup.offline`: rig ->
observer -> controller (+ conveyor, mode machine) -> rig with the one-sample
delay, driven by ``config/scenarios/<NAME>.yaml``. ``--graph``: the same
scenario through the lockstep graph (``sim``, ``estimator``, ``controller`` as
processes, :mod:`maglev_bringup.graph_scenarios`), metrics from the recorded
``ground_truth`` with the same functions. ``--compare``: both, side by side.

Prints the metrics (``--json``: one JSON object with ``metrics``,
``scenario``, ``through`` (offline/graph), ``steps``, ``wall_time_s``,
``steps_per_second``, ``moves``, ``requests``, ``events``; ``--histories``
adds the time histories, offline only). The metrics include
``creep_speed_m_s`` (:func:`maglev_bringup.graph_scenarios.creep_speed`).
Several scenarios (``--scenario`` repeated or a comma list, ``--set``,
``--all`` = the conveyance figures 5.9-5.18) print one table (residual swing,
creep speed, final position error; ``--json``: ``{"results": [...], "table":
[...]}``). ``--list`` names the scenarios. An unknown scenario name exits
with status 2 and lists the valid ones; a failed graph run exits 3 (after the
other scenarios ran). ``--plant FILE`` / ``--perturb NAME=FACTOR`` give the
simulated rig its own plant (:mod:`maglev_bringup.truth_plant`; the designs keep
theirs); the result then has ``truth_plant`` (its differences from the design plant).

Checks: a scenario's ``expect:`` block (the product's prediction for that
configuration, its tolerance, the thesis value and why they differ) is
checked against the run and printed (``checks`` in the JSON: the fields of
``./maglev fidelity``'s rows, :func:`maglev_analysis.fidelity.expect_checks`).
A failed check does not change the exit status (the run completed;
``./maglev fidelity`` is the gate, exit 1); a malformed block exits 2 before
anything runs.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time

HELP = ("run scenarios offline (rig + observer + controller, no ROS) or through the real nodes "
        "(--graph, --compare) and print their metrics")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", "-s", metavar="NAME", action="append", default=[],
                        help="scenario name (see --list); repeatable, or a comma list")
    parser.add_argument("--set", action="append", default=[], metavar="SET",
                        help="a figure set of scenarios: moves (Figs 5.9-5.11), mismatch (5.12-5.16), "
                             "disturbance (5.17-5.18, the four controllers); repeatable")
    parser.add_argument("--all", action="store_true",
                        help="every scenario of the figure sets (Figs 5.9-5.18)")
    parser.add_argument("--graph", action="store_true",
                        help="run through the real nodes (lockstep sim, estimator, controller processes)")
    parser.add_argument("--compare", action="store_true",
                        help="run offline and through the graph, print both side by side")
    parser.add_argument("--timeout", type=float, default=600.0, metavar="S",
                        help="graph: wall-clock budget of one scenario (s, default 600)")
    parser.add_argument("--log-dir", default=None, metavar="DIR",
                        help="graph: node logs, one subdirectory per scenario (default log/simulate/...)")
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
    from maglev_bringup import truth_plant

    truth_plant.add_arguments(parser)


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


def _offline(name: str, args, sim: dict, ctl: dict, est: dict, progress, truth=None) -> dict:
    """One offline run as the JSON dict (with ``through`` and the creep metric); ``truth``: the
    :class:`maglev_bringup.truth_plant.TruthPlant` of ``--plant``/``--perturb`` (None: the rig
    runs the design plant)."""
    from maglev_bringup import graph_scenarios as GS
    from maglev_bringup import offline

    sc = offline.load_scenario(name)
    plants = {} if truth is None else {"params": truth.design, "truth": truth.truth}
    result = offline.run(sc, duration=args.duration, seed=args.seed, sim=sim, controller=ctl,
                         estimator=est, record_every=args.record_every, progress=progress, **plants)
    travel = GS.travel_limits({**dict(sc.sim), **sim})
    result.metrics = GS.add_creep(result.metrics, result.t, result.truth, result.moves, travel)
    out = result.as_dict(histories=args.histories)
    out["through"] = "offline"
    return _with_truth(out, truth)


def _with_truth(out: dict, truth) -> dict:
    """``out`` with the ``truth_plant`` block (file, factors, differences) when the rig's plant
    was given apart from the design plant."""
    if truth is not None:
        out["truth_plant"] = truth.as_dict()
    return out


def _graph(name: str, args, sim: dict, ctl: dict, est: dict, truth=None) -> dict:
    """One graph run as the JSON dict (``through: graph``)."""
    from pathlib import Path

    from maglev_bringup import graph_scenarios as GS

    say = None if args.quiet else (lambda text: print(f"simulate: {text}", file=sys.stderr, flush=True))
    log_dir = None
    if args.log_dir:
        log_dir = Path(args.log_dir) / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    res = GS.run(name, duration=args.duration, seed=args.seed, sim=sim, controller=ctl, estimator=est,
                 timeout=args.timeout, log_dir=log_dir, progress=say, truth_plant=truth)
    return _with_truth(res.as_dict(), truth)


def scenario_checks(name: str, result: dict, ctl: dict) -> list[dict]:
    """The ``checks`` of a run: its scenario's ``expect:`` block against ``result`` (JSON rows)."""
    from maglev_analysis.fidelity import expect_checks, parse_expect
    from maglev_sim.scenarios import load_scenario

    sc = load_scenario(name)
    law = str(ctl.get("levitation_law", dict(sc.controller).get("levitation_law", "")))
    return [r.as_dict() for r in expect_checks(parse_expect(sc.expect, name), result, law, sc.source)]


def check_expect_blocks(names: list[str]) -> None:
    """Validate every chosen scenario's ``expect:`` block (ParameterError naming the key)."""
    from maglev_analysis.fidelity import parse_expect
    from maglev_sim.scenarios import load_scenario

    for name in names:
        parse_expect(load_scenario(name).expect, name)


def _print_checks(checks: list[dict]) -> None:
    if not checks:
        return
    print(f"  checks (expect:): {sum(c['passed'] for c in checks)} of {len(checks)} passed")
    for c in checks:
        dev = c["deviation_from_thesis"]["relative"]
        print(f"    {'ok  ' if c['passed'] else 'FAIL'} {c['quantity']:40s} predicted {_fmt(c['predicted'])}, "
              f"measured {_fmt(c['measured'])} (tol {_fmt(c['tolerance']['value'])} {c['unit']})"
              + (f", thesis {_fmt(c['thesis']['value'])} ({dev:+.0%})" if dev is not None else ""))


def table_row(result: dict) -> dict:
    """One row of the comparison table from a result dict."""
    m = result.get("metrics", {})
    rs = m.get("residual_swing_m") or {}
    return {"scenario": result.get("scenario"), "through": result.get("through"),
            "residual_swing_y_m": rs.get("y"), "residual_swing_z_m": rs.get("z"),
            "creep_speed_m_s": m.get("creep_speed_m_s"),
            "final_position_error_m": m.get("final_position_error_m"),
            "max_abs_y_m": m.get("max_abs_y_m"), "touched_pole_face": m.get("touched_pole_face"),
            "slider_at_travel_stop": m.get("slider_at_travel_stop"),
            "wall_time_s": result.get("wall_time_s")}


def _num(v, scale: float, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v * scale:.{digits}f}"


def print_table(rows: list[dict]) -> None:
    """The table: residual swing y (mm), creep speed (mm/s), final error (mm) per scenario;
    with both paths each cell is ``graph / offline``. ``(stop)``: the slider reached a
    travel stop in the window (its samples there are left out of the creep)."""
    by: dict[str, dict[str, dict]] = {}
    for r in rows:
        by.setdefault(r["scenario"], {})[r["through"]] = r
    paths = [p for p in ("graph", "offline") if any(p in d for d in by.values())]
    cols = (("residual swing y [mm]", "residual_swing_y_m"), ("creep [mm/s]", "creep_speed_m_s"),
            ("final error [mm]", "final_position_error_m"))
    table = [["scenario"] + [f"{label} ({' / '.join(paths)})" for label, _ in cols]]
    for name, d in by.items():
        line = [name]
        for _, key in cols:
            cell = " / ".join(_num(d[p].get(key), 1e3) if p in d else "-" for p in paths)
            if key == "creep_speed_m_s" and any(d[p].get("slider_at_travel_stop") for p in paths if p in d):
                cell += " (stop)"
            line.append(cell)
        table.append(line)
    widths = [max(len(row[k]) for row in table) for k in range(len(table[0]))]
    for row in table:
        print("  ".join([row[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(row[1:], widths[1:])]))


def _print_one(result: dict) -> None:
    print(f"scenario {result['scenario']} ({result.get('through', 'offline')}): {result['steps']} steps "
          f"in {result['wall_time_s']:.2f} s ({result['steps_per_second']:.0f} steps/s)")
    for key, value in result["metrics"].items():
        if key == "ring_down":
            for r in value:
                print(f"  {'ring_down @ ' + _fmt(r['t']) + ' s':28s} y {_fmt(r.get('y'))} s, "
                      f"z {_fmt(r.get('z'))} s")
            continue
        print(f"  {key:28s} {_fmt(value)}")
    for mv in result["moves"]:
        print(f"  move at {mv['t']:.3f} s: {'accepted' if mv['accepted'] else 'refused: ' + mv['reason']}")
    _print_checks(result.get("checks", []))


def _truth_plant(args):
    """The simulated rig's plant of ``--plant``/``--perturb`` (None: the design plant);
    ``ParameterError`` naming a bad one."""
    from maglev_bringup import truth_plant

    return truth_plant.from_arguments(args)


class _Terminated(Exception):
    pass


def _on_term(signum, _frame):
    raise _Terminated(signal.Signals(signum).name)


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
    from maglev_bringup import graph_scenarios as GS

    try:
        chosen = GS.scenario_names(args.scenario, args.set, args.all, known=names)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not chosen:
        print(f"error: no --scenario given: expected one of {', '.join(names)}", file=sys.stderr)
        return 2
    from maglev_model.validation import ParameterError

    paths = (["graph", "offline"] if args.compare else ["graph"] if args.graph else ["offline"])
    try:
        sim = _overrides(args.sim, "sim")
        ctl = _overrides(args.controller, "controller")
        est = _overrides(args.estimator, "estimator")
        truth = _truth_plant(args)
        if args.record_every < 1:
            raise ValueError(f"record_every = {args.record_every}: expected >= 1")
        if args.histories and "graph" in paths:
            raise ValueError("--histories: expected without --graph/--compare (offline histories only)")
        if not (args.timeout > 0 and math.isfinite(args.timeout)):
            raise ValueError(f"timeout = {args.timeout!r}: expected a finite value > 0 (s)")
        check_expect_blocks(chosen)
        if "graph" in paths:  # check every scenario and override before the first graph starts
            for name in chosen:
                GS.prepare(name, duration=args.duration, seed=args.seed, sim=sim, controller=ctl,
                           estimator=est)
    except (ParameterError, ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    results: list[dict] = []
    failed: list[str] = []
    old_term = signal.signal(signal.SIGTERM, _on_term) if "graph" in paths else None
    try:
        for name in chosen:
            for path in paths:
                progress = None
                if path == "offline" and not args.quiet:
                    def progress(t: float, _n=name) -> None:
                        print(f"\rsimulate {_n}: t = {t:6.1f} s", end="", file=sys.stderr, flush=True)
                try:
                    if path == "offline":
                        out = _offline(name, args, sim, ctl, est, progress, truth)
                        if progress is not None:
                            print("", file=sys.stderr)
                    else:
                        out = _graph(name, args, sim, ctl, est, truth)
                except (ParameterError, ValueError, TypeError) as exc:
                    print(f"error: {exc}", file=sys.stderr)
                    return 2
                except GS.GraphScenarioError as exc:
                    print(f"simulate: {name} through the graph failed: {exc}", file=sys.stderr)
                    failed.append(name)
                    continue
                out["checks"] = scenario_checks(name, out, ctl)
                results.append(out)
                if len(chosen) > 1 or len(paths) > 1:
                    r = table_row(out)
                    if not args.quiet:
                        print(f"simulate: {name} ({path}): residual swing y "
                              f"{_num(r['residual_swing_y_m'], 1e3)} mm, creep "
                              f"{_num(r['creep_speed_m_s'], 1e3)} mm/s, final error "
                              f"{_num(r['final_position_error_m'], 1e3)} mm "
                              f"({out['wall_time_s']:.1f} s)", file=sys.stderr, flush=True)
    except _Terminated as exc:
        print(f"simulate: stopped by {exc}", file=sys.stderr)
        return 130
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    single = len(chosen) == 1 and len(paths) == 1
    if args.json:
        if single and results:
            print(json.dumps(results[0], allow_nan=False))
        else:
            print(json.dumps({"results": results, "table": [table_row(r) for r in results],
                              "failed": failed}, allow_nan=False))
    elif single and results:
        _print_one(results[0])
    elif results:
        print_table([table_row(r) for r in results])
    return 3 if failed else 0
