"""Shared pieces of the benchmarks: machine description, /proc readings,
statistics, Fast DDS transport profiles, child processes that are always reaped."""

from __future__ import annotations

import json
import math
import os

import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from maglev_bringup.graph import realtime_allowed, set_realtime  # noqa: F401 - re-exported
from maglev_model.validation import check_choice

# ----------------------------------------------------------------------------
# machine


def machine() -> dict:
    """What the numbers were measured on (named in the markdown table)."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_kb = 0
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem_kb = int(line.split()[1])
    except OSError:
        pass
    return {
        "hostname": platform.node(),
        "cpu": model,
        "cores": os.cpu_count(),
        "memory_gb": round(mem_kb / 1048576, 1),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "rmw": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
        "load_average": list(os.getloadavg()),
    }


def load_average() -> float:
    return round(os.getloadavg()[0], 2)


# ----------------------------------------------------------------------------
# /proc


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of ``pid`` (s), None when gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rpartition(")")[2].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_bytes(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return None


class CpuMeter:
    """CPU fraction (1.0 = one core) of a set of named pids between start() and stop()."""

    def __init__(self, pids: Mapping[str, int]):
        self.pids = dict(pids)
        self.t0 = 0.0
        self.c0: dict[str, float | None] = {}

    def start(self) -> "CpuMeter":
        self.t0 = time.monotonic()
        self.c0 = {n: cpu_seconds(p) for n, p in self.pids.items()}
        return self

    def stop(self) -> dict[str, float | None]:
        wall = max(1e-9, time.monotonic() - self.t0)
        out = {}
        for n, p in self.pids.items():
            c1 = cpu_seconds(p)
            c0 = self.c0.get(n)
            out[n] = None if c0 is None or c1 is None else round((c1 - c0) / wall, 3)
        return out


# ----------------------------------------------------------------------------
# statistics


def percentile(values: Sequence[float], q: float) -> float:
    vals = sorted(v for v in values if v is not None and not math.isnan(v))
    if not vals:
        return float("nan")
    pos = q / 100.0 * (len(vals) - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, len(vals) - 1)
    return float(vals[lo] + (vals[hi] - vals[lo]) * (pos - lo))


def median(values: Iterable[float]) -> float:
    return percentile(list(values), 50.0)


def finite(value):
    """JSON-safe: NaN/inf -> None, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


# ----------------------------------------------------------------------------
# Fast DDS transports
#
# rmw_fastrtps (Jazzy) replaces the transports of a profile when rcl's discovery range
# (ROS_AUTOMATIC_DISCOVERY_RANGE) is LOCALHOST, the range this workspace runs with: it
# adds shared memory and a UDPv4 transport probing 32 participants, and discovers by
# unicast to 127.0.0.1 only. A profile that chooses the transports is therefore given
# with the range SYSTEM_DEFAULT (rmw then leaves the participant to the profile), and
# carries LOCALHOST's discovery itself: shared memory reaches only this host; the UDPv4
# profile has no multicast locator (a unicast metatraffic locator stops Fast DDS from
# adding its default one), 127.0.0.1 as its only initial peer and 32 participants probed.

_PROFILE_HEAD = ('<?xml version="1.0" encoding="UTF-8" ?>\n'
                 '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n')

#: rcl's discovery range variable, and the range under which a profile's transports hold
RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"
PROFILE_RANGE = "SYSTEM_DEFAULT"
#: the variables Fast DDS 2.x reads its XML profiles from
PROFILE_ENVS = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")

TRANSPORT_PROFILES = {
    # only shared memory (discovery too): no UDP sockets at all
    "shm": """  <transport_descriptors>
    <transport_descriptor>
      <transport_id>maglev_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="maglev_shm" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>maglev_shm</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
""",
    # only UDPv4, discovery by unicast on this host
    "udp": """  <transport_descriptors>
    <transport_descriptor>
      <transport_id>maglev_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="maglev_udp" is_default_profile="true">
    <rtps>
      <builtin>
        <metatrafficUnicastLocatorList><locator><udpv4/></locator></metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
      </builtin>
      <userTransports><transport_id>maglev_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
""",
}

TRANSPORTS = ("default", "shm", "udp")
PUBLICATION_MODES = ("default", "SYNCHRONOUS", "ASYNCHRONOUS")

_profile_dir: Path | None = None


def profile_file(transport: str) -> Path | None:
    """A Fast DDS XML profile file for ``transport`` (None for the default: rmw_fastrtps's
    LOCALHOST transports, shared memory between processes of one host plus UDPv4)."""
    global _profile_dir
    if check_choice("transport", transport, TRANSPORTS) == "default":
        return None
    if _profile_dir is None:
        _profile_dir = Path(tempfile.mkdtemp(prefix="maglev-bench-dds-"))
    path = _profile_dir / f"fastdds_{transport}.xml"
    if not path.exists():
        path.write_text(_PROFILE_HEAD + TRANSPORT_PROFILES[transport] + "</profiles>\n")
    return path


def dds_env(base: Mapping[str, str] | None = None, transport: str = "default",
            publication_mode: str = "default") -> dict[str, str]:
    """The environment of a child with the given Fast DDS transport and publication mode
    (a transport other than ``default`` with the discovery range :data:`PROFILE_RANGE`,
    so that rmw_fastrtps keeps the profile's transports)."""
    env = dict(os.environ if base is None else base)
    for key in PROFILE_ENVS:
        env.pop(key, None)
    path = profile_file(transport)
    if path is not None:
        for key in PROFILE_ENVS:
            env[key] = str(path)
        env[RANGE_ENV] = PROFILE_RANGE
    env.pop("RMW_FASTRTPS_PUBLICATION_MODE", None)
    if publication_mode != "default":
        env["RMW_FASTRTPS_PUBLICATION_MODE"] = publication_mode
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


# ----------------------------------------------------------------------------
# child processes


def realtime_preexec(priority: int):
    """A ``preexec_fn`` giving the child (and every thread it will start) SCHED_FIFO ``priority``."""
    def _apply() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        except OSError:
            pass  # no CAP_SYS_NICE: run at normal priority
    return _apply


class Proc:
    """A child in its own process group; :meth:`stop` always reaps it."""

    def __init__(self, argv: Sequence[str], env: Mapping[str, str] | None = None,
                 log: Path | None = None, cwd: str | None = None, rt_priority: int = 0):
        self.argv = list(argv)
        self.rt_priority = int(rt_priority)
        self._log = open(log, "wb") if log is not None else None
        self.log_path = log
        self.popen = subprocess.Popen(
            self.argv, env=dict(env or os.environ), cwd=cwd, stdin=subprocess.DEVNULL,
            stdout=self._log if self._log else subprocess.PIPE,
            stderr=subprocess.STDOUT, start_new_session=True,
            preexec_fn=realtime_preexec(self.rt_priority) if self.rt_priority else None)
        self.pid = self.popen.pid
        self.lines: list[str] = []
        self._reader = None
        if self._log is None:
            self._reader = threading.Thread(target=self._read, daemon=True)
            self._reader.start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for raw in self.popen.stdout:
            self.lines.append(raw.decode(errors="replace").rstrip("\n"))

    def output(self) -> str:
        if self.log_path is not None:
            try:
                return self.log_path.read_text(errors="replace")
            except OSError:
                return ""
        return "\n".join(self.lines)

    def wait_for_line(self, text: str, timeout: float) -> bool:
        """Whether a line containing ``text`` is in the output within ``timeout`` s. A child
        that has exited has no more to say once its output is read to the end (the reader
        thread may still be reading what it wrote last)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in self.output().splitlines()):
                return True
            if self.popen.poll() is not None:
                reader = self._reader
                if reader is None or not reader.is_alive():
                    return any(text in line for line in self.output().splitlines())
                reader.join(max(0.0, deadline - time.monotonic()))
                continue
            time.sleep(0.02)
        return False

    def alive(self) -> bool:
        return self.popen.poll() is None

    def signal(self, sig: int) -> None:
        try:
            os.killpg(self.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def stop(self, timeouts: Sequence[float] = (3.0, 2.0, 2.0)) -> int:
        """SIGINT, wait, SIGTERM, wait, SIGKILL; reap. Returns the exit status."""
        for sig, timeout in zip((signal.SIGINT, signal.SIGTERM, signal.SIGKILL), timeouts):
            if self.popen.poll() is not None:
                break
            self.signal(sig)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                continue
        try:
            code = self.popen.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            code = -9
        if self._reader is not None:
            self._reader.join(1.0)
        if self._log is not None:
            self._log.close()
            self._log = None
        return code

    def wait(self, timeout: float) -> int | None:
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None


class Stress:
    """``processes`` busy loops at normal priority beside the graph (``bench realtime
    --stress``: a loaded machine, reproducible on a quiet one), started on entry and
    always stopped on exit; none for 0."""

    def __init__(self, processes: int = 0):
        self.processes = int(processes)
        self.procs: list[Proc] = []

    def __enter__(self) -> "Stress":
        self.procs = [Proc(python_module("maglev_bench.busy")) for _ in range(self.processes)]
        return self

    def __exit__(self, *exc) -> None:
        for p in self.procs:
            p.stop()
        self.procs = []


def python_module(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def last_json_line(text: str) -> dict | None:
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except ValueError:
                continue
    return None


def unique_ns(prefix: str) -> str:
    unique_ns.counter = getattr(unique_ns, "counter", 0) + 1
    return f"{prefix}{os.getpid()}_{unique_ns.counter}"
