"""The recorder's bags as files: state, recovery, info and merge (no rclpy).

A bag is the directory :class:`maglev_analysis.bagwriter.SplitBagWriter`
writes: ``metadata.yaml`` and MCAP files ``<bag>_<n>.mcap``. Everything here
reads and writes MCAP with the ``mcap`` library (``make_reader`` for complete
files, ``StreamReader`` for files cut short, ``Writer`` for new files) and
decodes messages with the rosbags type store.

- :func:`bag_state` : which files are complete, which were cut short (a
  SIGKILL, power loss or full disk leaves the file being written without
  its summary, and ``metadata.yaml`` does not list it);
- :func:`recover` : rewrite the complete chunks of every cut file into
  ``<bag>_<n>.recovered.mcap`` (originals untouched) and rebuild
  ``metadata.yaml`` from the files;
- :func:`bag_info` : topics, counts, start, duration and the recorder's
  counters (dropped by the recorder, lost upstream);
- :func:`merge` : one MCAP file of the whole bag, schemas embedded.
"""

from __future__ import annotations

import os
import re
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer as McapWriter

from .bagwriter import COMPRESSION, LIBRARY, PROFILE, bag_info_dict, topic_metadata, write_metadata

__all__ = ["BagNeedsRecovery", "FileState", "bag_info", "bag_state", "check_complete", "merge",
           "recover"]

RECOVERED = ".recovered.mcap"
_INDEX = re.compile(r"_(\d+)(?:\.recovered)?\.mcap$")

#: What a record cut short raises in the mcap readers (stream ends, CRC or
#: decompression of a partial chunk fails, a length field read from garbage).
_CUT = (McapError, ValueError, struct.error, zstandard.ZstdError, EOFError, MemoryError, OSError)


class BagNeedsRecovery(ValueError):
    """The bag has files cut short: ``./maglev bag recover DIR`` makes them readable."""


@dataclass
class FileState:
    """One MCAP file of a bag."""

    path: Path
    listed: bool  #: named in metadata.yaml
    complete: bool  #: summary and footer readable
    reason: str = ""  #: why not complete
    summary: Any = None  #: mcap Summary of a complete file


@dataclass
class BagState:
    """The files of a bag, in recording order, and what they need."""

    path: Path
    metadata: dict | None  #: rosbag2_bagfile_information (None: missing or unreadable)
    files: list[FileState] = field(default_factory=list)  #: the files that hold the bag's data
    cut: list[FileState] = field(default_factory=list)  #: cut short, not yet recovered
    recovered_from: dict[str, str] = field(default_factory=dict)  #: recovered file -> original

    @property
    def complete(self) -> bool:
        listed = set((self.metadata or {}).get("relative_file_paths") or [])
        return (not self.cut and self.metadata is not None
                and listed == {f.path.name for f in self.files})

    def problems(self) -> list[str]:
        out = [f"{f.path.name}: {f.reason}" for f in self.cut]
        if self.metadata is None:
            out.append("metadata.yaml missing or unreadable")
        else:
            listed = set(self.metadata.get("relative_file_paths") or [])
            names = {f.path.name for f in self.files}
            out += [f"{n}: complete but not in metadata.yaml" for n in sorted(names - listed)]
            out += [f"{n}: in metadata.yaml but missing" for n in sorted(listed - names)
                    if not (self.path / n).exists()]
        return out


def _summary(path: Path):
    """The summary of a complete MCAP file, or the reason it is not complete."""
    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except _CUT:
        summary = None
    if summary is None or summary.statistics is None:
        return None, f"cut short ({path.stat().st_size} bytes, no summary and footer at its end)"
    return summary, ""


def _read_metadata(bag: Path) -> dict | None:
    try:
        text = (bag / "metadata.yaml").read_text(encoding="utf-8")
        info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None
    return info if isinstance(info, dict) else None


def _index(name: str, order: list[str]) -> tuple:
    m = _INDEX.search(name)
    return (0, int(m.group(1))) if m else (1, order.index(name) if name in order else 0, name)


def bag_state(path: os.PathLike | str) -> BagState:
    """Inspect a bag directory: complete files, files cut short, metadata.

    Parameters
    ----------
    path : the bag directory.

    Returns
    -------
    BagState : ``files`` holds the complete files in order (a recovered
    file in place of its original), ``cut`` the files still to recover.

    Raises ``FileNotFoundError`` when ``path`` is not a directory of MCAP files.
    """
    bag = Path(path)
    if not bag.is_dir():
        raise FileNotFoundError(f"{bag}: not a bag directory")
    metadata = _read_metadata(bag)
    listed = list((metadata or {}).get("relative_file_paths") or [])
    names = sorted({p.name for p in bag.glob("*.mcap")} | {n for n in listed if (bag / n).is_file()},
                   key=lambda n: _index(n, listed))
    if not names and metadata is None:
        raise FileNotFoundError(f"{bag}: not a rosbag2 directory (no metadata.yaml, no .mcap files)")
    state = BagState(bag, metadata)
    for name in names:
        if name.endswith(RECOVERED):
            continue
        p = bag / name
        recovered = bag / (name[: -len(".mcap")] + RECOVERED)
        if recovered.is_file():
            summary, why = _summary(recovered)
            if summary is not None:
                state.files.append(FileState(recovered, recovered.name in listed, True, "", summary))
                state.recovered_from[recovered.name] = name
                continue
        summary, why = _summary(p)
        fs = FileState(p, name in listed, summary is not None, why, summary)
        (state.files if fs.complete else state.cut).append(fs)
    return state


def check_complete(path: os.PathLike | str) -> BagState:
    """The state of a bag that must be complete; raises :class:`BagNeedsRecovery` if not."""
    state = bag_state(path)
    if not state.complete:
        raise BagNeedsRecovery(
            f"{state.path}: the bag was not closed (recorder killed, power loss?): "
            + "; ".join(state.problems())
            + f". Run `./maglev bag recover {state.path}` to make it readable.")
    return state


# ----------------------------------------------------------------------------
# recovery


@dataclass
class Recovered:
    """What :func:`recover` made of one file cut short."""

    original: str
    output: str
    size: int  #: bytes of the original
    readable: int  #: bytes up to the end of its last complete record
    messages: int
    chunks: int
    first_ns: int
    last_ns: int
    per_topic: dict[str, int]
    error: str  #: what stopped the reading (the cut)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__, lost_bytes=self.size - self.readable)


def _rewrite_cut(src: Path, dst: Path) -> Recovered:
    """Stream the complete records of ``src`` into the new MCAP file ``dst``."""
    schemas: dict[int, int] = {}
    channels: dict[int, tuple[int, str]] = {}
    per_topic: dict[str, int] = {}
    count = chunks = 0
    first = last = 0
    readable = chunk_pos = 0
    error = "the file ends after its last complete record"
    tmp = dst.with_name(dst.name + ".tmp")
    with open(src, "rb") as fh, open(tmp, "wb") as out:
        size = os.fstat(fh.fileno()).st_size
        writer = McapWriter(out, compression=COMPRESSION)
        writer.start(profile=PROFILE, library=LIBRARY)
        reader = StreamReader(fh, emit_chunks=False, validate_crcs=True)
        try:
            for record in reader.records:
                readable = fh.tell()  # the end of the record (of its chunk) just read
                # (the summary section repeats the schemas and channels: registered once)
                if isinstance(record, Schema) and record.id not in schemas:
                    schemas[record.id] = writer.register_schema(record.name, record.encoding,
                                                                record.data)
                elif isinstance(record, Channel) and record.id not in channels:
                    channels[record.id] = (writer.register_channel(
                        record.topic, record.message_encoding, schemas.get(record.schema_id, 0),
                        dict(record.metadata)), record.topic)
                elif isinstance(record, Message) and record.channel_id in channels:
                    cid, topic = channels[record.channel_id]
                    if readable != chunk_pos:
                        chunks, chunk_pos = chunks + 1, readable
                    writer.add_message(cid, record.log_time, record.data, record.publish_time,
                                       record.sequence)
                    per_topic[topic] = per_topic.get(topic, 0) + 1
                    first = record.log_time if not count else min(first, record.log_time)
                    last = max(last, record.log_time)
                    count += 1
        except (EndOfFile, struct.error):
            error = "the file ends inside a record"
        except _CUT as exc:
            error = f"{type(exc).__name__}: {exc}"
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, dst)
    return Recovered(src.name, dst.name, size, readable, count, chunks, first, last, per_topic, error)


def _file_entry(fs: FileState) -> dict[str, Any]:
    st = fs.summary.statistics
    n = int(st.message_count)
    start = int(st.message_start_time) if n else 0
    return {"path": fs.path.name, "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": int(st.message_end_time) - start if n else 0},
            "message_count": n}


def _topics(files: Iterable[FileState], store=None) -> list[tuple[dict, int]]:
    """``(topic_metadata, count)`` per topic, summed over the files' summaries."""
    meta: dict[str, dict] = {}
    counts: dict[str, int] = {}
    for fs in files:
        s = fs.summary
        for cid, ch in s.channels.items():
            if ch.topic not in meta:
                schema = s.schemas.get(ch.schema_id)
                msgtype = schema.name if schema else ""
                rihs = ch.metadata.get("topic_type_hash", "")
                if not rihs and store is not None:
                    try:
                        rihs = store.hash_rihs01(msgtype)
                    except KeyError:
                        rihs = ""
                meta[ch.topic] = topic_metadata(ch.topic, msgtype, rihs)
                meta[ch.topic]["serialization_format"] = ch.message_encoding
            counts[ch.topic] = counts.get(ch.topic, 0) + int(
                s.statistics.channel_message_counts.get(cid, 0))
    return [(meta[t], counts[t]) for t in meta]


def recover(path: os.PathLike | str) -> dict[str, Any]:
    """Make a bag whose files were cut short readable again (in place, originals kept).

    Every file without a readable summary is streamed with
    ``mcap.stream_reader.StreamReader`` (CRCs checked) and its complete
    records, i.e. every complete chunk, are written with ``mcap.writer.Writer``
    into ``<bag>_<n>.recovered.mcap`` next to it. ``metadata.yaml`` is then
    rebuilt from the summaries of all the files (per-topic counts, start,
    duration); the previous one is kept as ``metadata.yaml.orig``. A complete
    bag is left as it is.

    Parameters
    ----------
    path : the bag directory (its recorder must have stopped).

    Returns
    -------
    dict : ``bag``, ``changed`` (bool), ``files`` (number), ``recovered``
    (per cut file: ``original``, ``output``, ``size``, ``readable``,
    ``lost_bytes``, ``messages``, ``chunks``, ``first_ns``, ``last_ns``,
    ``per_topic``, ``error``), ``message_count``, ``duration_s``, ``end_ns``.
    """
    from . import bagio

    state = bag_state(path)
    bag = state.path
    done = []
    for fs in state.cut:
        dst = bag / (fs.path.name[: -len(".mcap")] + RECOVERED)
        done.append(_rewrite_cut(fs.path, dst))
    changed = bool(done) or not state.complete
    if changed:
        state = bag_state(bag)
        files = [_file_entry(fs) for fs in state.files]
        custom = dict((state.metadata or {}).get("custom_data") or {})
        if done:
            custom["maglev.recover"] = ", ".join(
                f"{r.output}: {r.messages} messages from {r.original} ({r.size - r.readable} "
                f"bytes after its last complete chunk lost)" for r in done)
        info = bag_info_dict(files, _topics(state.files, bagio.typestore()), custom)
        old = bag / "metadata.yaml"
        if old.is_file() and not (bag / "metadata.yaml.orig").exists():
            os.link(old, bag / "metadata.yaml.orig")
        write_metadata(bag, info)
    info = _read_metadata(bag) or {}
    start = int(info.get("starting_time", {}).get("nanoseconds_since_epoch", 0))
    duration = int(info.get("duration", {}).get("nanoseconds", 0))
    return {"bag": str(bag), "changed": changed, "files": len(state.files),
            "recovered": [r.as_dict() for r in done], "message_count": info.get("message_count", 0),
            "duration_s": duration / 1e9, "end_ns": start + duration}


# ----------------------------------------------------------------------------
# info


RECORDER_KEYS = ("received", "written", "dropped", "middleware_gaps")


def _recorder_status(fs: FileState, store) -> dict[str, Any] | None:
    """The recorder's counters from its last ``/diagnostics`` status in file ``fs``."""
    topics = [ch.topic for ch in fs.summary.channels.values() if ch.topic.endswith("/diagnostics")]
    if not topics:
        return None
    last = None
    with open(fs.path, "rb") as fh:
        for _schema, _ch, msg in make_reader(fh).iter_messages(topics=topics):
            arr = store.deserialize_cdr(msg.data, "diagnostic_msgs/msg/DiagnosticArray")
            for st in arr.status:
                if st.name.endswith(": recorder"):
                    last = (msg.log_time, st)
    if last is None:
        return None
    stamp, st = last
    values = {kv.key: kv.value for kv in st.values}
    out: dict[str, Any] = {k: int(values[k]) for k in RECORDER_KEYS if k in values}
    out["stamp_ns"] = int(stamp)
    out["source"] = "last /diagnostics status of the recorder"
    out["topics"] = {}
    for k, v in values.items():
        if k.startswith("topic "):
            out["topics"][k[6:]] = {a: int(b) for a, b in (p.split("=") for p in v.split())}
    return out


def bag_info(path: os.PathLike | str) -> dict[str, Any]:
    """Topics, counts, duration and the recorder's losses of a bag, from its files.

    Counts, start and end come from the summaries of the complete files (a
    cut file counts only once recovered). The recorder's counters are those
    it wrote into ``metadata.yaml`` at a clean stop, else those of its last
    ``/diagnostics`` status recorded in the bag: ``dropped`` (the recorder's
    queue was full), ``middleware_gaps`` (messages that never reached it:
    gaps in the streams' ``seq``).

    Returns
    -------
    dict : ``bag``, ``complete``, ``problems``, ``files``, ``message_count``,
    ``start_ns``, ``end_ns``, ``duration_s``, ``topics`` {name: {type, count}},
    ``recorder`` (counters or None), ``recovered`` {file: original}.
    """
    from . import bagio

    state = bag_state(path)
    topics = _topics(state.files)
    stats = [fs.summary.statistics for fs in state.files if fs.summary.statistics.message_count]
    start = min((int(s.message_start_time) for s in stats), default=0)
    end = max((int(s.message_end_time) for s in stats), default=0)
    custom = (state.metadata or {}).get("custom_data") or {}
    recorder = None
    if "maglev.recorder.dropped" in custom:
        recorder = {k: int(custom[f"maglev.recorder.{k}"]) for k in RECORDER_KEYS
                    if f"maglev.recorder.{k}" in custom}
        recorder["source"] = "metadata.yaml (recorder stopped cleanly)"
    else:
        store = bagio.typestore()
        for fs in reversed(state.files):
            recorder = _recorder_status(fs, store)
            if recorder is not None:
                break
    return {"bag": str(state.path), "complete": state.complete, "problems": state.problems(),
            "files": len(state.files), "message_count": sum(c for _m, c in topics),
            "start_ns": start, "end_ns": end, "duration_s": (end - start) / 1e9,
            "topics": {m["name"]: {"type": m["type"], "count": c} for m, c in topics},
            "recorder": recorder, "recovered": dict(state.recovered_from)}


# ----------------------------------------------------------------------------
# merge


def merge(path: os.PathLike | str, output: os.PathLike | str) -> dict[str, Any]:
    """Write every message of a complete bag into one MCAP file.

    The files are read in order with ``make_reader(...).iter_messages`` (log
    time order) and written with ``mcap.writer.Writer`` (zstd chunks, chunk
    and message indexes, summary): one schema per message type (its
    ``ros2msg`` definition), one channel per topic with its metadata, so
    Foxglove, the ``mcap`` readers and rosbags open it as a single file.

    Parameters
    ----------
    path : the bag directory (complete: :func:`recover` first if it was cut).
    output : the new ``.mcap`` file (must not exist).

    Returns
    -------
    dict : ``output``, ``files`` merged, ``message_count``, ``topics`` {name: count}.

    Raises :class:`BagNeedsRecovery` for a bag with files cut short and
    ``FileExistsError`` when ``output`` exists.
    """
    state = check_complete(path)
    out_path = Path(output)
    if out_path.suffix != ".mcap":
        raise ValueError(f"output = {str(out_path)!r}: expected a file name ending in .mcap")
    if out_path.exists():
        raise FileExistsError(f"{out_path} exists already, not overwriting")
    schemas: dict[tuple, int] = {}
    channels: dict[tuple, int] = {}
    counts: dict[str, int] = {}
    with open(out_path, "xb") as out:
        writer = McapWriter(out, compression=COMPRESSION)
        writer.start(profile=PROFILE, library=LIBRARY)
        for fs in state.files:
            remap: dict[int, int] = {}
            with open(fs.path, "rb") as fh:
                for schema, channel, msg in make_reader(fh).iter_messages(log_time_order=True):
                    cid = remap.get(channel.id)
                    if cid is None:
                        skey = (schema.name, schema.encoding, schema.data) if schema else None
                        sid = 0 if skey is None else schemas.get(skey)
                        if sid is None:
                            sid = schemas[skey] = writer.register_schema(*skey)
                        ckey = (channel.topic, channel.message_encoding, sid,
                                tuple(sorted(channel.metadata.items())))
                        cid = channels.get(ckey)
                        if cid is None:
                            cid = channels[ckey] = writer.register_channel(
                                channel.topic, channel.message_encoding, sid, dict(channel.metadata))
                        remap[channel.id] = cid
                    writer.add_message(cid, msg.log_time, msg.data, msg.publish_time, msg.sequence)
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
        writer.finish()
    return {"output": str(out_path), "files": len(state.files),
            "message_count": sum(counts.values()), "topics": counts}
