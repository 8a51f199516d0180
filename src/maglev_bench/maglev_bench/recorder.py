"""(e) Recorder throughput with zero drops.

The installed ``recorder`` (its ``config/recorder.yaml``) records the four
control topics (``raw_sample``, ``ground_truth``, ``state_estimate``,
``actuator_command``) in a namespace of its own, fed by ``pingpong flood``
at rising rates (each topic at the rate; 1 kHz is the graph's own load).
For each rate: messages published, the recorder's final counters (received,
written, dropped, middleware gaps; printed at its shutdown) and the
messages in the bag. ``max_rate_zero_drops_hz`` is the highest rate at which
every message was written; ``messages_per_second`` that rate times four.
"""

from __future__ import annotations

import re
import shutil
import tempfile
import time
from pathlib import Path

from .common import Proc, dds_env, finite, last_json_line, load_average, python_module, unique_ns

RATES = (1000.0, 2000.0, 4000.0, 0.0)   # Hz per topic; 0 = as fast as the publisher goes
_COUNTERS = re.compile(r"recorder: (\d+) received, (\d+) written, (\d+) dropped, (\d+) "
                       r"(?:middleware gaps|lost upstream)")


def _recorder_argv(root: Path, out: Path, name: str, ns: str) -> list[str]:
    from maglev_bringup.graph import find_executable

    exe = find_executable("maglev_analysis", "recorder", root)
    argv = [str(exe), "--ros-args", "-r", f"__ns:=/{ns}"]
    cfg = root / "config" / "recorder.yaml"
    if cfg.is_file():
        argv += ["--params-file", str(cfg)]
    return argv + ["-p", f"output_dir:={out}", "-p", f"bag_name:={name}"]


def measure(rate: float, count: int, workdir: Path) -> dict:
    from maglev_bringup.graph import repo_root

    ns = unique_ns("rec")
    env = dds_env()
    out: dict = {"rate_hz": rate, "count_per_topic": count}
    rec = Proc(_recorder_argv(repo_root(), workdir, ns, ns), env)
    try:
        if not rec.wait_for_line("recording", 30.0):
            out["error"] = "recorder did not start: " + rec.output()[-400:]
            return out
        flood = Proc(python_module("maglev_bench.pingpong", "flood", "--ns", ns, "--count", str(count),
                                   "--rate", str(rate), "--timeout", "60"), env)
        code = flood.wait(count / max(rate, 500.0) + 90.0)
        if code is None:
            flood.stop()
        res = last_json_line(flood.output()) or {}
        out.update({k: res.get(k) for k in ("sent_per_topic", "achieved_rate_hz", "wall_s")})
        time.sleep(1.0)
    finally:
        rec.stop(timeouts=(30.0, 5.0, 5.0))
    m = _COUNTERS.search(rec.output())
    if m:
        out.update(received=int(m[1]), written=int(m[2]), dropped=int(m[3]), middleware_gaps=int(m[4]))
    try:
        from maglev_analysis import bagio

        counts = bagio.topic_counts(workdir / ns)
        out["in_bag"] = {t: c for t, c in counts.items() if not t.startswith("/rosout")}
        sent = out.get("sent_per_topic") or 0
        ctl = [c for t, c in counts.items() if t.rsplit("/", 1)[-1] in
               ("raw_sample", "ground_truth", "state_estimate", "actuator_command")]
        out["all_in_bag"] = bool(sent) and len(ctl) == 4 and all(c == sent for c in ctl)
    except Exception as exc:  # noqa: BLE001
        out["bag_error"] = f"{type(exc).__name__}: {exc}"
    out["zero_drops"] = bool(out.get("all_in_bag") and out.get("dropped") == 0)
    return out


def run(options: dict | None = None) -> dict:
    options = dict(options or {})
    rates = options.get("rates") or (RATES[:2] if options.get("quick") else RATES)
    seconds = float(options.get("duration", 5.0))
    progress = options.get("progress") or (lambda _m: None)
    workdir = Path(tempfile.mkdtemp(prefix="maglev-bench-rec-"))
    results = []
    try:
        for rate in rates:
            progress(f"recorder: {rate:g} Hz per topic" if rate else "recorder: flat out")
            count = int((rate or 4000.0) * seconds)
            results.append(measure(rate, count, workdir))
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    ok = [r for r in results if r.get("zero_drops")]
    best = max(ok, key=lambda r: r.get("achieved_rate_hz") or 0.0) if ok else None
    return finite({
        "topics": 4,
        "max_rate_zero_drops_hz": best.get("achieved_rate_hz") if best else None,
        "messages_per_second": 4 * best["achieved_rate_hz"] if best and best.get("achieved_rate_hz") else None,
        "zero_drops_at_1khz": any(r.get("zero_drops") and r["rate_hz"] == 1000.0 for r in results),
        "load_average": load_average(),
        "runs": results,
    })
