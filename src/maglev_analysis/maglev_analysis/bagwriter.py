"""A rosbag2 writer that splits into files and keeps the bag readable (no rclpy).

One recording is one rosbag2 directory::

    <bag>/metadata.yaml          rewritten (atomically) each time a file closes
    <bag>/<bag>_0.mcap           closed files, each a complete MCAP (or .db3)
    <bag>/<bag>_1.mcap
    <bag>/.open/<bag>_2/...      the file being written (not yet in metadata)

The file being written is closed and a new one started when any of these
holds (0 disables a rule):

- ``split_size``: bytes of message data in the file reach the limit;
- ``split_duration``: the receive-time span of the file reaches the limit (s);
- ``flush_period``: wall time since the file was opened reaches the limit (s)
  and it holds at least one message. This is the crash bound: ``metadata.yaml``
  always lists every closed file, so a process killed without a chance to
  close (SIGKILL, power loss) loses only the open file, i.e. at most the last
  ``flush_period`` seconds (plus what was still queued). The open file's
  complete 1 MiB MCAP chunks can still be recovered with
  :func:`maglev_analysis.bagio.salvage`.

Each file is written by ``rosbags.rosbag2.Writer`` (rosbag2 format version 9)
with the message definition and RIHS01 hash of the type store, and
``metadata.yaml`` lists all files, so ``ros2 bag info``/``play`` and
``rosbags.rosbag2.Reader`` read the directory as one multi-file bag.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9

_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class _FastYAML:
    """Stand-in for ruamel's YAML in ``rosbags.rosbag2.writer`` (libyaml, ~10x faster)."""

    def __init__(self, typ: str | None = None, **_kw: Any) -> None:
        self.default_flow_style = False

    def dump(self, data: Any, stream: Any) -> None:
        stream.write(yaml.dump(data, Dumper=_DUMPER, default_flow_style=False, sort_keys=False))


def _scalar(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    return json.dumps(str(v))  # a JSON string is a valid YAML double-quoted scalar


def yaml_text(obj: Any) -> str:
    """Block-style YAML of plain dicts/lists/scalars (fast: the bag metadata is
    rewritten after every file, and lists every file)."""
    lines: list[str] = []

    def emit(value: Any, indent: int) -> None:
        pad = " " * indent
        if isinstance(value, dict):
            for k, v in value.items():
                if isinstance(v, dict) and v:
                    lines.append(f"{pad}{k}:")
                    emit(v, indent + 2)
                elif isinstance(v, list) and v and any(isinstance(x, (dict, list)) for x in v):
                    lines.append(f"{pad}{k}:")
                    emit(v, indent + 2)
                elif isinstance(v, (list, tuple)):
                    lines.append(f"{pad}{k}: [" + ", ".join(_scalar(x) for x in v) + "]")
                elif isinstance(v, dict):
                    lines.append(f"{pad}{k}: {{}}")
                else:
                    lines.append(f"{pad}{k}: {_scalar(v)}")
        elif isinstance(value, list):
            for item in value:
                if isinstance(item, dict) and item:
                    sub: list[str] = []
                    saved = len(lines)
                    emit(item, indent + 2)
                    sub = lines[saved:]
                    del lines[saved:]
                    first = sub[0][indent + 2:]
                    lines.append(f"{pad}- {first}")
                    lines.extend(sub[1:])
                else:
                    lines.append(f"{pad}- {_scalar(item)}")

    emit(obj, 0)
    return "\n".join(lines) + "\n"


@contextmanager
def _fast_yaml():
    """Let rosbags' Writer dump its metadata with libyaml while closing a file.

    rosbags 0.11 formats metadata.yaml with pure-Python ruamel (tens of ms
    per file); the writer thread is the only user of rosbags in the
    recorder, so swapping the module global for the close is safe.
    """
    import rosbags.rosbag2.writer as rw

    old = getattr(rw, "YAML", None)
    if old is None:
        yield
        return
    rw.YAML = _FastYAML
    try:
        yield
    finally:
        rw.YAML = old

__all__ = ["SplitBagWriter", "SplitStats", "STORAGES"]

#: storage parameter value -> (rosbags plugin, file suffix)
STORAGES: dict[str, tuple[StoragePlugin, str]] = {
    "mcap": (StoragePlugin.MCAP, ".mcap"),
    "sqlite3": (StoragePlugin.SQLITE3, ".db3"),
}

STAGING = ".open"


@dataclass
class SplitStats:
    """Counters of a :class:`SplitBagWriter` (read by the recorder's diagnostics)."""

    messages: int = 0  #: messages written (all files, including the open one)
    bytes: int = 0  #: message payload bytes written
    files_closed: int = 0
    messages_closed: int = 0  #: messages in closed files (safe against SIGKILL)
    last_close_wall: float = 0.0  #: time.time() of the last file close
    last_close_stamp_ns: int = 0  #: largest receive stamp in closed files


def _fsync_path(path: Path, directory: bool = False) -> None:
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    try:
        fd = os.open(path, flags)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class SplitBagWriter:
    """Write one rosbag2 bag as a sequence of closed files (see module doc).

    Parameters
    ----------
    path : directory of the bag (must not exist).
    store : rosbags type store knowing every type that will be added.
    storage : "mcap" (default) or "sqlite3".
    split_size : bytes per file, 0 = no size rule.
    split_duration : seconds of receive time per file, 0 = no duration rule.
    flush_period : seconds of wall time per file (the crash bound), 0 = off.
    fsync : fsync each closed file and the metadata (survives power loss).
    clock : monotonic clock for the flush rule (tests inject one).
    """

    def __init__(self, path: os.PathLike | str, store: Any, storage: str = "mcap",
                 split_size: int = 0, split_duration: float = 0.0, flush_period: float = 1.0,
                 fsync: bool = True, clock: Callable[[], float] = time.monotonic) -> None:
        if storage not in STORAGES:
            raise ValueError(f"storage = {storage!r}: expected one of {sorted(STORAGES)}")
        for name, value in (("split_size", split_size), ("split_duration", split_duration),
                            ("flush_period", flush_period)):
            if value < 0:
                raise ValueError(f"{name} = {value!r}: expected >= 0 (0 disables)")
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists already, not overwriting")
        self.store = store
        self.storage = storage
        self.plugin, self.suffix = STORAGES[storage]
        self.split_size = int(split_size)
        self.split_duration_ns = int(split_duration * 1e9)
        self.flush_period = float(flush_period)
        self.fsync = fsync
        self.clock = clock
        self.stats = SplitStats()
        self.custom_data: dict[str, str] = {}
        self._topics: list[tuple[str, str, tuple]] = []
        self._files: list[dict[str, Any]] = []
        self._topic_meta: dict[str, dict[str, Any]] = {}
        self._topic_counts: dict[str, int] = {}
        self._writer: Writer | None = None
        self._conns: dict[int, Any] = {}
        self._index = 0
        self._closed = False
        self._split_messages = 0
        self._split_bytes = 0
        self._split_first_ns: int | None = None
        self._split_last_ns = 0
        self._split_opened = self.clock()
        self.path.mkdir(parents=True)
        (self.path / STAGING).mkdir()
        self._write_metadata()  # an empty but valid bag from the start
        # the first file is opened by the first write (in the thread that
        # writes: the sqlite3 storage may only be used from one thread)

    # -- topics ---------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Any] = ()) -> int:
        """Register a topic; returns its handle for :meth:`write`."""
        for handle, (t, m, _q) in enumerate(self._topics):
            if t == topic and m == msgtype:
                return handle
        self.store.hash_rihs01(msgtype)  # KeyError now rather than at the next split
        self._topics.append((topic, msgtype, tuple(qos)))
        handle = len(self._topics) - 1
        if self._writer is not None:
            self._add_connection(handle)
        return handle

    @property
    def topics(self) -> list[tuple[str, str]]:
        return [(t, m) for t, m, _ in self._topics]

    def _add_connection(self, handle: int) -> None:
        topic, msgtype, qos = self._topics[handle]
        assert self._writer is not None
        self._conns[handle] = self._writer.add_connection(
            topic, msgtype, typestore=self.store, offered_qos_profiles=list(qos))

    # -- splits ---------------------------------------------------------------
    def _split_name(self, index: int) -> str:
        return f"{self.path.name}_{index}"

    def _open_split(self) -> None:
        name = self._split_name(self._index)
        writer = Writer(self.path / STAGING / name, version=9, storage_plugin=self.plugin)
        writer.open()
        self._writer = writer
        self._conns = {}
        for handle in range(len(self._topics)):
            self._add_connection(handle)
        self._split_messages = 0
        self._split_bytes = 0
        self._split_first_ns: int | None = None
        self._split_last_ns = 0
        self._split_opened = self.clock()

    def _close_split(self, keep: bool = True) -> None:
        writer, self._writer = self._writer, None
        if writer is None:
            return
        name = self._split_name(self._index)
        staging = self.path / STAGING / name
        if not keep:
            writer.abort()
            shutil.rmtree(staging, ignore_errors=True)
            return
        with _fast_yaml():
            writer.close()
        source = staging / f"{name}{self.suffix}"
        target = self.path / source.name
        if self.fsync:
            _fsync_path(source)
        os.replace(source, target)
        shutil.rmtree(staging, ignore_errors=True)
        for handle, conn in self._conns.items():
            topic, msgtype, qos = self._topics[handle]
            self._topic_meta.setdefault(topic, {
                "name": topic, "type": msgtype, "serialization_format": "cdr",
                "offered_qos_profiles": dump_qos_v9(list(qos)),
                "type_description_hash": conn.digest})
            count = writer.counts.get(conn.id, 0)
            self._topic_counts[topic] = self._topic_counts.get(topic, 0) + count
        first = self._split_first_ns if self._split_first_ns is not None else 0
        self._files.append({
            "path": target.name,
            "starting_time": {"nanoseconds_since_epoch": int(first)},
            "duration": {"nanoseconds": int(max(0, self._split_last_ns - first))},
            "message_count": int(self._split_messages)})
        self.stats.files_closed += 1
        self.stats.messages_closed += self._split_messages
        self.stats.last_close_wall = time.time()
        self.stats.last_close_stamp_ns = max(self.stats.last_close_stamp_ns, self._split_last_ns)
        self._index += 1
        self._write_metadata()

    def _write_metadata(self) -> None:
        files = self._files
        with_msgs = [f for f in files if f.get("message_count", 0) > 0]
        if with_msgs:
            start = min(f["starting_time"]["nanoseconds_since_epoch"] for f in with_msgs)
            end = max(f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
                      for f in with_msgs)
        else:
            start, end = 0, 0
        info = {
            "version": 9,
            "storage_identifier": self.storage,
            "relative_file_paths": [f["path"] for f in files],
            "duration": {"nanoseconds": int(end - start)},
            "starting_time": {"nanoseconds_since_epoch": int(start)},
            "message_count": int(sum(f.get("message_count", 0) for f in files)),
            "topics_with_message_count": [
                {"topic_metadata": meta, "message_count": int(self._topic_counts.get(name, 0))}
                for name, meta in self._topic_meta.items()
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": files,
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": "rosbags",
        }
        text = yaml_text({"rosbag2_bagfile_information": info})
        tmp = self.path / "metadata.yaml.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            if self.fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, self.path / "metadata.yaml")
        if self.fsync:
            _fsync_path(self.path, directory=True)

    def rotate(self) -> None:
        """Close the open file (if it holds messages); the next write opens the next one."""
        if self._closed or self._split_messages == 0:
            return
        self._close_split()
        self._split_messages = 0
        self._split_bytes = 0
        self._split_first_ns = None
        self._split_last_ns = 0

    def due(self, now: float | None = None) -> bool:
        """True when a split rule asks to close the open file."""
        if self._split_messages == 0:
            return False
        if self.split_size and self._split_bytes >= self.split_size:
            return True
        if (self.split_duration_ns and self._split_first_ns is not None
                and self._split_last_ns - self._split_first_ns >= self.split_duration_ns):
            return True
        now = self.clock() if now is None else now
        return bool(self.flush_period and now - self._split_opened >= self.flush_period)

    def poll(self, now: float | None = None) -> bool:
        """Rotate when due; returns True when a file was closed."""
        if self.due(now):
            self.rotate()
            return True
        return False

    # -- data -----------------------------------------------------------------
    def write(self, handle: int, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized message received at ``stamp_ns`` (ns since epoch)."""
        if self._closed:
            raise RuntimeError(f"{self.path}: writer is closed")
        if self._writer is None:
            self._open_split()
        self._writer.write(self._conns[handle], int(stamp_ns), data)
        self._split_messages += 1
        self._split_bytes += len(data)
        if self._split_first_ns is None:
            self._split_first_ns = int(stamp_ns)
        self._split_last_ns = max(self._split_last_ns, int(stamp_ns))
        self.stats.messages += 1
        self.stats.bytes += len(data)

    def close(self) -> None:
        """Close the open file and write the final metadata (idempotent).

        Call it from the thread that wrote (sqlite3 storage is bound to it).
        """
        if self._closed:
            return
        if self._writer is None and not self._files:
            self._open_split()  # an empty but valid bag
        keep = self._split_messages > 0 or not self._files
        self._close_split(keep=keep)
        self._write_metadata()
        self._closed = True
        shutil.rmtree(self.path / STAGING, ignore_errors=True)

    @property
    def closed(self) -> bool:
        return self._closed
