"""``slack``, ``relay`` (their modules call :func:`run`): a sim parameter's A/B, paired, in one running real-time graph.

Interleaved rounds of separate graphs (``realtime``) compare configurations
tens of seconds apart; this machine's slow stretches last seconds to
minutes, and in four rounds of 30 s they decided which of two configurations
looked better (docs/performance.md, fifth pass). Here one graph (with the
latency probe reading the control path's topics as in ``realtime``)
levitates the whole time while a sim parameter that is settable while
running is switched every ``duration`` seconds (``ros2 param set``), in the
order A B B A ... (``rounds`` pairs), and each window's on-time fraction and
tick work (p50/p99: the histograms are reset after the first second of a
window, which is not counted) are read from the sim's own ``/diagnostics``.
Windows of the two settings are then neighbours seconds apart:
``paired_differences`` are the on-time fraction with the parameter on minus
off, pair by pair.

``slack``: ``publish_in_slack`` on the shipped ``all_events_fifo`` (the
observers' copies in the period's slack, or in the tick). ``relay``:
``publish_by_relay`` on ``all_events_fifo_relay`` (the copies written by the
relay process, or in the tick).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from maglev_model.validation import check_int, check_range

from .common import median, unique_ns
from .graphrun import GraphRun, levitate
from .probe import Probe
from .realtime import CONFIGS, _sim_counters, probe_priority, start_latency_probe


@dataclass(frozen=True)
class Switch:
    """One paired A/B: the parameter, the default configuration, the JSON keys, the nodes."""
    parameter: str
    config: str
    on: str            # key of the windows with the parameter on
    off: str
    what: str          # for the error: where the parameter acts
    nodes: tuple = ("sim",)    # the nodes that have the parameter (set together)
    values: tuple = (True, False)   # the parameter's value in the "on" and the "off" windows


SWITCHES = {
    "slack": Switch("publish_in_slack", "all_events_fifo", "in_slack", "in_tick",
                    "a composition 'all' (the sim's slack carries the observers' copies only there)"),
    "relay": Switch("publish_by_relay", "all_events_fifo_relay", "by_relay", "in_tick",
                    "a composition 'all' with a relay"),
    "fastlane": Switch("fast_lane", "all_events_fifo", "fast_lane", "messages",
                       "a composition 'all' (the chain by calls only there)"),
    "compiled": Switch("compiled", "all_events_fifo", "compiled", "numpy",
                       "a composition 'all' (the bench's shipped real-time graph)",
                       nodes=("estimator", "controller")),
}
SETTLE_S = 1.0
#: a window's figures from the sim's histograms (since the reset: the window's own)
WINDOW_KEYS = ("work_p50_us", "work_p99_us", "latency_p50_us", "latency_p99_us")


def _fresh_counters(probe, timeout: float = 5.0, after_seq: int = -1) -> dict | None:
    """The sim's counters from a /diagnostics message that arrives after this call and was
    made after sample ``after_seq`` (a status made before a reset of the histograms can
    arrive after the reset's answer: another channel)."""
    n0 = len(probe.diag_series("simulator"))

    def fresh() -> bool:
        if len(probe.diag_series("simulator")) <= n0:
            return False
        c = _sim_counters(probe)
        return c is not None and c["seq"] > after_seq

    probe.wait_for(fresh, timeout)
    return _sim_counters(probe)


def run(options: dict | None = None, which: str = "slack") -> dict:
    """``which``: a key of :data:`SWITCHES`. ``options``: ``configs`` (the last is used;
    default the switch's), ``rounds`` (A-B pairs, default 4), ``duration`` (s per window,
    default 6)."""
    from maglev_bringup.graph import on_time_fraction, statistics_reset_seq

    if which not in SWITCHES:
        raise ValueError(f"which = {which!r}: expected one of {', '.join(SWITCHES)}")
    sw = SWITCHES[which]
    options = dict(options or {})
    name = (options.get("configs") or [sw.config])[-1]
    if name not in CONFIGS:
        raise ValueError(f"config = {name!r}: expected one of {', '.join(CONFIGS)}")
    cfg = CONFIGS[name]
    if cfg.compose != "all" or (which == "relay" and not cfg.relay):
        raise ValueError(f"config = {name!r}: expected {sw.what}")
    pairs = check_int("rounds", options.get("rounds", 4), 1)
    window = check_range("duration", options.get("duration", 6.0), SETTLE_S, None, "s", low_inclusive=False)
    progress = options.get("progress") or (lambda _m: None)
    ns = unique_ns(which)
    out: dict = {"config": cfg.label(), "parameter": sw.parameter, "window_s": window, "pairs": pairs}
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
        windows: dict[bool, list[dict]] = {True: [], False: []}
        order = []
        for k in range(pairs):
            for value in ((False, True) if k % 2 == 0 else (True, False)):   # A B B A ...
                setting = sw.values[0 if value else 1]
                for node in sw.nodes:
                    res = probe.set_parameter(node, sw.parameter, setting)
                    if res is None or not res[0]:
                        out["error"] = f"setting {node} {sw.parameter} = {setting} failed: {res}"
                        return out
                progress(f"{which}: pair {k + 1}/{pairs}, {sw.parameter} = {setting}")
                time.sleep(SETTLE_S)
                reset_seq = statistics_reset_seq(probe.trigger("sim_reset_statistics"))
                reset = reset_seq is not None
                c0 = _fresh_counters(probe, after_seq=reset_seq if reset else -1)
                time.sleep(window - SETTLE_S)
                c1 = _fresh_counters(probe)
                if c0 is None or c1 is None:
                    out["error"] = "no /diagnostics from the sim"
                    return out
                w = {"on_time_fraction": on_time_fraction(c0, c1)}
                if reset:      # (the work histogram since the reset: this window's)
                    w.update({k: c1[k] for k in WINDOW_KEYS if k in c1})
                windows[value].append(w)
                order.append((value, w["on_time_fraction"]))
        diffs = []
        for k in range(pairs):
            a, b = order[2 * k], order[2 * k + 1]
            on, off = (a[1], b[1]) if a[0] else (b[1], a[1])
            diffs.append(on - off)
        for value, key in ((True, sw.on), (False, sw.off)):
            ws = windows[value]
            out[key] = {"on_time_fraction": median([w["on_time_fraction"] for w in ws]),
                        "windows": [w["on_time_fraction"] for w in ws]}
            for k in WINDOW_KEYS:
                if all(k in w for w in ws):
                    out[key][k] = median([w[k] for w in ws])
                    out[key][k + "_windows"] = [w[k] for w in ws]
        out.update({
            "paired_differences": diffs,
            "median_difference": median(diffs),
            f"pairs_in_favour_of_{which}": sum(d > 0 for d in diffs),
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
