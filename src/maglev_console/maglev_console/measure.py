"""``console --measure`` (``./maglev console --measure``): the console's latencies, and the
rig's deadline figures with the console connected.

Starts a real-time simulated rig (as ``sim_rig --mode realtime``: everything in one
process, the EventsExecutor, SCHED_FIFO 50 when permitted) and the ``console`` process
on it, opens the page in headless Chromium and clicks, ``cycles`` times, lift-off,
emergency stop and reset: mode changes the controller makes at once, whatever a loaded
machine does to the ball. It prints:

- click -> mode shown: from the click on a button to the page showing the mode it
  caused (LIFTOFF, LANDING), on the page's own clock (``performance.now()``);
- sample -> plotted: from a sample's stamp (the sim's wall clock in real time) to the
  redraw that put it on the page (``Date.now()``; server and browser on this machine);
- over the same window, from the sim's ``/diagnostics`` after ``sim/reset_statistics``:
  the fraction of commands on time and the tick -> command latency p50/p99/max, the
  figures of ``./maglev bench realtime`` (``realtime_1khz``), with the console and the
  browser connected.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import sys
import time
from pathlib import Path

__all__ = ["measure", "main"]

#: s, waits for the page and the rig (a loaded machine starts a real-time graph slowly)
WAIT = 300.0


def _fresh_counters(rig, timeout: float = 5.0):
    """The sim's counters from a ``/diagnostics`` report that arrives after this call."""
    first = rig.sim_counters()
    rig.wait_for(lambda: rig.sim_counters() not in (None, first), timeout)
    return rig.sim_counters()


def _click_latencies(stats: dict) -> list[float]:
    """ms from each click to the first mode shown after it that differs from the mode then shown."""
    shown = stats["modeShown"]
    out = []
    for click in stats["clicks"]:
        before = [m for m in shown if m["t"] <= click["t"]]
        mode = before[-1]["mode"] if before else None
        after = [m for m in shown if m["t"] > click["t"] and m["mode"] != mode]
        if after and click["action"] in ("liftoff", "land", "estop", "reset"):
            out.append(after[0]["t"] - click["t"])
    return out


def measure(cycles: int = 8, screenshot: Path | None = None, log_dir: Path | None = None) -> dict:
    """Run the measurement (module docstring); returns its figures (ms, fractions)."""
    from maglev_bringup.graph import (Graph, NodeSpec, RigClient, on_time_fraction, realtime_allowed,
                                      sim_graph)
    from selenium.webdriver.support.ui import WebDriverWait

    from .browser import headless_chromium

    ns = f"console_measure_{os.getpid()}"
    specs = sim_graph("realtime", "sim", compose="all", executor="events",
                      rt_priority=50 if realtime_allowed() else 0)
    specs.append(NodeSpec("console", "maglev_console", "console", args=["--ns", ns, "--port", "0"],
                          ros=False))
    log_dir = Path(log_dir) if log_dir else Path("log", "console_measure", f"{ns}-{time.strftime('%Y%m%d-%H%M%S')}")
    graph = Graph(specs, namespace=ns, log_dir=log_dir)
    rig = driver = None
    out: dict = {"namespace": ns, "load_average_start": os.getloadavg()[0]}
    try:
        graph.start()
        console = next(c for c in graph.children if c.name == "console")
        deadline = time.monotonic() + WAIT
        while not re.search(r"at (http://\S+)", console.output()) and time.monotonic() < deadline:
            if console.returncode is not None:
                raise RuntimeError(graph.describe_exit(console))
            time.sleep(0.1)
        url = re.search(r"at (http://\S+)", console.output()).group(1)
        rig = RigClient(ns, use_sim_time=False, estimates=False, name="console_measure")
        driver = headless_chromium()
        wait = WebDriverWait(driver, WAIT, poll_frequency=0.02)
        mode = lambda: driver.find_element("id", "mode").text  # noqa: E731
        driver.get(url)
        wait.until(lambda d: mode() == "IDLE")
        if rig.wait_for_services(["reset_statistics"], WAIT):
            raise RuntimeError("sim/reset_statistics not available")
        rig.call("reset_statistics", rig.types["Trigger"].Request())
        c0 = _fresh_counters(rig)
        driver.execute_script("const s = window.maglevConsole.stats; s.plotLatency.length = 0; s.frames = 0;")
        t0 = time.monotonic()
        for _ in range(cycles):
            # mode changes the controller makes at once, whatever the load does to the
            # physics: IDLE -> LIFTOFF, -> ESTOP, and back to IDLE by reset
            for button, shown in (("liftoff", ("LIFTOFF", "LEVITATE")), ("estop", ("ESTOP",)),
                                  ("reset", ("IDLE",))):
                wait.until(lambda d: d.find_element("id", "btn-" + button).is_enabled(),
                           message=f"{button} not enabled (mode {mode()})")
                driver.find_element("id", "btn-" + button).click()
                wait.until(lambda d: mode() in shown, message=f"{button}: mode {mode()}")
                time.sleep(0.7)  # reset needs 0.5 s of coil off
        c1 = _fresh_counters(rig)
        out["window_s"] = time.monotonic() - t0
        stats = driver.execute_script("return window.maglevConsole.stats;")
        clicks = _click_latencies(stats)
        plot = [1e3 * v for v in stats["plotLatency"]]
        out["clicks"] = len(clicks)
        out["click_to_mode_ms"] = {"median": statistics.median(clicks), "max": max(clicks)}
        out["redraws"] = len(plot)
        out["frame_rate_hz"] = stats["frames"] / out["window_s"]
        out["redraw_rate_hz"] = len(plot) / out["window_s"]
        q = statistics.quantiles(plot, n=10)
        out["sample_to_plot_ms"] = {"median": statistics.median(plot), "p90": q[-1], "max": max(plot)}
        if c0 and c1:
            out["on_time_fraction"] = on_time_fraction(c0, c1)
            out["ticks"] = c1["seq"] - c0["seq"]
            out["late_commands"] = c1["late_commands"] - c0["late_commands"]
            out["overruns"] = c1["overruns"] - c0["overruns"]
            for key in ("p50", "p99", "max"):
                if f"latency_{key}_us" in c1:
                    out[f"latency_{key}_ms"] = c1[f"latency_{key}_us"] * 1e-3
        out["load_average_end"] = os.getloadavg()[0]
        if screenshot is not None:
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            driver.save_screenshot(str(screenshot))
            out["screenshot"] = str(screenshot)
        return out
    finally:
        if driver is not None:
            driver.quit()
        if rig is not None:
            rig.close()
        graph.stop()


def main(cycles: int = 8) -> int:
    """Print the figures (and one JSON line); 1 when the run failed."""
    try:
        r = measure(cycles, screenshot=Path("outputs", "console", "console-measure.png"))
    except Exception as exc:  # noqa: BLE001 - a failed run is reported, exit 1
        print(f"console --measure: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    c, p = r["click_to_mode_ms"], r["sample_to_plot_ms"]
    print(f"console, real-time sim rig, headless Chromium, {r['window_s']:.1f} s window "
          f"(load average {r['load_average_start']:.1f} -> {r['load_average_end']:.1f}):")
    print(f"  click -> mode shown   median {c['median']:.0f} ms, max {c['max']:.0f} ms over {r['clicks']} "
          f"clicks (target < 200 ms); {r['frame_rate_hz']:.1f} frames/s received")
    print(f"  sample -> plotted     median {p['median']:.0f} ms, p90 {p['p90']:.0f} ms, max {p['max']:.0f} ms "
          f"(target median < 250 ms); {r['redraw_rate_hz']:.1f} redraws/s")
    if "on_time_fraction" in r:
        print(f"  rig, console connected: {100 * r['on_time_fraction']:.2f} % on time over {r['ticks']} ticks "
              f"(target >= 99.9 %), tick -> command p50 {r.get('latency_p50_ms', float('nan')):.3f} ms, "
              f"p99 {r.get('latency_p99_ms', float('nan')):.3f} ms (target <= 0.5 ms), "
              f"max {r.get('latency_max_ms', float('nan')):.2f} ms, {r['late_commands']} late, "
              f"{r['overruns']} overruns")
    if "screenshot" in r:
        print(f"  screenshot: {r['screenshot']}")
    print(json.dumps(r))
    return 0
