"""``console --measure`` (``./maglev console --measure``): the console's latencies, each hop
of them, and the rig's deadline figures with the console connected.

Starts a real-time simulated rig (as ``sim_rig --mode realtime``: everything in one
process, the EventsExecutor, SCHED_FIFO 50 when permitted) and the ``console`` process
on it, opens the page in headless Chromium and clicks, ``cycles`` times, lift-off,
emergency stop and reset: mode changes the controller makes at once, whatever a loaded
machine does to the ball. All times are wall clock (``time.time()`` in the processes,
``performance.timeOrigin + performance.now()`` on the page: one machine, one clock).
It prints (median, p90, n of each):

- click -> mode shown: from the click's handler on the page to the page showing the
  mode it caused (LIFTOFF, ESTOP, IDLE), and its hops: the request's arrival in the
  console; the controller's ``controller_status`` of the new mode (its stamp, made
  when the service changed the mode); that status' arrival in the console's node;
  the frame that carried it sent; received by the page; shown. Beside them, the
  service's answer in the console after the request (the page does not wait for it:
  it shows the mode of the status topic);
- sample -> plotted: from each plotted point's sample time (its stamp: the sim's wall
  clock when it made the sample) to the redraw that first drew it, every point of every
  series (a min/max point of a decimated bucket carries the bucket's first or last
  sample time); and the hops of the newest sample of each frame: its arrival in the
  console's node, the frame sent, received by the page, drawn;
- the CPU of the console process and of Chromium (1.0 = one core) over the window;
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

__all__ = ["measure", "main", "summary", "click_latencies"]

#: s, waits for the page and the rig (a loaded machine starts a real-time graph slowly)
WAIT = 300.0


def _fresh_counters(rig, timeout: float = 5.0):
    """The sim's counters from a ``/diagnostics`` report that arrives after this call."""
    first = rig.sim_counters()
    rig.wait_for(lambda: rig.sim_counters() not in (None, first), timeout)
    return rig.sim_counters()


#: the hops of a click, in their order: (name, the page's key it starts at, its end)
CLICK_HOPS = (("click -> console", "click.t", "click.request"),
              ("console -> controller status", "click.request", "shown.stamp"),
              ("status -> console node", "shown.stamp", "shown.rx"),
              ("console node -> frame sent", "shown.rx", "shown.sent"),
              ("frame sent -> page", "shown.sent", "shown.got"),
              ("page -> mode shown", "shown.got", "shown.t"))
#: the hops of the newest sample of each frame
PLOT_HOPS = (("stamp -> console node", "sample", "rx"), ("console node -> frame sent", "rx", "sent"),
             ("frame sent -> page", "sent", "got"), ("page -> drawn", "got", "drawn"))


def summary(values) -> dict:
    """``median``, ``p90`` and ``n`` of ``values`` (None: an empty list)."""
    values = [v for v in values if v is not None]
    if not values:
        return {"median": None, "p90": None, "n": 0}
    p90 = statistics.quantiles(values, n=10)[-1] if len(values) > 1 else values[0]
    return {"median": statistics.median(values), "p90": p90, "n": len(values)}


def click_latencies(stats: dict) -> tuple[list[float], dict[str, list[float]]]:
    """ms from each mode-changing click to the first mode shown after it that differs from
    the mode then shown, and each of :data:`CLICK_HOPS` (ms; None where the page lacks a
    time)."""
    shown = stats["modeShown"]
    out: list[float] = []
    hops: dict[str, list] = {name: [] for name, _, _ in CLICK_HOPS}
    hops["request -> service answered"] = []
    for click in stats["clicks"]:
        if click["action"] not in ("liftoff", "land", "estop", "reset"):
            continue
        before = [m for m in shown if m["t"] <= click["t"]]
        mode = before[-1]["mode"] if before else None
        after = [m for m in shown if m["t"] > click["t"] and m["mode"] != mode]
        if not after:
            continue
        out.append(after[0]["t"] - click["t"])
        at = {"click": click, "shown": after[0]}
        for name, a, b in CLICK_HOPS:
            (ka, fa), (kb, fb) = a.split("."), b.split(".")
            va, vb = at[ka].get(fa), at[kb].get(fb)
            hops[name].append(None if va is None or vb is None else vb - va)
        if click.get("answered") is not None:
            hops["request -> service answered"].append(click["answered"] - click["request"])
    return out, hops


#: cycles done again after the rig landed or faulted by itself, before the run fails
RETRIES = 3


class RigLanded(RuntimeError):
    """The rig landed or faulted by itself during the measurement (the reason is the
    controller's own fault list)."""


def _trouble(rig) -> str | None:
    """The rig's own landing or fault (``landing``/``fault``, never asked for by the
    measurement) in the controller's latest status, with its fault reasons; None if not.
    (The rig's status, not the page: one WebDriver round trip less in each poll.)"""
    status = rig.last_status
    if status is None or status.mode_name not in ("landing", "fault"):
        return None
    faults = "; ".join(status.faults) if status.faults else "no fault reason"
    return f"rig {status.mode_name} during the cycle: {faults}"


def _cycle(driver, wait, mode, rig) -> str | None:
    """One cycle of clicks: lift-off (-> LIFTOFF or LEVITATE), emergency stop (-> ESTOP),
    reset (-> IDLE): mode changes the controller makes at once, whatever the load does to
    the physics. Returns None, or what the rig did by itself (:func:`_trouble`) when it
    landed or faulted instead."""
    for button, shown in (("liftoff", ("LIFTOFF", "LEVITATE")), ("estop", ("ESTOP",)),
                          ("reset", ("IDLE",))):
        wait.until(lambda d: d.find_element("id", "btn-" + button).is_enabled() or _trouble(rig),
                   message=f"{button} not enabled (mode {mode()})")
        if (trouble := _trouble(rig)) is not None:
            return trouble
        driver.find_element("id", "btn-" + button).click()
        wait.until(lambda d: mode() in shown or (button != "estop" and _trouble(rig)),
                   message=f"{button}: mode {mode()}")
        if mode() not in shown:
            return _trouble(rig)
        time.sleep(0.7)  # reset needs 0.5 s of coil off
    return None


def _back_to_idle(driver, wait, mode, rig) -> None:
    """After the rig's own landing: wait for the landing's end; from FAULT (or a stop),
    reset after the coil's 0.5 s off; ends in IDLE on the page and in the rig's status."""
    wait.until(lambda d: mode() in ("IDLE", "FAULT", "ESTOP"), message=f"landing did not end (mode {mode()})")
    if mode() != "IDLE":
        time.sleep(0.7)
        wait.until(lambda d: d.find_element("id", "btn-reset").is_enabled(),
                   message=f"reset not enabled (mode {mode()})")
        driver.find_element("id", "btn-reset").click()
    wait.until(lambda d: mode() == "IDLE" and rig.last_status is not None and rig.last_status.mode_name == "idle",
               message=f"not back in idle (mode {mode()})")


def _cpu_seconds(pids: list[int]) -> float:
    import psutil

    total = 0.0
    for pid in pids:
        try:
            t = psutil.Process(pid).cpu_times()
            total += t.user + t.system
        except psutil.Error:
            pass
    return total


def _chromium_pids(driver) -> list[int]:
    import psutil

    try:
        return [p.pid for p in psutil.Process(driver.service.process.pid).children(recursive=True)]
    except psutil.Error:
        return []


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
        rig = RigClient(ns, use_sim_time=False, estimates=False, truth=False, name="console_measure")
        driver = headless_chromium()
        wait = WebDriverWait(driver, WAIT, poll_frequency=0.02)
        mode = lambda: driver.find_element("id", "mode").text  # noqa: E731
        driver.get(url)
        wait.until(lambda d: mode() == "IDLE")
        if rig.wait_for_services(["reset_statistics"], WAIT):
            raise RuntimeError("sim/reset_statistics not available")
        rig.call("reset_statistics", rig.types["Trigger"].Request())
        c0 = _fresh_counters(rig)
        driver.execute_script("const s = window.maglevConsole.stats; s.points.length = 0; "
                              "s.hops.length = 0; s.frames = 0; s.redraws = 0;")
        pids = {"console": [console.pid], "chromium": _chromium_pids(driver)}
        cpu0 = {k: _cpu_seconds(v) for k, v in pids.items()}
        t0 = time.monotonic()
        out["rig_landed"] = []
        done = 0
        while done < cycles:
            trouble = _cycle(driver, wait, mode, rig)
            if trouble is None:
                done += 1
                continue
            # the rig landed or faulted by itself (its own reason, not the console's): said,
            # and the cycle done again once it is back in IDLE, up to RETRIES times
            out["rig_landed"].append(trouble)
            print(f"console --measure: {trouble}; retrying the cycle", file=sys.stderr)
            if len(out["rig_landed"]) > RETRIES:
                raise RigLanded(f"the rig landed or faulted by itself {len(out['rig_landed'])} times "
                                f"(not the console's measurement): " + " | ".join(out["rig_landed"]))
            _back_to_idle(driver, wait, mode, rig)
        c1 = _fresh_counters(rig)
        out["window_s"] = time.monotonic() - t0
        out["cpu"] = {k: round((_cpu_seconds(v) - cpu0[k]) / out["window_s"], 3) for k, v in pids.items()}
        # the points as one string: hundreds of thousands of numbers through WebDriver's JSON
        # took longer than its script time-out on a loaded machine
        driver.set_script_timeout(WAIT)
        stats = driver.execute_script("const s = window.maglevConsole.stats; return {clicks: s.clicks, "
                                      "modeShown: s.modeShown, hops: s.hops, frames: s.frames, "
                                      "redraws: s.redraws, points: s.points.join(',')};")
        stats["points"] = [float(v) for v in stats["points"].split(",") if v]
        clicks, click_hops = click_latencies(stats)
        out["click_to_mode_ms"] = summary(clicks)
        out["click_hops_ms"] = {k: summary(v) for k, v in click_hops.items()}
        out["sample_to_plot_ms"] = summary([1e3 * v for v in stats["points"]])
        out["plot_hops_ms"] = {name: summary([h[b] - h[a] for h in stats["hops"]]) for name, a, b in PLOT_HOPS}
        out["frame_rate_hz"] = stats["frames"] / out["window_s"]
        out["redraw_rate_hz"] = stats["redraws"] / out["window_s"]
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


def _fmt(s: dict) -> str:
    if not s["n"]:
        return "none"
    return f"median {s['median']:.0f} ms, p90 {s['p90']:.0f} ms, n {s['n']}"


def main(cycles: int = 8) -> int:
    """Print the figures (and one JSON line); 1 when the run failed."""
    try:
        r = measure(cycles, screenshot=Path("outputs", "console", "console-measure.png"))
    except Exception as exc:  # noqa: BLE001 - a failed run is reported, exit 1
        print(f"console --measure: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(f"console, real-time sim rig, headless Chromium, {r['window_s']:.1f} s window "
          f"(load average {r['load_average_start']:.1f} -> {r['load_average_end']:.1f}):")
    print(f"  click -> mode shown   {_fmt(r['click_to_mode_ms'])} (target < 200 ms)")
    for name, s in r["click_hops_ms"].items():
        print(f"      {name:32s} {_fmt(s)}")
    print(f"  sample -> plotted     {_fmt(r['sample_to_plot_ms'])} points (target median < 250 ms)")
    for name, s in r["plot_hops_ms"].items():
        print(f"      {name:32s} {_fmt(s)}")
    print(f"  page: {r['frame_rate_hz']:.1f} frames/s received, {r['redraw_rate_hz']:.1f} redraws/s; "
          f"CPU (1.0 = one core): console {r['cpu']['console']:.3f}, chromium {r['cpu']['chromium']:.3f}")
    if "on_time_fraction" in r:
        print(f"  rig, console connected: {100 * r['on_time_fraction']:.2f} % on time over {r['ticks']} ticks "
              f"(target >= 99.9 %), tick -> command p50 {r.get('latency_p50_ms', float('nan')):.3f} ms, "
              f"p99 {r.get('latency_p99_ms', float('nan')):.3f} ms (target <= 0.5 ms), "
              f"max {r.get('latency_max_ms', float('nan')):.2f} ms, {r['late_commands']} late, "
              f"{r['overruns']} overruns")
    for trouble in r["rig_landed"]:
        print(f"  cycle done again: {trouble}")
    if "screenshot" in r:
        print(f"  screenshot: {r['screenshot']}")
    print(json.dumps(r))
    return 0
