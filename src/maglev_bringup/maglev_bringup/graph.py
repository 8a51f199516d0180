"""Start, watch and stop the node graph as separate processes (no launch files).

Used by the entry scripts ``sim_rig`` and ``rig`` (:mod:`maglev_bringup.sim_rig`,
:mod:`maglev_bringup.rig`), by ``./maglev demo`` and by the graph tests.

Processes
---------
Every node runs as its own process, started from the installed executable
``<prefix>/lib/<pkg>/<exe>`` (the prefixes of ``AMENT_PREFIX_PATH``, as
``ros2 run`` finds them; ``install/<pkg>`` of the workspace first) with::

    <exe> [args] --ros-args -r __node:=<name> --params-file config/<name>.yaml
          -r __ns:=/<ns> [-r /clock:=/<ns>/clock] [-p use_sim_time:=true] [-p k:=v ...]

Each child leads a process group of its own (``start_new_session``) and
gets ``PR_SET_PDEATHSIG = SIGTERM``, so it also ends if the entry script is
killed with SIGKILL. :meth:`Graph.stop` ends the children in reverse start
order: SIGINT to each child's process group (a node's clean shutdown), wait,
then SIGTERM, then SIGKILL to what is left of the group, and always reaps
(``wait``) the child. It is idempotent and runs at exit too (``atexit``), so
an error in the entry script never leaves a node behind.

Fast DDS shared memory
----------------------
A Fast DDS participant killed without its shutdown leaves its
shared-memory files in ``/dev/shm`` (``fastrtps_<16 hex>`` segments,
``fastrtps_port<N>`` ports, each with an ``_el`` lock file, ports also with
``sem.fastrtps_port<N>_mutex``). :func:`clean_stale_shm` removes such a file
set only when it can prove nobody uses it: the lock file's ``flock`` is free
(a live owner always holds it: this is the test of ``fastdds shm clean``),
*and* no process visible in ``/proc`` has any file of the set open or mapped,
*and* the files belong to this user and are older than ``min_age`` (closes
the window between creating a segment and locking it). A process whose
``/proc/<pid>/fd`` and ``maps`` cannot be read (another user's, a protected
init) is covered by the lock test alone (``strict=True``: then nothing is
removed). The lock is held while the files are removed.

Lockstep and real time
----------------------
``lockstep``: the simulator advances one period only when the command
answering the previous sample has arrived, publishes ``/clock`` and every
other node runs with ``use_sim_time``: the run is deterministic and as fast as
the graph can go. ``realtime``: the simulator (or the board) ticks on the wall
clock and a late command is held over (``FLAG_LATE_COMMAND``). In a namespace
``/clock`` is remapped to ``/<ns>/clock`` so that several lockstep rigs do
not share one clock.

The client
----------
:class:`RigClient` is the rclpy node of ``./maglev demo``, of the benchmarks, the
soak and the fault cases (``maglev_bench``) and of the graph tests: it calls the
services (``controller/set_mode``, ``controller/move``, ``sim/inject_disturbance``,
``sim/reset_statistics``, ``sim/set_parameters``), waits on sim time, records
``ground_truth`` (and ``controller_status``, ``move_progress``,
``state_estimate``) into growing numpy buffers, and keeps this rig's
``/diagnostics`` by status name (the latest, and a bounded history).
"""

from __future__ import annotations

import atexit
import ctypes
import errno
import fcntl
import math
import os
import re
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from maglev_ros.stamps import stamp_seconds
from maglev_sim.truth_tap import COLUMNS as TRUTH_COLUMNS

from .offline import SIMULATED_RIG_ESTIMATOR

__all__ = [
    "GraphError",
    "NodeSpec",
    "Graph",
    "RigClient",
    "MODES",
    "BOARDS",
    "COMPOSE",
    "EXECUTORS",
    "compose_specs",
    "on_time_fraction",
    "realtime_allowed",
    "realtime_priorities",
    "set_realtime",
    "sim_counters",
    "clean_stale_shm",
    "find_executable",
    "free_udp_ports",
    "repo_root",
    "rig_graph",
    "sim_graph",
    "validate_namespace",
]

#: Timing modes of the simulated graph.
MODES = ("lockstep", "realtime")
#: Sources of the raw samples: the ``sim`` node's topics or the board emulator + ``driver``.
BOARDS = ("sim", "emulator")
#: How the estimator and the controller are hosted: ``separate`` processes, one process
#: with the estimate handed to the controller by a ``direct`` call, or ``all``: the rig's
#: hardware node (``sim`` or ``driver``), estimator and controller in one process with the
#: control loop by calls (:class:`maglev_bringup.composed.RigHost`).
COMPOSE = ("separate", "direct", "all")
#: Executors of the nodes (``MAGLEV_EXECUTOR``; "" = each node's own choice).
EXECUTORS = ("", "single", "multi", "events")


class GraphError(RuntimeError):
    """A node could not be started, or died."""


# ----------------------------------------------------------------------------
# locations


def repo_root(start: Path | None = None) -> Path:
    """The workspace root: ``$MAGLEV_ROOT``, else the first directory holding
    ``config/`` and ``install/`` above this file (also when installed), else the cwd."""
    env = os.environ.get("MAGLEV_ROOT")
    if env:
        return Path(env).resolve()
    for base in ([Path(start)] if start else []) + [Path(__file__).resolve(), Path.cwd()]:
        for parent in [base, *base.parents]:
            if (parent / "config").is_dir() and (parent / "install").is_dir():
                return parent
    return Path.cwd()


def find_executable(package: str, executable: str, root: Path | None = None) -> Path:
    """``install/<pkg>/lib/<pkg>/<exe>`` of the workspace, else of an ``AMENT_PREFIX_PATH`` prefix."""
    root = repo_root() if root is None else Path(root)
    prefixes = [root / "install" / package]
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        candidate = prefix / "lib" / package / executable
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise GraphError(f"executable {package}/{executable} not found in install/{package}/lib/{package} "
                     f"or AMENT_PREFIX_PATH (is the package built? ./maglev build)")


_NS_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")


def validate_namespace(ns: str) -> str:
    """``""`` (none) or a relative ROS namespace like ``rig1``; returns it without slashes at the ends."""
    ns = (ns or "").strip().strip("/")
    if ns and (not _NS_RE.match(ns) or "__" in ns):
        raise ValueError(f"namespace = {ns!r}: expected letters, digits and '_' (tokens start with "
                         "a letter, separated by '/')")
    return ns


# ----------------------------------------------------------------------------
# process specs


@dataclass
class NodeSpec:
    """One process of the graph.

    ``ros``: a ROS node (gets ``--ros-args``: name, params file, namespace,
    parameters); False for a plain process (the board emulator), which gets
    ``args`` only.
    """

    name: str
    package: str
    executable: str
    params_file: Path | None = None
    parameters: dict[str, Any] = field(default_factory=dict)
    args: list[str] = field(default_factory=list)
    ros: bool = True
    use_sim_time: bool = False
    #: extra environment of this process (e.g. ``MAGLEV_EXECUTOR``)
    env: dict[str, str] = field(default_factory=dict)
    #: several nodes in one process (``composed``): only the global ROS arguments
    #: (namespace, clock, ``use_sim_time``), no ``__node`` rename, params in ``args``
    multi_node: bool = False

    def command(self, root: Path, namespace: str = "") -> list[str]:
        exe = find_executable(self.package, self.executable, root)
        cmd = [str(exe), *map(str, self.args)]
        if not self.ros:
            return cmd
        cmd += ["--ros-args"]
        if not self.multi_node:
            cmd += ["-r", f"__node:={self.name}"]
            if self.params_file is not None:
                cmd += ["--params-file", str(self.params_file)]
        if namespace:
            cmd += ["-r", f"__ns:=/{namespace}", "-r", f"/clock:=/{namespace}/clock"]
        params = {} if self.multi_node else dict(self.parameters)
        if self.use_sim_time:
            params.setdefault("use_sim_time", True)
        for key, value in params.items():
            cmd += ["-p", f"{key}:={_ros_value(value)}"]
        return cmd


def _ros_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_ros_value(v) for v in value) + "]"
    return str(value)


def _params_file(root: Path, config_dir: Path | None, name: str) -> Path | None:
    path = (Path(config_dir) if config_dir else root / "config") / f"{name}.yaml"
    return path if path.is_file() else None


#: Board emulator in lockstep: its clock is not on the graph, so the nodes run on the
#: wall clock while the board waits for each answer. The wall-clock supervision of
#: the driver (link loss, stale samples) and the controller (estimate watchdog) would
#: then fire whenever the machine is slow; it is relaxed (the board's own command
#: watchdog runs on board time and stays).
EMULATOR_LOCKSTEP_DRIVER = {"link_timeout": 10.0, "stale_age": 10.0, "late_tolerance": 1.0}
EMULATOR_LOCKSTEP_CONTROLLER = {"watchdog.periods": 100000, "watchdog.cut_periods": 1000000}


#: 1/s: lockstep periods per wall second at most while the recorder runs. Measured on the
#: loaded 2-core machine: the composed graph alone goes at ~1900/s; the recorder (Python,
#: 4 topics per period) lost 1.5 % of the samples upstream at ~1900/s and 0.5 % at 1000/s,
#: none at ~500/s (the separate-process graph's speed).
RECORDING_MAX_RATE = 500.0


def sim_graph(mode: str = "lockstep", board: str = "sim", record: bool = False,
              bag_dir: str | None = None, root: Path | None = None,
              config_dir: Path | None = None, sim_parameters: Mapping[str, Any] | None = None,
              board_port: int | None = None, driver_port: int | None = None,
              compose: str = "separate", executor: str = "", rt_priority: int = 0,
              node_parameters: Mapping[str, Mapping[str, Any]] | None = None,
              board_args: Sequence[str] = ()) -> list[NodeSpec]:
    """The processes of the simulated rig.

    ``node_parameters``: extra parameters by node name (``{"controller": {...}}``),
    applied before the composition, so a composed node gets them too.

    ``compose``, ``executor``, ``rt_priority``: see :func:`compose_specs` (the defaults here
    keep one process per node with its own executor; the entry scripts ship
    the measured best, ``direct`` + ``events``).

    ``board="sim"``: ``sim`` publishes ``raw_sample`` and takes
    ``actuator_command`` itself. ``board="emulator"``: the board emulator
    (``maglev_sim/board_emulator``, UDP as docs/board_protocol.md) and the
    ``driver`` node between it and the graph; ``sim`` is then not started (the
    emulator has no ROS side: no ``ground_truth``, no ``sim/*`` services);
    ``board_args``: more arguments of the emulator (``--truth FILE``, ``--plant-file``).
    """
    if mode not in MODES:
        raise ValueError(f"mode = {mode!r}: expected one of {list(MODES)}")
    _check_choice("compose", compose, COMPOSE)
    _check_choice("executor", executor, EXECUTORS)
    if board not in BOARDS:
        raise ValueError(f"board = {board!r}: expected one of {list(BOARDS)}")
    root = repo_root() if root is None else Path(root)
    # /clock comes from the sim node; the board emulator's clock is not on the graph
    lockstep = mode == "lockstep" and board == "sim"
    specs: list[NodeSpec] = []
    if board == "sim":
        params = {"mode": mode}
        if record and mode == "lockstep":
            params["lockstep_max_rate"] = RECORDING_MAX_RATE
        params.update(sim_parameters or {})
        specs.append(NodeSpec("sim", "maglev_sim", "sim", _params_file(root, config_dir, "sim"),
                              parameters=params))
    else:
        args = ["--lockstep" if mode == "lockstep" else "--realtime"]
        board_cfg = (Path(config_dir) if config_dir else root / "config") / "board.yaml"
        if board_cfg.is_file():
            args += ["--config", str(board_cfg)]
        if board_port is not None:
            args += ["--port", str(board_port)]
        if driver_port is not None:
            args += ["--driver-port", str(driver_port)]
        args += [str(a) for a in board_args]
        specs.append(NodeSpec("board_emulator", "maglev_sim", "board_emulator", args=args, ros=False))
        dparams: dict[str, Any] = {}
        if board_port is not None:
            dparams["board_port"] = board_port
        if driver_port is not None:
            dparams["bind_port"] = driver_port
        if mode == "lockstep":
            dparams.update(EMULATOR_LOCKSTEP_DRIVER)
        specs.append(NodeSpec("driver", "maglev_driver", "driver",
                              _params_file(root, config_dir, "driver"), parameters=dparams))
    specs.append(NodeSpec("estimator", "maglev_estimator", "estimator",
                          _params_file(root, config_dir, "estimator"),
                          parameters=dict(SIMULATED_RIG_ESTIMATOR), use_sim_time=lockstep))
    cparams = dict(EMULATOR_LOCKSTEP_CONTROLLER) if (board == "emulator" and mode == "lockstep") else {}
    specs.append(NodeSpec("controller", "maglev_control", "controller",
                          _params_file(root, config_dir, "controller"), parameters=cparams,
                          use_sim_time=lockstep))
    if record:
        rparams: dict[str, Any] = {}
        if bag_dir:
            bag = Path(bag_dir).resolve()
            rparams["output_dir"] = str(bag.parent)
            rparams["bag_name"] = bag.name
        specs.append(NodeSpec("recorder", "maglev_analysis", "recorder",
                              _params_file(root, config_dir, "recorder"), parameters=rparams,
                              use_sim_time=lockstep))
    extra = dict(node_parameters or {})
    unknown = sorted(set(extra) - {s.name for s in specs})
    if unknown:
        raise ValueError(f"node_parameters: no node {unknown} in this graph "
                         f"(nodes {[s.name for s in specs]})")
    for spec in specs:
        spec.parameters.update(extra.get(spec.name, {}))
    return compose_specs(specs, compose, executor, rt_priority)


def _check_choice(name: str, value: str, choices: Sequence[str]) -> None:
    if value not in choices:
        raise ValueError(f"{name} = {value!r}: expected one of {list(choices)}")


#: processes of the control path (they take ``rt_priority``; the recorder does not)
CONTROL_PATH = ("sim", "driver", "estimator", "controller")
#: processes that take ``rt_priority``: the control path and the board emulator's board
#: thread (it stands for the board, a device with its own hard-real-time clock)
REALTIME_PROCESSES = CONTROL_PATH + ("board_emulator",)
#: their environment: the BLAS and OpenMP of numpy/scipy in the calling thread only. A
#: BLAS worker thread waits for work by spinning; at SCHED_FIFO it never yields, and a
#: design (a few matrices of tens of states: threads buy nothing) called after the
#: promotion could hold both cores with its own workers and the thread that feeds them
SINGLE_THREADED_MATH = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def compose_specs(specs: Sequence[NodeSpec], compose: str = "separate",
                  executor: str = "", rt_priority: int = 0) -> list[NodeSpec]:
    """Host the ``estimator`` and ``controller`` of ``specs`` as ``compose`` says.

    ``separate``: unchanged. ``direct``: one ``maglev_bringup/composed``
    process named ``estimator_controller`` in the estimator's place, both nodes
    still their own nodes (names, parameter files, parameters, topics, services),
    each estimate handed to the controller by a call. ``all``: the rig's hardware
    node too (``sim`` or ``driver``), in a process named ``rig``, the control loop
    by calls in the thread that has the sample
    (:class:`maglev_bringup.composed.RigHost`); every topic still goes out on DDS
    for the recorder and the clients. ``executor``
    (``single``/``multi``/``events``, "" = the nodes' own) goes to every ROS
    process as ``MAGLEV_EXECUTOR`` and to the composed process as ``--executor``.
    ``rt_priority`` > 0: the processes of :data:`CONTROL_PATH` take SCHED_FIFO at
    that priority once built (``MAGLEV_RT_PRIORITY``, :func:`maglev_ros.run.promote_self`),
    and so does the board emulator's board thread (:data:`REALTIME_PROCESSES`); their
    numpy/scipy run single-threaded (:data:`SINGLE_THREADED_MATH`).
    """
    _check_choice("compose", compose, COMPOSE)
    _check_choice("executor", executor, EXECUTORS)
    if not isinstance(rt_priority, int) or not 0 <= rt_priority <= 99:
        raise ValueError(f"rt_priority = {rt_priority!r}: expected an integer 0..99 (0 = normal)")
    specs = [NodeSpec(**{**s.__dict__, "parameters": dict(s.parameters), "args": list(s.args),
                         "env": dict(s.env)}) for s in specs]
    for s in specs:
        if executor and s.ros:
            s.env["MAGLEV_EXECUTOR"] = executor
        if rt_priority and s.name in REALTIME_PROCESSES:
            s.env["MAGLEV_RT_PRIORITY"] = str(rt_priority)
            s.env.update(SINGLE_THREADED_MATH)
    names = {s.name for s in specs}
    hardware = "driver" if "driver" in names else "sim"
    members = [hardware, "estimator", "controller"] if compose == "all" else ["estimator", "controller"]
    if compose == "separate":
        return specs
    if not set(members) <= names:
        raise ValueError(f"compose = {compose!r}: needs the nodes {members} "
                         f"(the graph has {sorted(names)})")
    hosted = [next(s for s in specs if s.name == n) for n in members]
    args = list(members)
    for s in hosted:
        if s.params_file is not None:
            args += ["--params", f"{s.name}={s.params_file}"]
        params = dict(s.parameters)
        if s.use_sim_time:  # node-local: the sim of ``all`` keeps the system clock
            params.setdefault("use_sim_time", True)
        for key, value in params.items():
            args += ["--param", f"{s.name}:{key}:={_ros_value(value)}"]
    args.append("--direct")
    if executor:
        args += ["--executor", executor]
    name = "rig" if compose == "all" else "estimator_controller"
    composed = NodeSpec(name, "maglev_bringup", "composed", args=args, env=dict(hosted[0].env),
                        multi_node=True)
    out = []
    for s in specs:
        if s.name == members[0]:
            out.append(composed)
        elif s.name not in members:
            out.append(s)
    return out


def rig_graph(board_address: str | None = None, board_port: int | None = None,
              record: bool = False, bag_dir: str | None = None, root: Path | None = None,
              config_dir: Path | None = None, compose: str = "separate", executor: str = "",
              rt_priority: int = 0) -> list[NodeSpec]:
    """The processes of the real rig: ``driver`` (to the board of ``config/driver.yaml``,
    or ``board_address``/``board_port``), ``estimator``, ``controller`` [, ``recorder``];
    ``compose``/``executor``/``rt_priority`` as :func:`compose_specs` (``all``: driver,
    estimator and controller in one process, the loop run by the driver's receive)."""
    root = repo_root() if root is None else Path(root)
    dparams: dict[str, Any] = {}
    if board_address:
        dparams["board_address"] = board_address
    if board_port is not None:
        dparams["board_port"] = int(board_port)
    specs = [NodeSpec("driver", "maglev_driver", "driver", _params_file(root, config_dir, "driver"),
                      parameters=dparams)]
    for spec in sim_graph("realtime", "sim", record, bag_dir, root, config_dir):
        if spec.name == "estimator":
            # the real rig: steady Hall voltages as calibrated in the plant file
            spec.parameters.pop("hall_steady", None)
        if spec.name != "sim":
            specs.append(spec)
    return compose_specs(specs, compose, executor, rt_priority)


def free_udp_ports(n: int = 2) -> list:
    """``n`` distinct free UDP ports on the loopback (bound, read, released): the
    board emulator and the driver of one simulated rig, so rigs side by side do not clash."""
    import socket

    socks, ports = [], []
    try:
        for _ in range(n):
            sk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sk.bind(("127.0.0.1", 0))
            socks.append(sk)
            ports.append(sk.getsockname()[1])
    finally:
        for sk in socks:
            sk.close()
    return ports


# ----------------------------------------------------------------------------
# the simulator's deadline counters


#: integer counters of the sim's ``/diagnostics`` (maglev_sim.sim_node)
SIM_COUNTERS = ("seq", "missing_commands", "late_commands", "overruns")
#: real time: its latency histogram's figures (µs) and counts
SIM_LATENCY = ("latency_samples", "late_answers", "latency_p50_us", "latency_p99_us", "latency_max_us",
               "wake_samples", "wake_p50_us", "wake_p99_us", "wake_max_us",
               "work_samples", "work_p50_us", "work_p99_us", "work_max_us", "skipped_ticks")


def sim_counters(values: Mapping[str, str]) -> dict[str, float] | None:
    """The deadline counters of one sim ``/diagnostics`` status (its key/value strings):
    :data:`SIM_COUNTERS` as ints, :data:`SIM_LATENCY` as floats when present; None when a
    counter is missing or not a number."""
    try:
        out: dict[str, float] = {k: int(values[k]) for k in SIM_COUNTERS}
    except (KeyError, ValueError):
        return None
    for k in SIM_LATENCY:
        if k in values:
            out[k] = float(values[k])
    return out


def statistics_reset_seq(answer) -> int | None:
    """The seq in ``sim/reset_statistics``' answer ``(success, message)`` ("... reset at seq
    N ..."): a status of a later seq counts from the reset on. None if it failed or names none."""
    if answer is None or not answer[0]:
        return None
    words = str(answer[1]).split()
    try:
        return int(words[words.index("seq") + 1])
    except (ValueError, IndexError):
        return None


def on_time_fraction(start: Mapping[str, float] | None, end: Mapping[str, float]) -> float:
    """Commands on time between two :func:`sim_counters` readings: answered before the next
    tick by the sim's latency histogram when it has one (real time; a command held over is
    never on time, one that came after its period neither, also when the chain ran in the
    sim's own thread), else ``1 - missing / ticks``. A deadline the sim skipped after an
    overrun (``skipped_ticks``: it never catches up) is a period without a command in time:
    it counts as a tick that was not on time."""
    start = start or {}
    ticks = end["seq"] - start.get("seq", 0)
    if ticks <= 0:
        return math.nan
    ticks += end.get("skipped_ticks", 0.0) - start.get("skipped_ticks", 0.0)
    if "late_answers" in end and "latency_samples" in end:
        answered = end["latency_samples"] - start.get("latency_samples", 0.0)
        late = end["late_answers"] - start.get("late_answers", 0.0)
        return (answered - late) / ticks
    return 1.0 - (end["missing_commands"] - start.get("missing_commands", 0)) / ticks


# ----------------------------------------------------------------------------
# scheduling


def realtime_priorities(specs: Iterable[NodeSpec]) -> dict[str, int]:
    """The SCHED_FIFO priority of each NodeSpec of ``specs`` that takes one as it ships, by
    name: the ``MAGLEV_RT_PRIORITY`` that :func:`compose_specs` put in its environment (the
    processes of :data:`REALTIME_PROCESSES`, composed or not)."""
    from maglev_ros.run import RT_PRIORITY_ENV

    return {s.name: int(s.env[RT_PRIORITY_ENV]) for s in specs
            if int(s.env.get(RT_PRIORITY_ENV) or 0) > 0}


def set_realtime(pid: int, priority: int) -> int:
    """SCHED_FIFO ``priority`` for every thread of a running process that is not at a
    real-time policy yet (one that took its own, e.g. a relay below the control path,
    keeps it); returns the threads changed."""
    done = 0
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return 0
    for tid in tids:
        try:
            if os.sched_getscheduler(int(tid)) in (os.SCHED_FIFO, os.SCHED_RR):
                continue
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(int(priority)))
            done += 1
        except OSError:
            pass
    return done


def realtime_allowed() -> bool:
    """Whether this process may give SCHED_FIFO (root, or an RLIMIT_RTPRIO above 0)."""
    import resource

    try:
        if os.sched_get_priority_max(os.SCHED_FIFO) <= 0:
            return False
    except OSError:
        return False
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] > 0


# ----------------------------------------------------------------------------
# the process group of one child

_libc = None


def _set_pdeathsig() -> None:  # runs in the child between fork and exec
    global _libc
    try:
        # a clean signal state: started from a background job (``cmd &`` without job
        # control, nohup) this process ignores SIGINT, and an ignored signal is inherited
        # across exec: the child would then never see the SIGINT of Graph.stop
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_SETMASK, [])
    except Exception:  # noqa: BLE001 - best effort, never block the exec
        pass
    try:
        if _libc is None:
            _libc = ctypes.CDLL(None, use_errno=True)
        _libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort, never block the exec
        pass


def _group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid``."""
    out = []
    try:
        entries = os.listdir("/proc")
    except OSError:
        return out
    for name in entries:
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                stat = f.read().decode(errors="replace")
        except OSError:
            continue
        fields = stat.rpartition(")")[2].split()
        if len(fields) >= 3 and int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(name))
    return out


class Child:
    """One started process (leader of its own process group), output to a log file."""

    def __init__(self, spec: NodeSpec, argv: list[str], env: Mapping[str, str], log_path: Path | None,
                 cwd: Path | None, pdeathsig: bool = True):
        self.spec = spec
        self.name = spec.name
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb") if log_path is not None else None
        self.popen = subprocess.Popen(
            argv, env=dict(env), cwd=str(cwd) if cwd else None, stdin=subprocess.DEVNULL,
            stdout=self._log if self._log else None, stderr=subprocess.STDOUT if self._log else None,
            start_new_session=True, preexec_fn=_set_pdeathsig if pdeathsig else None)
        self.pid = self.popen.pid
        self.pgid = self.pid
        self.started = time.monotonic()

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def members(self) -> list[int]:
        return _group_members(self.pgid)

    def signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.pgid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def output(self, tail: int | None = None) -> str:
        if self.log_path is None:
            return ""
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        if tail is not None:
            text = "\n".join(text.splitlines()[-tail:])
        return text

    def close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


class Graph:
    """The processes of one rig (see the module docstring)."""

    def __init__(self, specs: Sequence[NodeSpec], namespace: str = "", env: Mapping[str, str] | None = None,
                 log_dir: Path | str | None = None, root: Path | None = None, cwd: Path | None = None,
                 sigint_timeout: float = 5.0, sigterm_timeout: float = 3.0, sigkill_timeout: float = 3.0,
                 pdeathsig: bool = True, clean_shm: bool = True):
        self.specs = list(specs)
        self.namespace = validate_namespace(namespace)
        self.env = dict(os.environ if env is None else env)
        self.root = repo_root() if root is None else Path(root)
        self.cwd = Path(cwd) if cwd else None
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.timeouts = (sigint_timeout, sigterm_timeout, sigkill_timeout)
        self.pdeathsig = pdeathsig
        self.clean_shm = clean_shm
        self.children: list[Child] = []
        self.exit_codes: dict[str, int] = {}
        self.shm_removed: list[str] = []
        self._lock = threading.Lock()
        self._stopped = False
        self._atexit = False

    # -- lifecycle ---------------------------------------------------------------
    def commands(self) -> list[list[str]]:
        """The argv of every process (without starting anything)."""
        return [s.command(self.root, self.namespace) for s in self.specs]

    def start(self) -> "Graph":
        """Start every process in order; on a failure stop what started and raise GraphError."""
        if not self._atexit:
            atexit.register(self.stop)
            self._atexit = True
        if self.clean_shm:
            self.shm_removed += clean_stale_shm()
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        try:
            for spec in self.specs:
                argv = spec.command(self.root, self.namespace)
                log = self.log_dir / f"{spec.name}.log" if self.log_dir is not None else None
                env = {**self.env, **spec.env}
                with self._lock:
                    self.children.append(Child(spec, argv, env, log, self.cwd, self.pdeathsig))
        except BaseException:
            self.stop()
            raise
        return self

    def check(self) -> list[Child]:
        """Children that have exited (not yet reported as stopped by :meth:`stop`)."""
        return [c for c in self.children if c.returncode is not None]

    def describe_exit(self, child: Child, tail: int = 20) -> str:
        text = child.output(tail)
        where = f" (log {child.log_path})" if child.log_path else ""
        return (f"{child.name} exited with status {child.returncode}{where}"
                + (":\n" + text if text else ""))

    def stop(self) -> dict[str, int]:
        """Stop every child (reverse order): SIGINT to its group, wait, SIGTERM, SIGKILL; reap.

        Returns the exit status of every child by name. Idempotent.
        """
        with self._lock:
            children = list(self.children)
            if self._stopped and all(c.name in self.exit_codes for c in children):
                return dict(self.exit_codes)
            self._stopped = True
        int_t, term_t, kill_t = self.timeouts
        pending = [c for c in reversed(children) if c.name not in self.exit_codes]
        for sig, timeout in ((signal.SIGINT, int_t), (signal.SIGTERM, term_t), (signal.SIGKILL, kill_t)):
            alive = [c for c in pending if c.members() or c.returncode is None]
            if not alive:
                break
            for c in alive:
                c.signal_group(sig)
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                alive = [c for c in alive if c.returncode is None or c.members()]
                if not alive:
                    break
                time.sleep(0.02)
        for c in pending:
            try:
                code = c.popen.wait(timeout=kill_t)
            except subprocess.TimeoutExpired:  # unkillable (D state): report, do not hang
                code = -int(signal.SIGKILL)
            self.exit_codes[c.name] = code
            c.close_log()
        if self.clean_shm:
            self.shm_removed += clean_stale_shm()
        return dict(self.exit_codes)

    def __enter__(self) -> "Graph":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def promote(self) -> int:
        """SCHED_FIFO for every thread of the children that take it as they ship, each at
        its own priority (:func:`realtime_priorities`), once the graph runs: this catches
        the threads a process started before it promoted itself. The recorder and the
        console stay at normal priority. Returns the number of threads changed (0 when
        not permitted)."""
        priority = realtime_priorities([c.spec for c in self.children])
        return sum(set_realtime(pid, priority[c.name]) for c in self.children
                   if c.name in priority for pid in c.members())

    def pids(self) -> list[int]:
        """Pids of every live process of every child's group."""
        out = []
        for c in self.children:
            out += c.members()
        return out

    def child(self, name: str) -> Child:
        for c in self.children:
            if c.name == name:
                return c
        raise KeyError(name)


# ----------------------------------------------------------------------------
# Fast DDS shared memory

_SHM_DIR = Path("/dev/shm")
_SEGMENT_RE = re.compile(r"^fastrtps_[0-9a-f]{16}$")
_PORT_RE = re.compile(r"^fastrtps_port\d{1,5}$")
_FASTDDS_RE = re.compile(r"^(fastrtps|fastdds)_")


def _open_shm_paths(strict: bool = False) -> set[str] | None:
    """Every /dev/shm path open or mapped by a visible process.

    A process whose ``maps``/``fd`` cannot be read (another user's, or a
    protected init) is skipped, its segments then rest on the lock test alone;
    with ``strict`` the answer is None instead (nothing can be proven unused).
    """
    used: set[str] = set()
    me = os.getpid()
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        pid = int(name)
        base = f"/proc/{name}"
        try:
            with open(f"{base}/maps", "r", errors="replace") as f:
                for line in f:
                    idx = line.find("/dev/shm/")
                    if idx >= 0:
                        used.add(line[idx:].strip().removesuffix(" (deleted)"))
            for fd in os.listdir(f"{base}/fd"):
                try:
                    target = os.readlink(f"{base}/fd/{fd}")
                except OSError:
                    continue
                if target.startswith("/dev/shm/"):
                    used.add(target)
        except FileNotFoundError:
            continue  # exited meanwhile
        except PermissionError:
            if strict and pid != me:
                return None
        except OSError:
            continue
    return used


def clean_stale_shm(shm_dir: Path = _SHM_DIR, min_age: float = 10.0, strict: bool = False,
                    dry_run: bool = False) -> list[str]:
    """Remove the Fast DDS shared-memory file sets nobody uses (see the module docstring).

    Returns the removed paths (``dry_run``: the paths it would remove). Never raises.
    """
    removed: list[str] = []
    try:
        names = set(os.listdir(shm_dir))
    except OSError:
        return removed
    candidates = [n for n in names if _SEGMENT_RE.match(n) or _PORT_RE.match(n)]
    if not candidates:
        return removed
    used = _open_shm_paths(strict)
    if used is None:
        return removed
    uid = os.geteuid()
    now = time.time()
    for name in sorted(candidates):
        files = [name]
        locks = [n for n in (name + "_el", name + "_sl") if n in names]
        files += locks
        if _PORT_RE.match(name) and f"sem.{name}_mutex" in names:
            files.append(f"sem.{name}_mutex")
        if not locks:
            continue  # without a lock file there is no proof
        paths = [shm_dir / f for f in files]
        try:
            stats = [p.lstat() for p in paths]
        except OSError:
            continue
        if any(s.st_uid != uid or now - s.st_mtime < min_age for s in stats):
            continue
        if any(str(p) in used for p in paths):
            continue
        held: list[int] = []
        try:
            for lock in locks:
                fd = os.open(shm_dir / lock, os.O_RDWR)
                held.append(fd)
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            for fd in held:
                os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.ENOENT, errno.EACCES):
                pass
            continue
        try:
            for p in paths:
                try:
                    if not dry_run:
                        p.unlink()
                    removed.append(str(p))
                except OSError:
                    pass
        finally:
            for fd in held:
                os.close(fd)
    return removed


# ----------------------------------------------------------------------------
# the client node


def _sim_period() -> float:
    """``period`` of config/sim.yaml (the sim node's sample period), default 1 ms."""
    try:
        from maglev_model.params import config_path, load_ros_parameters

        return float(load_ros_parameters(config_path("sim.yaml", "maglev_sim")).get("period", 1.0e-3))
    except Exception:  # noqa: BLE001
        return 1.0e-3

_CLIENT_COUNT = 0


class _Buffer:
    """Growing 2-D float buffer (amortised O(1) append, no per-sample allocation)."""

    def __init__(self, width: int, capacity: int = 16384):
        self.data = np.zeros((capacity, width))
        self.n = 0

    def row(self) -> np.ndarray:
        if self.n == self.data.shape[0]:
            grown = np.zeros((2 * self.data.shape[0], self.data.shape[1]))
            grown[:self.n] = self.data
            self.data = grown
        r = self.data[self.n]
        self.n += 1
        return r

    def array(self) -> np.ndarray:
        return self.data[:self.n].copy()


class RigClient:
    """The rclpy node that drives a running rig (demo, graph tests).

    ``RigClient(namespace="", use_sim_time=True)`` creates its own context
    (``rclpy.init`` on a private context, so it coexists with other nodes in
    the process), a node ``maglev_client``, subscriptions to ``ground_truth``,
    ``controller_status`` and ``move_progress``, service clients, and a
    spinning thread. :meth:`close` tears all of it down (idempotent; also the
    context manager's exit). ``truth=False``, ``estimates=False``: no per-sample
    subscription (a measuring client that must not load the graph); ``rt_priority``:
    its spinning thread at that SCHED_FIFO priority (below the graph's, so that its own
    wake-ups do not delay what it waits for).

    Ground truth rows: ``[t, seq, state(11), force(3), pole_contact, on_support, stamp]``,
    ``t`` the sim time of the sample: its header stamp in lockstep (the sim's
    clock), ``seq * period`` in real time (the stamps are then wall-clock
    times; ``sim/inject_disturbance`` takes sim time).
    """

    #: the ground-truth row (``maglev_sim.truth_tap``'s layout, the board emulator's too)
    GT_WIDTH = TRUTH_COLUMNS

    #: entries of the /diagnostics history kept per status name
    DIAG_HISTORY = 4096

    def __init__(self, namespace: str = "", use_sim_time: bool = True, name: str = "maglev_client",
                 period: float | None = None, estimates: bool = True, truth: bool = True,
                 rt_priority: int = 0):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from maglev_msgs.msg import ControllerStatus, GroundTruth, MoveProgress, StateEstimate
        from maglev_msgs.srv import InjectDisturbance, Move, SetMode
        from rcl_interfaces.srv import SetParameters
        from std_srvs.srv import Trigger

        global _CLIENT_COUNT
        _CLIENT_COUNT += 1
        self._rclpy = rclpy
        self.namespace = validate_namespace(namespace)
        self.context = Context()
        rclpy.init(context=self.context,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        ns = "/" + self.namespace if self.namespace else "/"
        args = ["--ros-args", "-r", f"/clock:=/{self.namespace}/clock"] if self.namespace else None
        self.node = rclpy.create_node(
            f"{name}_{os.getpid()}_{_CLIENT_COUNT}", namespace=ns, context=self.context,
            cli_args=args,
            parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, bool(use_sim_time))])
        self.use_sim_time = use_sim_time
        self.period = float(period) if period else _sim_period()
        from maglev_ros.qos import STATUS  # the nodes' profile

        self._gt_lock = threading.Lock()
        self._gt = _Buffer(self.GT_WIDTH)
        self._status = _Buffer(4)  # t, seq, mode, move_active
        self._est = _Buffer(12)  # t, seq, state(9), stamp
        self._progress: list[tuple[float, Any]] = []
        self.rt_priority = int(rt_priority)
        self.last_status = None
        self.last_progress = None
        #: ``(monotonic time, mode)`` each time the controller's mode changed
        self.modes: list[tuple[float, int]] = []
        #: ``(stamp, mode_name, faults)`` each time the controller's mode or fault list changed
        self.fault_log: list[tuple[float, str, tuple[str, ...]]] = []
        # deep reader queue: the client is not in the lockstep loop and may lag behind
        from rclpy.qos import QoSProfile

        deep = QoSProfile(history=STATUS.history, depth=5000, reliability=STATUS.reliability,
                          durability=STATUS.durability)
        if truth:
            self.node.create_subscription(GroundTruth, "ground_truth", self._on_truth, deep)
        self.node.create_subscription(ControllerStatus, "controller_status", self._on_status, STATUS)
        if estimates:  # 1 kHz: a real-time client leaves it to the recorder
            self.node.create_subscription(StateEstimate, "state_estimate", self._on_estimate, deep)
        self.node.create_subscription(MoveProgress, "move_progress", self._on_progress, STATUS)
        from diagnostic_msgs.msg import DiagnosticArray

        #: latest /diagnostics status of this rig's nodes, by name (``<fq node>: <what>``)
        self.diagnostics: dict[str, dict[str, str]] = {}
        #: ... its level and message, and the history of its values with their arrival
        #: (``time.monotonic()``)
        self.diag_messages: dict[str, tuple[int, str]] = {}
        self.diag_history: dict[str, list[tuple[float, dict[str, str]]]] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, STATUS)
        self.types = {"SetMode": SetMode, "Move": Move, "InjectDisturbance": InjectDisturbance,
                      "Trigger": Trigger, "ControllerStatus": ControllerStatus,
                      "SetParameters": SetParameters}
        self.clients = {
            "set_mode": self.node.create_client(SetMode, "controller/set_mode"),
            "move": self.node.create_client(Move, "controller/move"),
            "cancel_move": self.node.create_client(Trigger, "controller/cancel_move"),
            "inject_disturbance": self.node.create_client(InjectDisturbance, "sim/inject_disturbance"),
            "reset": self.node.create_client(Trigger, "sim/reset"),
            "reset_statistics": self.node.create_client(Trigger, "sim/reset_statistics"),
            "sim_set_parameters": self.node.create_client(SetParameters, "sim/set_parameters"),
            "driver_reenable": self.node.create_client(Trigger, "driver/reenable"),
        }
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="rig-client", daemon=True)
        self._thread.start()
        self._closed = False

    # -- spinning ----------------------------------------------------------------
    def _spin(self) -> None:
        if self.rt_priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            except OSError:
                pass      # not permitted: normal scheduling
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                if self._stop.is_set() or not self.context.ok():
                    break
                raise

    def close(self) -> None:
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self._stop.set()
        self._thread.join(timeout=5.0)
        try:
            self.executor.remove_node(self.node)
            self.executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "RigClient":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- callbacks ---------------------------------------------------------------
    @staticmethod
    def _stamp(header) -> float:
        return stamp_seconds(header.stamp)

    def _on_truth(self, msg) -> None:
        with self._gt_lock:
            r = self._gt.row()
            stamp = self._stamp(msg.header)
            r[0] = stamp if self.use_sim_time else msg.seq * self.period
            r[18] = stamp
            r[1] = msg.seq
            r[2:13] = msg.state
            r[13:16] = msg.disturbance_force
            r[16] = msg.pole_contact
            r[17] = msg.on_support

    def _on_estimate(self, msg) -> None:
        with self._gt_lock:
            r = self._est.row()
            r[0] = self._stamp(msg.header) if self.use_sim_time else msg.seq * self.period
            r[1] = msg.seq
            r[2:11] = msg.state
            r[11] = self._stamp(msg.header)

    def _on_status(self, msg) -> None:
        faults = tuple(msg.faults)
        if not self.fault_log or self.fault_log[-1][1:] != (msg.mode_name, faults):
            self.fault_log.append((self._stamp(msg.header), msg.mode_name, faults))
        self.last_status = msg
        if not self.modes or self.modes[-1][1] != msg.mode:
            self.modes.append((time.monotonic(), int(msg.mode)))
        with self._gt_lock:
            r = self._status.row()
            r[0] = self._stamp(msg.header) if self.use_sim_time else msg.seq * self.period
            r[1] = msg.seq
            r[2] = msg.mode
            r[3] = msg.move_active

    def _on_diagnostics(self, msg) -> None:
        prefix = f"/{self.namespace}/" if self.namespace else "/"
        for st in msg.status:
            node = st.name.partition(":")[0]
            if node.startswith(prefix) and "/" not in node[len(prefix):]:
                values = {kv.key: kv.value for kv in st.values}
                values["_message"] = st.message
                self.diagnostics[st.name] = values
                level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
                self.diag_messages[st.name] = (int(level), st.message)
                hist = self.diag_history.setdefault(st.name, [])
                hist.append((time.monotonic(), values))
                if len(hist) > self.DIAG_HISTORY:
                    del hist[:self.DIAG_HISTORY // 2]

    def diag(self, name_part: str) -> dict[str, str]:
        """The latest values of the first status whose name contains ``name_part`` ({} before one)."""
        for name, values in list(self.diagnostics.items()):
            if name_part in name:
                return values
        return {}

    def diag_series(self, name_part: str) -> list[tuple[float, dict[str, str]]]:
        """``(arrival, values)`` of that status, oldest first (the latest :data:`DIAG_HISTORY` at most)."""
        for name, hist in list(self.diag_history.items()):
            if name_part in name:
                return list(hist)
        return []

    def sim_counters(self) -> dict[str, int] | None:
        """The simulator's deadline counters (its latest ``/diagnostics``): ``seq`` (ticks),
        ``missing_commands``, ``late_commands``, ``overruns``; None before the first report."""
        for name, values in list(self.diagnostics.items()):
            if name.endswith(": simulator"):
                return sim_counters(values)
        return None

    def _on_progress(self, msg) -> None:
        self.last_progress = msg
        self._progress.append((self._stamp(msg.header), msg))

    # -- data --------------------------------------------------------------------
    def progress_reports(self) -> list:
        """``move_progress`` received so far, as ``(t, msg)`` pairs on the time base of
        :meth:`truth` (the stamp with sim time; in real time the stamp is the sample's wall
        clock, mapped to ``seq * period`` through the ground truth of the same stamp)."""
        reports = list(self._progress)
        if self.use_sim_time or not reports:
            return reports
        times = self.sample_times(np.array([stamp for stamp, _ in reports]))
        return [(float(t), msg) for t, (_, msg) in zip(times, reports)]

    def sample_time(self, stamp: float) -> float:
        """Real time: the ``seq * period`` time of the sample stamped ``stamp`` (s);
        :meth:`sample_times` of one stamp."""
        return float(self.sample_times(np.array([float(stamp)]))[0])

    def sample_times(self, stamps: np.ndarray) -> np.ndarray:
        """Real time: the ``seq * period`` times of the samples stamped ``stamps`` (s, an
        array; each the nearest ground-truth stamp's, extrapolated by wall time past the
        last one). Without a ground truth on the graph (the board emulator's rig has none)
        the estimates' stamps and ``seq * period`` serve (the sample's own seq: the mapping
        is exact). One copy of the history for all of them: a copy per stamp held the
        client's interpreter for seconds after a move."""
        stamps = np.asarray(stamps, dtype=float)
        gt = self.truth()
        if gt.shape[0]:
            known, t = gt[:, 18], gt[:, 0]
        else:
            est = self.estimates()
            if est.shape[0] == 0:
                return np.full(stamps.shape, np.nan)
            known, t = est[:, 11], est[:, 0]
        if known.size > 1:
            i = np.clip(np.searchsorted(known, stamps), 1, known.size - 1)
            j = np.where(np.abs(known[i] - stamps) <= np.abs(known[i - 1] - stamps), i, i - 1)
        else:
            j = np.zeros(stamps.shape, dtype=int)
        return t[j] + (stamps - known[j])

    def truth(self) -> np.ndarray:
        """Ground truth received so far, rows ``[t, seq, state(11), force(3), pole, support]``."""
        with self._gt_lock:
            return self._gt.array()

    def status_history(self) -> np.ndarray:
        """Rows ``[t, seq, mode, move_active]`` of ``controller_status``."""
        with self._gt_lock:
            return self._status.array()

    def progress_history(self) -> list:
        return list(self._progress)

    def estimates(self) -> np.ndarray:
        """Rows ``[t, seq, state(9), stamp]`` of ``state_estimate``."""
        with self._gt_lock:
            return self._est.array()

    def truth_count(self) -> int:
        return self._gt.n

    def estimate_count(self) -> int:
        return self._est.n

    def latest_seq(self) -> int:
        """Largest sample seq seen on ground_truth or state_estimate (0 before any)."""
        with self._gt_lock:
            a = int(self._gt.data[self._gt.n - 1, 1]) if self._gt.n else 0
            b = int(self._est.data[self._est.n - 1, 1]) if self._est.n else 0
        return max(a, b)

    def sim_time(self) -> float:
        """Time of the latest ground truth sample recorded (s), nan before the first."""
        with self._gt_lock:
            return float(self._gt.data[self._gt.n - 1, 0]) if self._gt.n else math.nan

    def now(self) -> float:
        """The rig's present time (s) on the :meth:`truth` time base, however far the
        recording lags behind: with sim time the node clock (``/clock``: a small
        message, never queued behind the ground truth); in real time the wall clock
        minus the offset between a ground truth's stamp and its ``seq * period``.
        At least :meth:`sim_time`; nan before the first ground truth."""
        with self._gt_lock:
            if not self._gt.n:
                return math.nan
            t_last, stamp_last = float(self._gt.data[self._gt.n - 1, 0]), float(self._gt.data[self._gt.n - 1, 18])
        if self.use_sim_time:
            now = self.node.get_clock().now().nanoseconds * 1e-9
        else:
            now = time.time() - (stamp_last - t_last)
        return max(now, t_last)

    # -- waiting -----------------------------------------------------------------
    def wait_for(self, predicate, timeout: float, poll: float = 0.01) -> bool:
        """Wait (wall clock) until ``predicate()`` is true."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(poll)
        return bool(predicate())

    def wait_for_services(self, names: Iterable[str], timeout: float) -> list[str]:
        """Wait for the named services; returns those still missing."""
        deadline = time.monotonic() + timeout
        missing = list(names)
        while missing and time.monotonic() < deadline:
            missing = [n for n in missing if not self.clients[n].service_is_ready()]
            if missing:
                time.sleep(0.05)
        return missing

    def wait_for_truth(self, timeout: float) -> bool:
        return self.wait_for(lambda: self._gt.n > 0, timeout)

    def wait_until(self, t_sim: float, timeout: float) -> bool:
        """Wait until the ground truth reaches sim time ``t_sim`` (wall-clock ``timeout``)."""
        return self.wait_for(lambda: self.sim_time() >= t_sim - 1e-9, timeout)

    def call(self, name: str, request, timeout: float = 10.0):
        """Call a service and wait for its response (None on time-out)."""
        client = self.clients[name]
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            return None
        return future.result()

    # -- requests ----------------------------------------------------------------
    def set_mode(self, request: str, law: str = "", timeout: float = 10.0):
        """``request`` one of levitate, land, estop, reset."""
        SetMode = self.types["SetMode"]
        codes = {"levitate": SetMode.Request.REQUEST_LEVITATE, "land": SetMode.Request.REQUEST_LAND,
                 "estop": SetMode.Request.REQUEST_ESTOP, "reset": SetMode.Request.REQUEST_RESET}
        req = SetMode.Request(request=codes[request], levitation_law=law)
        return self.call("set_mode", req, timeout)

    def move(self, distance_y: float, distance_z: float, max_speed: float, period: float = 0.0,
             timeout: float = 10.0):
        Move = self.types["Move"]
        req = Move.Request(distance_y=float(distance_y), distance_z=float(distance_z),
                           max_speed=float(max_speed), period=float(period))
        return self.call("move", req, timeout)

    def inject(self, force: Sequence[float], start_time: float, duration: float,
               kind: str = "impulse", timeout: float = 10.0):
        InjectDisturbance = self.types["InjectDisturbance"]
        codes = {"impulse": InjectDisturbance.Request.KIND_IMPULSE,
                 "step": InjectDisturbance.Request.KIND_STEP,
                 "clear": InjectDisturbance.Request.KIND_CLEAR}
        req = InjectDisturbance.Request(kind=codes[kind], force=[float(f) for f in force],
                                        start_time=float(start_time), duration=float(duration))
        return self.call("inject_disturbance", req, timeout)

    def trigger(self, name: str, timeout: float = 10.0) -> tuple[bool, str] | None:
        """Call a std_srvs/Trigger service of :attr:`clients`; ``(success, message)``, None on time-out."""
        res = self.call(name, self.types["Trigger"].Request(), timeout)
        return None if res is None else (bool(res.success), str(res.message))

    def set_sim_parameter(self, name: str, value: Any, timeout: float = 10.0) -> tuple[bool, str] | None:
        """Set one parameter of the ``sim`` node; ``(successful, reason)``, None on time-out."""
        from rclpy.parameter import Parameter

        req = self.types["SetParameters"].Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        res = self.call("sim_set_parameters", req, timeout)
        if res is None:
            return None
        return bool(res.results[0].successful), str(res.results[0].reason)

    def mode(self) -> int | None:
        return None if self.last_status is None else int(self.last_status.mode)

    def wait_for_mode(self, modes: int | Sequence[int], timeout: float) -> bool:
        wanted = {modes} if isinstance(modes, int) else set(modes)
        return self.wait_for(lambda: self.mode() in wanted, timeout)

