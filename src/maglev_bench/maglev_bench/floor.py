"""(a) The rclpy floor: ping-pong hop latency with the graph's message types,
and the executor / spin / QoS / transport / publication-mode / composition matrix.

Every variant is a ``ping`` process against an answering process (``pong``,
or the two-node ``chain``, or ``est`` + ``ctl`` as two processes) of
:mod:`maglev_bench.pingpong`. The variants are run interleaved, round after
round, so that a change of the machine's load hits all of them alike; each
figure is the median over the rounds.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace

from .common import (CpuMeter, Proc, dds_env, last_json_line, load_average, median,
                     python_module, unique_ns)

MODULE = "maglev_bench.pingpong"


@dataclass(frozen=True)
class Variant:
    name: str
    executor: str = "single"
    spin: str = "spin"
    reliability: str = "reliable"
    depth: int = 10
    transport: str = "default"
    publication_mode: str = "default"
    topology: str = "pair"        # pair | chain3 (ping, est, ctl) | chain2 (ping, est+ctl) | chain2_direct
    rate: float = 0.0              # Hz, 0 = back to back
    rt_priority: int = 0           # SCHED_FIFO priority of every process (0: normal scheduling)

    def node_args(self) -> list[str]:
        return ["--executor", self.executor, "--spin", self.spin, "--reliability", self.reliability,
                "--depth", str(self.depth)]


BASE = Variant("baseline")

#: the matrix of ``./maglev bench floor`` (name -> variant)
MATRIX = [
    BASE,
    replace(BASE, name="spin_once_loop", spin="once"),
    replace(BASE, name="multi_threaded", executor="multi"),
    replace(BASE, name="events_executor", executor="events", spin="once"),
    replace(BASE, name="best_effort", reliability="best_effort"),
    replace(BASE, name="depth_1", depth=1),
    replace(BASE, name="shm_only", transport="shm"),
    replace(BASE, name="udp_only", transport="udp"),
    replace(BASE, name="sync_publish", publication_mode="SYNCHRONOUS"),
    replace(BASE, name="async_publish", publication_mode="ASYNCHRONOUS"),
    # the control loop's shape: three hops at 1 kHz
    replace(BASE, name="chain3_1khz", topology="chain3", rate=1000.0),
    replace(BASE, name="chain2_composed_1khz", topology="chain2", rate=1000.0),
    replace(BASE, name="chain2_direct_1khz", topology="chain2_direct", rate=1000.0),
    replace(BASE, name="chain2_direct_events", topology="chain2_direct", executor="events", spin="once"),
    replace(BASE, name="chain2_direct_events_1khz_rt", topology="chain2_direct", executor="events",
            spin="once", rate=1000.0, rt_priority=50),
    replace(BASE, name="rt_fifo", rt_priority=50),
    replace(BASE, name="chain3_1khz_rt", topology="chain3", rate=1000.0, rt_priority=50),
    replace(BASE, name="chain2_direct_1khz_rt", topology="chain2_direct", rate=1000.0, rt_priority=50),
]

QUICK = ["baseline", "chain3_1khz", "chain2_direct_1khz"]


def run_variant(v: Variant, count: int = 2000, warmup: int = 300, timeout: float = 60.0) -> dict:
    """One measurement of one variant; returns the ping's JSON plus CPU of the answering side."""
    env = dds_env(transport=v.transport, publication_mode=v.publication_mode)
    ns = unique_ns("floor")
    common = [*v.node_args(), "--ns", ns]
    answer: list[tuple[str, Proc]] = []
    try:
        if v.topology == "pair":
            answer.append(("pong", Proc(python_module(MODULE, "pong", *common), env, rt_priority=v.rt_priority)))
        elif v.topology == "chain3":
            answer.append(("est", Proc(python_module(MODULE, "est", *common), env, rt_priority=v.rt_priority)))
            answer.append(("ctl", Proc(python_module(MODULE, "ctl", *common), env, rt_priority=v.rt_priority)))
        elif v.topology in ("chain2", "chain2_direct"):
            extra = ["--direct"] if v.topology == "chain2_direct" else []
            answer.append(("chain", Proc(python_module(MODULE, "chain", *common, *extra), env,
                                                rt_priority=v.rt_priority)))
        else:
            raise ValueError(f"topology = {v.topology!r}")
        for name, p in answer:
            if not p.wait_for_line("pingpong: ready", 30.0):
                return {"ok": False, "error": f"{name} did not start: {p.output()[-500:]}"}
        ping = Proc(python_module(MODULE, "ping", *common, "--count", str(count), "--warmup", str(warmup),
                                  "--rate", str(v.rate), "--timeout", str(timeout)), env,
                    rt_priority=v.rt_priority)
        meter = CpuMeter({name: p.pid for name, p in answer}).start()
        code = ping.wait(timeout + 30.0)
        cpu = meter.stop()
        if code is None:
            ping.stop()
        out = last_json_line(ping.output()) or {"ok": False, "error": ping.output()[-500:]}
        out["cpu_answer"] = cpu
        return out
    finally:
        for _, p in answer:
            p.stop()


def summarize(runs: list[dict]) -> dict:
    ok = [r for r in runs if r.get("ok")]
    if not ok:
        return {"ok": False, "error": runs[-1].get("error") if runs else "not run"}

    def med(path):
        vals = []
        for r in ok:
            x = r
            for key in path:
                x = x.get(key) if isinstance(x, dict) else None
            if isinstance(x, (int, float)):
                vals.append(float(x))
        return round(median(vals), 1) if vals else None

    cpu_names = set()
    for r in ok:
        cpu_names.update((r.get("cpu_answer") or {}).keys())
    return {
        "ok": True,
        "rounds": len(ok),
        "hop_latency_us": med(["hop_latency_us"]),
        "forward_p50_us": med(["forward", "p50_us"]),
        "back_p50_us": med(["back", "p50_us"]),
        "rtt_p50_us": med(["rtt", "p50_us"]),
        "rtt_p99_us": med(["rtt", "p99_us"]),
        "rtt_max_us": med(["rtt", "max_us"]),
        "lost": med(["lost"]),
        "late": med(["late"]),
        "cpu_ping": med(["cpu_fraction"]),
        "cpu_answer": {n: med(["cpu_answer", n]) for n in sorted(cpu_names)},
    }


def run(options: dict | None = None) -> dict:
    """``options``: ``rounds`` (3), ``count`` (2000 per run), ``variants`` (names; default all,
    ``quick`` a few), ``progress`` (callable(str))."""
    options = dict(options or {})
    rounds = int(options.get("rounds", 3))
    count = int(options.get("count", 2000))
    names = options.get("variants")
    if options.get("quick") and not names:
        names = QUICK
    variants = [v for v in MATRIX if not names or v.name in names]
    progress = options.get("progress") or (lambda _msg: None)
    runs: dict[str, list[dict]] = {v.name: [] for v in variants}
    loads = [load_average()]
    t0 = time.monotonic()
    for r in range(rounds):
        for v in variants:
            progress(f"floor: round {r + 1}/{rounds} {v.name}")
            runs[v.name].append(run_variant(v, count=count))
        loads.append(load_average())
    results = {}
    for v in variants:
        results[v.name] = {"config": {k: val for k, val in asdict(v).items() if k != "name"},
                           **summarize(runs[v.name])}
    base = results.get("baseline") or next(iter(results.values()))
    return {
        "hop_latency_us": base.get("hop_latency_us"),
        "rtt_p50_us": base.get("rtt_p50_us"),
        "rtt_p99_us": base.get("rtt_p99_us"),
        "messages": "maglev_msgs/RawSample -> maglev_msgs/ActuatorCommand",
        "processes": 2,
        "count_per_run": count,
        "rounds": rounds,
        "load_average": loads,
        "wall_s": round(time.monotonic() - t0, 1),
        "variants": results,
    }
