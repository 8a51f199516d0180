"""Markdown tables of ``./maglev bench`` results (``--markdown FILE``)."""

from __future__ import annotations

import time


def _f(value, digits: int = 3) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if abs(value) >= 100:
            return f"{value:.0f}"
        return f"{value:.{digits}g}"
    return str(value)


def _pct(value) -> str:
    return "n/a" if value is None else f"{100.0 * value:.2f} %"


def markdown(results: dict) -> str:
    m = results.get("machine", {})
    lines = [f"# ./maglev bench, {time.strftime('%Y-%m-%d %H:%M')}", "",
             f"Machine: {m.get('cpu', '?')}, {m.get('cores', '?')} cores, {m.get('memory_gb', '?')} GB, "
             f"Linux {m.get('kernel', '?')}, Python {m.get('python', '?')}, {m.get('rmw', '?')}; "
             f"load average at start {_f((m.get('load_average') or [None])[0])}, "
             f"at end {_f((m.get('load_average_end') or [None])[0])} "
             "(shared machine: other jobs ran alongside).", ""]
    lines += ["| figure | value | target |", "|---|---|---|"]
    fl = results.get("floor") or {}
    ls = results.get("lockstep") or {}
    sim = results.get("sim") or {}
    rec = results.get("recorder") or {}
    mr = results.get("multirig") or {}
    targets = {t["key"]: t for t in results.get("targets", [])}

    def row(label, key, value, fmt=_f):
        t = targets.get(key)
        tgt = "" if t is None else f"{t['target']} ({'met' if t['met'] else 'missed'})"
        lines.append(f"| {label} | {fmt(value)} | {tgt} |")

    if fl:
        row("floor: hop latency p50 (µs), RawSample/ActuatorCommand, 2 processes", "floor.hop_latency_us",
            fl.get("hop_latency_us"))
        row("floor: round trip p50 / p99 (µs)", "", f"{_f(fl.get('rtt_p50_us'))} / {_f(fl.get('rtt_p99_us'))}",
            str)
    from .realtime import RIGS

    for key in RIGS:
        rt = results.get(key) or {}
        if not rt:
            continue
        stress = f", {rt['stress_processes']} busy processes beside it" if rt.get("stress_processes") else ""
        tf = rt.get("floor") or {}
        row(f"{key} ({rt.get('config')}{stress}): commands on time; the same rounds' timer floor",
            f"{key}.on_time_fraction",
            f"{_pct(rt.get('on_time_fraction'))}; floor {_pct(tf.get('on_time_fraction'))}", str)
        row(f"{key}: latency p50 / p99 / max (ms)", f"{key}.latency_p99_ms",
            f"{_f(rt.get('latency_p50_ms'))} / {_f(rt.get('latency_p99_ms'))} / {_f(rt.get('latency_max_ms'))}",
            str)
        row(f"{key}: lost samples; ball at the pole face", f"{key}.lost_samples",
            f"{_f(rt.get('lost_samples'))}; {_f(rt.get('touched_pole_face'))}", str)
        row(f"{key}: tick's wake-up after its due time p50 / p99 / max (µs); its work p50 / p99", "",
            f"{_f(rt.get('wake_p50_us'))} / {_f(rt.get('wake_p99_us'))} / {_f(rt.get('wake_max_us'))}; "
            f"{_f(rt.get('work_p50_us'))} / {_f(rt.get('work_p99_us'))}", str)
        if tf.get("ok"):
            row(f"{key}: timer floor: {_f(tf.get('work_us'))} + {_f(tf.get('rest_us'))} µs of work per tick, "
                "wake-up p50 / p99 / max (µs), p99 slowdown", "",
                f"{_f(tf.get('wake_p50_us'))} / {_f(tf.get('wake_p99_us'))} / {_f(tf.get('wake_max_us'))}, "
                f"{_f(tf.get('slowdown_p99'))}x", str)
        if rt.get("console_frames_per_s") is not None:
            row(f"{key}: console frames per second to its watcher; newest sample's age on arrival "
                "(median, ms)", "", f"{_f(rt.get('console_frames_per_s'))}; "
                f"{_f(rt.get('console_sample_to_watcher_median_ms'))}", str)
        cpu = rt.get("cpu") or {}
        row(f"{key}: CPU per process (1.0 = one core)", "",
            ", ".join(f"{k} {_f(v)}" for k, v in cpu.items()) or "n/a", str)
        if rt.get("runs"):
            row(f"{key}: rounds, on time (graph / floor)", "",
                ", ".join(f"{_pct(r.get('on_time_fraction'))} / {_pct(r.get('floor_on_time_fraction'))}"
                          for r in rt["runs"]), str)
    if ls:
        row(f"lockstep ({ls.get('config')}): control steps per wall second", "lockstep.steps_per_second",
            ls.get("steps_per_second"))
    if sim:
        row("simulator real-time factor", "sim.real_time_factor", sim.get("real_time_factor"))
        row("python-control real-time factor", "", sim.get("python_control_real_time_factor"))
        row("simulator speed-up vs python-control", "sim.speedup_vs_python_control",
            sim.get("speedup_vs_python_control"))
    if rec:
        row("recorder: max rate with zero drops (Hz per topic, 4 topics)", "", rec.get("max_rate_zero_drops_hz"))
    if mr:
        row(f"rigs at 1 kHz side by side with ≥ {_pct(mr.get('threshold'))} on time", "",
            mr.get("max_rigs_on_time"))
    for name, key in (("floor", "floor"), *((k, k) for k in RIGS), ("lockstep", "lockstep"),
                      ("sim", "sim"), ("recorder", "recorder"), ("multirig", "multirig")):
        err = (results.get(key) or {}).get("error")
        if err:
            lines.append(f"| {name}: error | {err} | |")
    if fl.get("variants"):
        lines += ["", "## Floor variants (medians over the rounds)", "",
                  "| variant | hop p50 µs | rtt p50 µs | rtt p99 µs | rtt max µs | lost | late (paced) | CPU ping | CPU answer |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for name, v in fl["variants"].items():
            if not v.get("ok"):
                lines.append(f"| {name} | error: {v.get('error')} | | | | | | | |")
                continue
            cpu = ", ".join(f"{k} {_f(x)}" for k, x in (v.get("cpu_answer") or {}).items())
            lines.append(f"| {name} | {_f(v.get('hop_latency_us'))} | {_f(v.get('rtt_p50_us'))} | "
                         f"{_f(v.get('rtt_p99_us'))} | {_f(v.get('rtt_max_us'))} | {_f(v.get('lost'))} | "
                         f"{_f(v.get('late'))} | {_f(v.get('cpu_ping'))} | {cpu} |")
    if rec.get("runs"):
        lines += ["", "## Recorder", "", "| rate Hz/topic (requested) | achieved | written | dropped | all in bag |",
                  "|---|---|---|---|---|"]
        for r in rec["runs"]:
            lines.append(f"| {_f(r.get('rate_hz')) if r.get('rate_hz') else 'flat out'} | "
                         f"{_f(r.get('achieved_rate_hz'))} | {_f(r.get('written'))} | {_f(r.get('dropped'))} | "
                         f"{_f(r.get('all_in_bag'))} |")
    if mr.get("runs"):
        lines += ["", f"## N rigs ({mr.get('config')})", "", "| N | worst on time | levitated | CPU total |",
                  "|---|---|---|---|"]
        for r in mr["runs"]:
            lines.append(f"| {r.get('rigs')} | {_pct(r.get('worst_on_time_fraction'))} | "
                         f"{_f(r.get('levitated'))} | {_f(r.get('cpu_total'))} |")
    return "\n".join(lines) + "\n"
