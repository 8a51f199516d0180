"""``slack``: the sim's ``publish_in_slack`` A/B, paired, in one running real-time graph.

Interleaved rounds of separate graphs (``realtime``) compare configurations
tens of seconds apart; this machine's slow stretches last seconds to
minutes, and in four rounds of 30 s they decided which of two configurations
looked better (docs/performance.md, fifth pass). Here one graph (the shipped
``all_events_fifo`` unless ``configs`` names another, with the latency probe
reading the control path's topics as in ``realtime``) levitates the whole
time while the sim's ``publish_in_slack`` is switched every ``duration``
seconds (``ros2 param set``: the parameter is settable while running), in
the order A B B A ... (``rounds`` pairs), and each window's on-time fraction
is read from the sim's own counters (``/diagnostics``; the first second after
a switch is not counted). Windows of the two settings are then neighbours
seconds apart: ``paired_differences`` are the on-time fraction with the
observers' copies in the slack minus the one in the tick, pair by pair.
"""

from __future__ import annotations

import time

from maglev_model.validation import check_int, check_range

from .common import median, unique_ns
from .graphrun import GraphRun, levitate
from .probe import Probe
from .realtime import CONFIGS, _sim_counters, probe_priority, start_latency_probe

PARAMETER = "publish_in_slack"
SETTLE_S = 1.0


def _fresh_counters(probe, timeout: float = 5.0) -> dict | None:
    """The sim's counters from a /diagnostics message that arrives after this call."""
    n0 = len(probe.diag_series("simulator"))
    probe.wait_for(lambda: len(probe.diag_series("simulator")) > n0, timeout)
    return _sim_counters(probe)


def run(options: dict | None = None) -> dict:
    """``options``: ``configs`` (the last is used; default the shipped ``all_events_fifo``),
    ``rounds`` (A-B pairs, default 4), ``duration`` (s per window, default 6)."""
    from maglev_bringup.graph import on_time_fraction

    options = dict(options or {})
    name = (options.get("configs") or ["all_events_fifo"])[-1]
    if name not in CONFIGS:
        raise ValueError(f"config = {name!r}: expected one of {', '.join(CONFIGS)}")
    cfg = CONFIGS[name]
    if cfg.compose != "all":
        raise ValueError(f"config = {name!r}: expected a composition 'all' (the sim's slack "
                         "carries the observers' copies only there)")
    pairs = check_int("rounds", options.get("rounds", 4), 1)
    window = check_range("duration", options.get("duration", 6.0), SETTLE_S, None, "s", low_inclusive=False)
    progress = options.get("progress") or (lambda _m: None)
    ns = unique_ns("slack")
    out: dict = {"config": cfg.label(), "parameter": PARAMETER, "window_s": window, "pairs": pairs}
    run_ = GraphRun(cfg, ns)
    probe = lat = None
    try:
        run_.start()
        probe = Probe(ns, use_sim_time=False, commands=False, status=True, diagnostics=True,
                      rt_priority=probe_priority(cfg.rt_priority))
        err = levitate(probe, timeout=30.0)
        if err:
            out["error"] = err
            return out
        run_.promote()
        lat = start_latency_probe(ns, cfg)
        time.sleep(1.0)   # discovery
        windows: dict[bool, list[float]] = {True: [], False: []}
        order = []
        for k in range(pairs):
            for value in ((False, True) if k % 2 == 0 else (True, False)):   # A B B A ...
                res = probe.set_sim_parameter(PARAMETER, value)
                if res is None or not res[0]:
                    out["error"] = f"setting {PARAMETER} = {value} failed: {res}"
                    return out
                progress(f"slack: pair {k + 1}/{pairs}, {PARAMETER} = {str(value).lower()}")
                time.sleep(SETTLE_S)
                c0 = _fresh_counters(probe)
                time.sleep(window - SETTLE_S)
                c1 = _fresh_counters(probe)
                if c0 is None or c1 is None:
                    out["error"] = "no /diagnostics from the sim"
                    return out
                f = on_time_fraction(c0, c1)
                windows[value].append(f)
                order.append((value, f))
        diffs = []
        for k in range(pairs):
            a, b = order[2 * k], order[2 * k + 1]
            on, off = (a[1], b[1]) if a[0] else (b[1], a[1])
            diffs.append(on - off)
        out.update({
            "in_slack": {"on_time_fraction": median(windows[True]), "windows": windows[True]},
            "in_tick": {"on_time_fraction": median(windows[False]), "windows": windows[False]},
            "paired_differences": diffs,
            "median_difference": median(diffs),
            "pairs_in_favour_of_slack": sum(d > 0 for d in diffs),
            "dead": run_.dead(),
            "ok": True,
        })
        return out
    except Exception as exc:  # noqa: BLE001 - report, do not abort the whole bench
        out["error"] = f"{type(exc).__name__}: {exc}"
        return out
    finally:
        if lat is not None:
            lat.stop()
        if probe is not None:
            probe.close()
        out["exit_codes"] = run_.stop()
