"""A rosbag2 writer of MCAP files, one per split, crash-safe by its chunks (no rclpy).

One recording is one rosbag2 directory (format version 9)::

    <bag>/metadata.yaml      rewritten (atomically) each time a file closes
    <bag>/<bag>_0.mcap       closed files: complete MCAP (summary, chunk index)
    <bag>/<bag>_1.mcap
    <bag>/<bag>_2.mcap       the file being written (not yet in metadata.yaml)

A file is closed and the next one started when a split rule fires (0
disables a rule):

- ``split_duration``: the receive-time span of the file reaches the limit (s);
- ``split_size``: bytes of message data in the file reach the limit.

Crash bound. Each file is written by ``mcap.writer.Writer``: messages are
collected into a chunk in memory, and a complete chunk (compressed, with its
CRC and message indexes) is appended to the file. A file cut short (SIGKILL,
power loss) is readable up to its last complete chunk
(:func:`maglev_analysis.bagio.recover`). The writer ends the chunk in
progress, writes it and hands it to the operating system (``fsync`` too when
asked) as soon as either

- the wall time since the last chunk was written, or
- the receive-time span of the messages in the chunk

reaches ``chunk_period``; the library also ends a chunk at
:data:`CHUNK_SIZE` bytes. So a SIGKILL loses at most the last
``chunk_period`` of messages (of wall time, and of recorded time when the
recorder runs on the simulated clock), plus what the writer thread had not
taken from its queue yet.

Schemas are the ``ros2msg`` definitions that rosbags generates from the type
store (the ``.msg`` files) and channels carry the RIHS01 type hash, so
``rosbags.rosbag2.Reader``, the ``mcap`` readers and Foxglove decode the
files, one at a time or as one bag through ``metadata.yaml``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2.metadata import dump_qos_v9

from maglev_model.validation import check_nonnegative, check_range

__all__ = ["CHUNK_SIZE", "SplitBagWriter", "SplitStats", "bag_info_dict", "write_metadata",
           "yaml_text"]

#: Largest chunk (bytes of uncompressed records) before the mcap writer ends it.
CHUNK_SIZE = 1 << 20

#: Chunk compression of the files (zstd: every MCAP reader, Foxglove and rosbags read it).
COMPRESSION = CompressionType.ZSTD

#: Profile and library of the MCAP header (rosbag2's own profile).
PROFILE = "ros2"
LIBRARY = "maglev_analysis.bagwriter (mcap)"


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




def qos_text(qos: Sequence[Any]) -> str:
    """The ``offered_qos_profiles`` channel metadata of rosbag2 (YAML of the v9 profiles)."""
    return yaml.safe_dump(dump_qos_v9(list(qos)), default_flow_style=False).strip()


def topic_metadata(topic: str, msgtype: str, rihs01: str, qos: Sequence[Any] = ()) -> dict[str, Any]:
    """One ``topic_metadata`` entry of ``metadata.yaml`` (rosbag2 version 9)."""
    return {"name": topic, "type": msgtype, "serialization_format": "cdr",
            "offered_qos_profiles": dump_qos_v9(list(qos)), "type_description_hash": rihs01}


def bag_info_dict(files: Sequence[dict[str, Any]], topics: Sequence[tuple[dict[str, Any], int]],
                  custom_data: dict[str, str] | None = None) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` of a bag.

    Parameters
    ----------
    files : one dict per file, in order: ``path`` (relative), ``starting_time``
        ``{nanoseconds_since_epoch}``, ``duration`` ``{nanoseconds}``, ``message_count``.
    topics : ``(topic_metadata, message_count)`` per topic.
    custom_data : string key/values kept in the metadata (the recorder's counters).

    Returns
    -------
    dict : start, duration (ns) and message count over the files with messages.
    """
    with_msgs = [f for f in files if f.get("message_count", 0) > 0]
    if with_msgs:
        start = min(f["starting_time"]["nanoseconds_since_epoch"] for f in with_msgs)
        end = max(f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
                  for f in with_msgs)
    else:
        start, end = 0, 0
    return {
        "version": 9,
        "storage_identifier": "mcap",
        "relative_file_paths": [f["path"] for f in files],
        "duration": {"nanoseconds": int(end - start)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": int(sum(f.get("message_count", 0) for f in files)),
        "topics_with_message_count": [{"topic_metadata": meta, "message_count": int(count)}
                                      for meta, count in topics],
        "compression_format": "",
        "compression_mode": "",
        "files": list(files),
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": "jazzy",
    }


def write_metadata(directory: os.PathLike | str, info: dict[str, Any], fsync: bool = True) -> None:
    """Write ``metadata.yaml`` atomically (temporary file, fsync, rename)."""
    directory = Path(directory)
    text = yaml_text({"rosbag2_bagfile_information": info})
    tmp = directory / "metadata.yaml.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        if fsync:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, directory / "metadata.yaml")
    if fsync:
        _fsync_path(directory, directory=True)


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


@dataclass
class SplitStats:
    """Counters of a :class:`SplitBagWriter` (read by the recorder's diagnostics)."""

    messages: int = 0  #: messages written (all files, including the open one)
    bytes: int = 0  #: message payload bytes written
    files_closed: int = 0
    chunks: int = 0  #: chunks ended by the time rule (the size rule's are not counted)
    messages_closed: int = 0  #: messages in closed files
    messages_on_disk: int = 0  #: messages in written chunks (what a SIGKILL leaves)
    last_chunk_wall: float = 0.0  #: time.time() when the last chunk was written


class _OpenFile:
    """The file being written: its mcap writer, channel ids and counters."""

    def __init__(self, path: Path, fsync: bool) -> None:
        self.path = path
        self.stream = open(path, "xb")
        self.writer = McapWriter(self.stream, chunk_size=CHUNK_SIZE, compression=COMPRESSION)
        self.writer.start(profile=PROFILE, library=LIBRARY)
        self.fsync = fsync
        self.channels: dict[int, int] = {}  # topic handle -> channel id
        self.schemas: dict[str, int] = {}  # msgtype -> schema id
        self.counts: dict[int, int] = {}  # topic handle -> messages
        self.messages = 0
        self.bytes = 0
        self.first_ns: int | None = None
        self.last_ns = 0
        self.chunk_messages = 0  # messages since the last chunk was written
        self.chunk_first_ns = 0

    def sync(self) -> None:
        self.writer.flush()  # ends the chunk in progress and flushes the stream
        if self.fsync:
            os.fsync(self.stream.fileno())
        self.chunk_messages = 0

    def finish(self) -> None:
        self.writer.finish()
        self.stream.flush()
        if self.fsync:
            os.fsync(self.stream.fileno())
        self.stream.close()


class SplitBagWriter:
    """Write one rosbag2 bag as a sequence of MCAP files (see the module doc).

    Parameters
    ----------
    path : directory of the bag (must not exist).
    store : rosbags type store knowing every type that will be added.
    split_size : bytes of message data per file, 0 = no size rule.
    split_duration : seconds of receive time per file, 0 = no duration rule.
    chunk_period : s; a chunk is written when this much wall time has passed
        since the last one or its messages span this much receive time: the
        bound on what a SIGKILL loses.
    fsync : fsync each written chunk, closed file and the metadata (the same
        bound against power loss).
    clock : monotonic clock (s) of the chunk rule (tests inject one).
    """

    def __init__(self, path: os.PathLike | str, store: Any, split_size: int = 0,
                 split_duration: float = 0.0, chunk_period: float = 0.5, fsync: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        check_nonnegative("split_size", split_size, "bytes")
        check_nonnegative("split_duration", split_duration, "s")
        check_range("chunk_period", chunk_period, 0.0, 60.0, "s", low_inclusive=False)
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists already, not overwriting")
        self.store = store
        self.split_size = int(split_size)
        self.split_duration_ns = int(split_duration * 1e9)
        self.chunk_period = float(chunk_period)
        self.fsync = fsync
        self.clock = clock
        self.stats = SplitStats()
        self.custom_data: dict[str, str] = {}
        self._topics: list[tuple[str, str, tuple, str, str]] = []  # topic, type, qos, msgdef, rihs01
        self._files: list[dict[str, Any]] = []
        self._topic_counts: dict[int, int] = {}
        self._file: _OpenFile | None = None
        self._index = 0
        self._closed = False
        self._last_chunk = self.clock()
        self.path.mkdir(parents=True)
        self._write_metadata()  # an empty but valid bag from the start

    # -- topics ---------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Any] = ()) -> int:
        """Register a topic; returns its handle for :meth:`write`.

        Raises ``KeyError`` when the type store does not know ``msgtype``.
        """
        for handle, entry in enumerate(self._topics):
            if entry[0] == topic and entry[1] == msgtype:
                return handle
        rihs01 = self.store.hash_rihs01(msgtype)
        msgdef, _ = self.store.generate_msgdef(msgtype, ros_version=2)
        self._topics.append((topic, msgtype, tuple(qos), msgdef, rihs01))
        handle = len(self._topics) - 1
        if self._file is not None:
            self._add_channel(self._file, handle)
        return handle

    @property
    def topics(self) -> list[tuple[str, str]]:
        return [(t[0], t[1]) for t in self._topics]

    def _add_channel(self, f: _OpenFile, handle: int) -> None:
        topic, msgtype, qos, msgdef, rihs01 = self._topics[handle]
        sid = f.schemas.get(msgtype)
        if sid is None:
            sid = f.schemas[msgtype] = f.writer.register_schema(msgtype, "ros2msg", msgdef.encode())
        f.channels[handle] = f.writer.register_channel(
            topic, "cdr", sid, {"offered_qos_profiles": qos_text(qos), "topic_type_hash": rihs01})
        f.counts[handle] = 0

    # -- files ------------------------------------------------------------------
    def file_name(self, index: int) -> str:
        """Name of the ``index``-th file of the bag (``<bag>_<index>.mcap``)."""
        return f"{self.path.name}_{index}.mcap"

    def _open_file(self) -> _OpenFile:
        f = _OpenFile(self.path / self.file_name(self._index), self.fsync)
        for handle in range(len(self._topics)):
            self._add_channel(f, handle)
        self._file = f
        return f

    def _close_file(self) -> None:
        f, self._file = self._file, None
        if f is None:
            return
        f.finish()
        for handle, count in f.counts.items():
            self._topic_counts[handle] = self._topic_counts.get(handle, 0) + count
        first = f.first_ns if f.first_ns is not None else 0
        self._files.append({
            "path": f.path.name,
            "starting_time": {"nanoseconds_since_epoch": int(first)},
            "duration": {"nanoseconds": int(max(0, f.last_ns - first))},
            "message_count": int(f.messages)})
        self.stats.files_closed += 1
        self.stats.messages_closed += f.messages
        self.stats.messages_on_disk = self.stats.messages_closed
        self._index += 1
        self._write_metadata()

    def _write_metadata(self) -> None:
        topics = [(topic_metadata(t, m, rihs, q), self._topic_counts.get(h, 0))
                  for h, (t, m, q, _d, rihs) in enumerate(self._topics) if h in self._topic_counts]
        write_metadata(self.path, bag_info_dict(self._files, topics, self.custom_data), self.fsync)

    def rotate(self) -> None:
        """Close the open file (if it holds messages); the next write opens the next one."""
        if not self._closed and self._file is not None and self._file.messages:
            self._close_file()

    def due(self) -> bool:
        """True when a split rule asks to close the open file."""
        f = self._file
        if f is None or not f.messages:
            return False
        if self.split_size and f.bytes >= self.split_size:
            return True
        return bool(self.split_duration_ns and f.first_ns is not None
                    and f.last_ns - f.first_ns >= self.split_duration_ns)

    def chunk_due(self, now: float | None = None) -> bool:
        """True when the chunk rule asks to write the chunk in progress."""
        f = self._file
        if f is None or not f.chunk_messages:
            return False
        now = self.clock() if now is None else now
        return (now - self._last_chunk >= self.chunk_period
                or f.last_ns - f.chunk_first_ns >= self.chunk_period * 1e9)

    def poll(self, now: float | None = None) -> bool:
        """Apply the rules: write the chunk when due, close the file when due.

        Returns True when a file was closed. Call it often (the recorder's
        writer thread calls it after every batch and at least every 50 ms).
        """
        now = self.clock() if now is None else now
        if self.due():
            self._last_chunk = now
            self.rotate()
            return True
        if self.chunk_due(now):
            self._file.sync()
            self._last_chunk = now
            self.stats.chunks += 1
            self.stats.messages_on_disk = self.stats.messages
            self.stats.last_chunk_wall = time.time()
        elif self._file is None or not self._file.chunk_messages:
            self._last_chunk = now  # nothing pending: the period starts with the next message
        return False

    # -- data -----------------------------------------------------------------
    def write(self, handle: int, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized message received at ``stamp_ns`` (ns since epoch)."""
        if self._closed:
            raise RuntimeError(f"{self.path}: writer is closed")
        f = self._file or self._open_file()
        stamp_ns = int(stamp_ns)
        f.writer.add_message(f.channels[handle], stamp_ns, data, stamp_ns)
        f.counts[handle] += 1
        f.messages += 1
        f.bytes += len(data)
        if f.first_ns is None:
            f.first_ns = stamp_ns
        f.last_ns = max(f.last_ns, stamp_ns)
        if not f.chunk_messages:
            f.chunk_first_ns = stamp_ns
        f.chunk_messages += 1
        self.stats.messages += 1
        self.stats.bytes += len(data)

    def close(self) -> None:
        """Close the open file and write the final metadata (idempotent)."""
        if self._closed:
            return
        if self._file is not None and not self._file.messages and self._files:
            f, self._file = self._file, None  # an empty last file is not kept
            f.finish()
            f.path.unlink()
        self._close_file()
        self._write_metadata()
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed
