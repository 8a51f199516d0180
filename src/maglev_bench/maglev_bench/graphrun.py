"""Start the real graph (``maglev_bringup.graph``) as the benchmarks and the fault cases run it.

A :class:`GraphConfig` names the timing ``mode``, the ``board`` (``sim``: the
sim node's topics; ``emulator``: the board emulator as a process of its own
and the driver, over UDP), whether the recorder runs, and how the graph is
hosted (``compose``, ``executor``, ``rt_priority``: :func:`maglev_bringup.graph.sim_graph`).
:func:`shipped` gives the configuration the entry scripts ship for a mode and
board (``sim_rig``/``./maglev demo`` with no option): the one the benchmarks
measure. The fault cases that kill one node use separate processes.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .common import CpuMeter, dds_env, rss_bytes


@dataclass
class GraphConfig:
    mode: str = "realtime"
    board: str = "sim"                 # maglev_bringup.graph.BOARDS
    compose: str = "separate"          # maglev_bringup.graph.COMPOSE
    rt_priority: int = 0
    executor: str = ""                 # "" = each node's own choice
    record: bool = False
    bag_dir: str | None = None
    sim_parameters: dict[str, Any] = field(default_factory=dict)
    #: the operator's console (``maglev_console``) on the rig, a process of its own
    console: bool = False

    def label(self) -> str:
        parts = [self.mode, self.board, self.compose]
        if self.rt_priority:
            parts.append(f"fifo{self.rt_priority}")
        if self.executor:
            parts.append(self.executor)
        if self.record:
            parts.append("recorded")
        if self.console:
            parts.append("console")
        return "/".join(parts)


def shipped(mode: str = "realtime", board: str = "sim", record: bool = False,
            console: bool = False) -> GraphConfig:
    """The configuration ``sim_rig`` (and ``./maglev demo``) start with no performance option:
    :func:`maglev_bringup.sim_rig.compose_for`, its default executor, and in real time its
    SCHED_FIFO priority where permitted (:func:`maglev_bringup.sim_rig.rt_priority_for`);
    ``console``: with ``./maglev console`` on it, as it ships (normal priority)."""
    from maglev_bringup import sim_rig

    return GraphConfig(mode=mode, board=board, record=record, console=console,
                       compose=sim_rig.compose_for(None, mode, record, board),
                       executor=sim_rig.DEFAULT_EXECUTOR,
                       rt_priority=sim_rig.rt_priority_for(mode, None)[0])


def specs_for(cfg: GraphConfig, namespace: str, root: Path):
    """The NodeSpecs of the configuration (:func:`maglev_bringup.graph.sim_graph`; the board
    emulator and the driver on free loopback ports, as ``sim_rig`` starts them)."""
    from maglev_bringup import graph as G

    ports = G.free_udp_ports(2) if cfg.board == "emulator" else (None, None)
    # rt_priority: each process takes SCHED_FIFO itself once its node is built (as the entry
    # scripts ship it); GraphRun.promote() after lift-off then only catches late threads
    specs = G.sim_graph(cfg.mode, cfg.board, record=cfg.record, bag_dir=cfg.bag_dir, root=root,
                       sim_parameters=cfg.sim_parameters, board_port=ports[0], driver_port=ports[1],
                       compose=cfg.compose, executor=cfg.executor, rt_priority=cfg.rt_priority)
    if cfg.console:
        specs.append(G.NodeSpec("console", "maglev_console", "console",
                                args=["--ns", namespace, "--port", "0"], ros=False))
    return specs


class GraphRun:
    """One started graph plus helpers; use as a context manager (always stopped)."""

    def __init__(self, cfg: GraphConfig, namespace: str, log_dir: Path | None = None,
                 env: dict[str, str] | None = None):
        from maglev_bringup import graph as G

        self.cfg = cfg
        self.namespace = namespace
        self.root = G.repo_root()
        env = dds_env(env)
        if cfg.executor:
            env["MAGLEV_EXECUTOR"] = cfg.executor
        if log_dir is None:
            # never the bench's own stdout (``--json`` must stay one JSON object)
            import tempfile
            log_dir = Path(tempfile.gettempdir()) / "maglev-bench-logs" / namespace
        self.graph = G.Graph(specs_for(cfg, namespace, self.root), namespace=namespace, env=env,
                             log_dir=log_dir, root=self.root)

    def start(self) -> "GraphRun":
        self.graph.start()
        return self

    def promote(self) -> int:
        """SCHED_FIFO for the late threads of the processes that take it as they ship, once
        the ball is up (:meth:`maglev_bringup.graph.Graph.promote`). Returns the threads."""
        return self.graph.promote()

    def stop(self) -> dict[str, int]:
        return self.graph.stop()

    def __enter__(self) -> "GraphRun":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def pids(self) -> dict[str, int]:
        """The graph's processes by name, and their own helper processes (a composed
        process' relay) as ``<name>/<module>``: their CPU and memory count too."""
        out = {}
        for c in self.graph.children:
            out[c.name] = c.pid
            for pid in _child_pids(c.pid):
                out[f"{c.name}/{_module_of(pid)}"] = pid
        return out

    def cpu_meter(self) -> CpuMeter:
        return CpuMeter(self.pids())

    def rss(self) -> dict[str, int | None]:
        return {n: rss_bytes(p) for n, p in self.pids().items()}

    def dead(self) -> list[str]:
        return [c.name for c in self.graph.check()]

    def log_tail(self, name: str, lines: int = 30) -> str:
        try:
            return self.graph.child(name).output(lines)
        except KeyError:
            return ""


def _child_pids(pid: int) -> list[int]:
    """The child processes of ``pid`` (every thread's children; [] when gone)."""
    out = []
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out += [int(x) for x in f.read().split()]
        except OSError:
            pass
    return out


def _module_of(pid: int) -> str:
    """``X`` of a ``python -m X`` process, else its pid."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            argv = f.read().split(b"\0")
    except OSError:
        return str(pid)
    if b"-m" in argv[:-1]:
        return argv[argv.index(b"-m") + 1].decode(errors="replace")
    return str(pid)


def levitate(probe, timeout: float = 60.0, settle_wall: float = 1.0) -> str | None:
    """Wait for the controller, request LEVITATE, wait for it; returns an error text or None."""
    from maglev_msgs.msg import ControllerStatus

    missing = probe.wait_for_services(["set_mode"], timeout)
    if missing:
        return "controller/set_mode not available"
    if not probe.wait_for(lambda: probe.mode() is not None, timeout):
        return "no controller_status"
    r = probe.set_mode("levitate", timeout=20.0)
    if r is None or not r.success:
        return f"levitate refused: {getattr(r, 'reason', 'no answer')}"
    if not probe.wait_for(lambda: probe.mode() == ControllerStatus.MODE_LEVITATE, timeout):
        return f"no LEVITATE (mode {probe.mode()})"
    time.sleep(settle_wall)
    return None


def probe_priority(graph_priority: int) -> int:
    """The measuring processes run below the graph (SCHED_FIFO 10 lower): at the graph's own
    priority they took the CPU from it, on 2 cores, at the moments it was due."""
    return max(0, int(graph_priority) - 10) if graph_priority else 0


def measure_graph(cfg: GraphConfig, body, prefix: str, *, use_sim_time: bool,
                  levitate_timeout: float = 30.0, settle_wall: float = 1.0,
                  require_levitation: bool = False, log_dir: Path | None = None,
                  namespace: str | None = None, on_client=None, **client_options) -> dict:
    """One measurement of a started, levitating graph: the scaffolding of every benchmark.

    Starts the graph of ``cfg`` in a namespace of its own (``prefix`` + a counter), a
    :class:`maglev_bringup.graph.RigClient` on it (controller status and ``/diagnostics``;
    no per-sample subscription unless ``client_options`` ask for one; below the graph's
    priority), lifts the ball off, promotes the
    graph's threads, then calls ``body(run, probe, out)`` to measure into ``out``
    (``on_client(probe)``, if given, runs before the lift-off: subscriptions of its own). A
    refused lift-off is reported as ``levitate_error`` and measured all the same (the
    controller answers every estimate in every mode) unless ``require_levitation`` or no
    controller status came at all (``error``). Any exception is reported as ``error``;
    the graph is always stopped (``exit_codes``).

    Returns
    -------
    dict
        ``config``, ``levitated``, ``fifo_threads`` and what ``body`` wrote.
    """
    from maglev_bringup.graph import RigClient

    from .common import unique_ns

    ns = namespace or unique_ns(prefix)
    out: dict = {"config": cfg.label()}
    run = GraphRun(cfg, ns, log_dir=log_dir)
    probe = None
    try:
        run.start()
        probe = RigClient(ns, use_sim_time=use_sim_time, rt_priority=probe_priority(cfg.rt_priority),
                          **{"truth": False, "estimates": False, **client_options})
        if on_client is not None:
            on_client(probe)
        err = levitate(probe, timeout=levitate_timeout, settle_wall=settle_wall)
        out["levitated"] = err is None
        out["fifo_threads"] = run.promote()
        if err:
            out["levitate_error"] = err
            if probe.last_status is not None:
                out["controller_faults"] = list(probe.last_status.faults)
            if require_levitation or probe.mode() is None:
                out["error"] = err
                return out
        body(run, probe, out)
        return out
    except Exception as exc:  # noqa: BLE001 - report, do not abort the whole bench
        out["error"] = f"{type(exc).__name__}: {exc}"
        return out
    finally:
        if probe is not None:
            probe.close()
        out["exit_codes"] = run.stop()
