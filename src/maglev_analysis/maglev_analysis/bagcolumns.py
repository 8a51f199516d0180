"""A bag's messages as numpy columns: CDR decoded in bulk, no Python object per message.

``./maglev analyze`` over an hour of the graph reads ~15 million messages.
Deserialised one by one with rosbags, each costs ~33 us (an object per
message, its fields taken one by one): ~8 min. Here the messages of a topic
are decoded a chunk at a time instead:

1. the MCAP files are read with the ``mcap`` library (summary, chunk index,
   ``Chunk`` records, decompression); only the chunks that hold a wanted
   topic are read, and in them only that topic's messages, found through the
   chunk's message index (the offset of every message record; a file without
   message indexes is read by rosbags instead);
2. the CDR layout of a message type is a numpy structured dtype
   (:func:`cdr_layout`), built from the message definition in the rosbags
   type store (:attr:`Typestore.fielddefs`, the definitions the recorder
   writes into the bag) and the CDR alignment rules (every primitive aligned
   to its size from the end of the 4-byte encapsulation header). Strings and
   sequences make the layout depend on their lengths, so a layout is built
   from one message (the template) and holds only for messages whose length
   fields (string lengths, sequence sizes) and total size equal the
   template's; those are the layout's *checks*. Messages that fail them get a
   layout of their own (a controller status changes its ``mode_name``);
3. the messages of one layout are gathered into an ``(n, size)`` byte array,
   viewed with the dtype, and the wanted fields copied out: one numpy
   operation per field and chunk.

The order is rosbags' (``bagio.read_messages``): the files in the order of
``metadata.yaml``, in each file the messages by receive time, ties in the
order they were written. Bags that are not MCAP (the ``sqlite3`` storage)
are read through rosbags message by message (:func:`read_columns` falls back).
The test ``test_bagcolumns`` checks the bulk decoding against rosbags'
deserialisation message for message on a real bag, for every topic.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import get_chunk_data_stream
from rosbags.interfaces import Nodetype

__all__ = ["Layout", "LayoutError", "TopicColumns", "cdr_layout", "decode", "read_columns"]

#: numpy formats of the CDR primitives (little endian)
_PRIMITIVES = {
    "bool": "u1", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1",
    "int16": "<i2", "uint16": "<u2", "int32": "<i4", "uint32": "<u4",
    "int64": "<i8", "uint64": "<u8", "float32": "<f4", "float64": "<f8",
}
#: CDR encapsulation header of little-endian plain CDR (what rclpy publishes)
_CDR_LE = b"\x00\x01"
#: bytes of an MCAP Message record before its data: opcode 1, length 8, channel 2,
#: sequence 4, log time 8, publish time 8
_MESSAGE_HEAD = 31
_OP_MESSAGE, _OP_MESSAGE_INDEX = int(Opcode.MESSAGE), int(Opcode.MESSAGE_INDEX)


class LayoutError(ValueError):
    """A message that no fixed layout describes (its type or its bytes)."""


@dataclass(frozen=True)
class Layout:
    """The CDR layout of the messages of one type that share the template's lengths.

    ``dtype`` is a structured dtype of ``size`` bytes (the whole serialized
    message, encapsulation header included): one field per primitive, named
    by its dotted path (``header.stamp.sec``, ``state``: a subarray for an
    array or a sequence), ``<path>.len`` for a string's length and
    ``<path>.size`` for a sequence's, ``<path>`` (bytes) for a string's text.
    A message has this layout when it is ``size`` bytes long and every field
    of ``checks`` holds the template's value.
    """

    msgtype: str
    size: int
    dtype: np.dtype
    checks: tuple[tuple[str, int], ...]
    bools: frozenset[str]  #: fields of type bool (decoded as ``!= 0``)

    def matches(self, rows: np.ndarray) -> np.ndarray:
        """Which of the ``(n, size)`` byte rows have this layout (bool mask)."""
        if rows.ndim != 2 or rows.shape[1] != self.size:
            return np.zeros(rows.shape[0], dtype=bool)
        view = rows.view(self.dtype).reshape(-1)
        ok = view[self.checks[0][0]] == self.checks[0][1]
        for name, value in self.checks[1:]:
            ok &= view[name] == value
        return ok


class _Walk:
    """Lays out one message type over a template message (see :func:`cdr_layout`)."""

    def __init__(self, store, data: bytes):
        self.store = store
        self.data = data
        self.pos = 4  # after the encapsulation header
        self.names: list[str] = []
        self.formats: list[Any] = []
        self.offsets: list[int] = []
        self.checks: list[tuple[str, int]] = []
        self.bools: set[str] = set()

    def _align(self, n: int) -> None:
        rel = self.pos - 4
        self.pos = 4 + (rel + n - 1) // n * n

    def _add(self, name: str, fmt, size: int) -> None:
        if self.pos + size > len(self.data):
            raise LayoutError(f"{name}: the message ends at byte {len(self.data)}, "
                              f"the field needs {self.pos + size}")
        self.names.append(name)
        self.formats.append(fmt)
        self.offsets.append(self.pos)
        self.pos += size

    def _length(self, name: str) -> int:
        """A u32 length/size field: laid out, checked against the template's value."""
        self._align(4)
        if self.pos + 4 > len(self.data):
            raise LayoutError(f"{name}: the message ends at byte {len(self.data)}")
        value = int.from_bytes(self.data[self.pos:self.pos + 4], "little")
        self.checks.append((name, value))
        self._add(name, "<u4", 4)
        return value

    def _string(self, name: str) -> None:
        n = self._length(f"{name}.len")  # includes the terminating NUL
        if n < 1 or self.pos + n > len(self.data):
            raise LayoutError(f"{name}: string length {n} does not fit the message")
        if n > 1:
            self._add(name, f"S{n - 1}", n - 1)
        self.pos += 1

    def _primitive(self, name: str, typ: str, count: int | None = None) -> None:
        if typ == "string":
            for k in range(count if count is not None else 1):
                self._string(name if count is None else f"{name}[{k}]")
            return
        fmt = _PRIMITIVES.get(typ)
        if fmt is None:
            raise LayoutError(f"{name}: type {typ!r} has no fixed numpy layout here")
        size = np.dtype(fmt).itemsize
        if count is None:
            self._align(size)
            self._add(name, fmt, size)
        elif count:
            self._align(size)
            self._add(name, (fmt, (count,)), size * count)
        if typ == "bool":
            self.bools.add(name)

    def _field(self, name: str, desc) -> None:
        kind, args = desc
        if kind == Nodetype.BASE:
            self._primitive(name, args[0])
        elif kind == Nodetype.NAME:
            self.message(args, name)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            sub = args[0]
            count = args[1] if kind == Nodetype.ARRAY else self._length(f"{name}.size")
            if sub[0] == Nodetype.BASE:
                self._primitive(name, sub[1][0], count)
            else:
                for k in range(count):
                    self.message(sub[1], f"{name}[{k}]")
        else:  # pragma: no cover - the type system has no other node types
            raise LayoutError(f"{name}: unknown field kind {kind!r}")

    def message(self, typename: str, prefix: str = "") -> None:
        for fname, desc in self.store.get_msgdef(typename).fields:
            self._field(f"{prefix}.{fname}" if prefix else fname, desc)


def cdr_layout(store, msgtype: str, template: bytes) -> Layout:
    """The layout of the messages of ``msgtype`` that have ``template``'s lengths.

    Parameters
    ----------
    store : rosbags Typestore
        Holds the message definitions (:func:`maglev_analysis.bagio.typestore`).
    msgtype : str
        ``pkg/msg/Type``.
    template : bytes
        One serialized message (CDR, encapsulation header included).

    Returns
    -------
    Layout

    Raises
    ------
    LayoutError
        Big-endian or XCDR2 encapsulation, a type without a fixed numpy
        layout (``wstring``, ``float128``), or a template that its type does
        not describe (too short, or more than 3 bytes of padding left over,
        the tolerance of rosbags' deserializer).
    """
    data = bytes(template)
    if len(data) < 4 or data[:2] != _CDR_LE:
        raise LayoutError(f"{msgtype}: encapsulation {data[:4]!r}: only little-endian CDR is "
                          "decoded in bulk")
    walk = _Walk(store, data)
    walk.names.append("_encapsulation")
    walk.formats.append("<u2")
    walk.offsets.append(0)
    walk.checks.append(("_encapsulation", int.from_bytes(data[:2], "little")))
    walk.message(msgtype)
    if not 0 <= len(data) - walk.pos <= 3:
        raise LayoutError(f"{msgtype}: {len(data)} bytes, the layout ends at {walk.pos}")
    dtype = np.dtype({"names": walk.names, "formats": walk.formats, "offsets": walk.offsets,
                      "itemsize": len(data)})
    return Layout(msgtype, len(data), dtype, tuple(walk.checks), frozenset(walk.bools))


def decode(layout: Layout, rows: np.ndarray, fields: Iterable[str]) -> dict[str, np.ndarray]:
    """The ``fields`` of ``(n, size)`` byte rows of messages that have ``layout``.

    Bool fields come out as numpy bool, the others in their CDR type
    (``uint64`` seq, ``int32`` sec, ``float64``, ...), arrays as ``(n, k)``.
    """
    view = np.ascontiguousarray(rows).view(layout.dtype).reshape(-1)
    out = {}
    for name in fields:
        if name not in layout.dtype.names:
            raise KeyError(f"{layout.msgtype} has no field {name!r} "
                           f"(fields: {', '.join(n for n in layout.dtype.names if not n.startswith('_'))})")
        col = view[name]
        if col.dtype.kind == "S":
            raise KeyError(f"{layout.msgtype}.{name}: strings are not decoded in bulk")
        out[name] = (col != 0) if name in layout.bools else np.array(col)
    return out


@dataclass
class TopicColumns:
    """The messages of one topic as columns, in rosbags' order.

    ``log_time``: receive time stamps (ns, int64); ``fields``: one array per
    requested field (first axis: the messages); ``data``: the serialized
    messages (bytes), only for topics asked for raw.
    """

    topic: str
    msgtype: str = ""
    log_time: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    data: list[bytes] | None = None

    def __len__(self) -> int:
        return int(self.log_time.size)


#: the two fields of a ``header.stamp``, as :func:`read_columns` takes them
STAMP = ("header.stamp.sec", "header.stamp.nanosec")


def stamps(c: TopicColumns) -> np.ndarray:
    """``header.stamp`` in s of each message of ``c``, as
    :func:`maglev_ros.stamps.stamp_seconds` computes it (the two :data:`STAMP` columns are
    taken out of ``c.fields``: their memory is freed)."""
    sec = c.fields.pop(STAMP[0]).astype(np.float64)
    return sec + 1e-9 * c.fields.pop(STAMP[1]).astype(np.float64)


class _Collector:
    """Per topic: the decoded pieces (one per batch of chunks) of every file, in rosbags' order.

    A file's pieces are kept as they are when their receive times are already
    in order (the recorder writes them so: no copy); otherwise that file's
    pieces are concatenated and stably sorted (a copy of one file only).
    :meth:`result` concatenates the pieces field by field and frees each
    field's pieces as it goes, so the peak memory is the columns plus one
    field, not twice the columns.
    """

    def __init__(self, topic: str, fields: tuple[str, ...] | None):
        self.topic = topic
        self.fields = fields
        self.msgtype = ""
        self.pieces: list[tuple[np.ndarray, dict[str, np.ndarray], list | None]] = []
        self._file: list[tuple[np.ndarray, dict[str, np.ndarray], list | None]] = []
        self.layouts: dict[int, list[Layout]] = {}

    def add(self, log_time: np.ndarray, cols: dict[str, np.ndarray] | None, data: list | None) -> None:
        """One piece of the current file: receive times (ns), the decoded fields or the raw data."""
        self._file.append((log_time.astype(np.int64, copy=False), dict(cols or {}), data))

    def end_file(self, sort: bool = True) -> None:
        """Close one file's messages: stable by receive time (rosbags' order) unless ``sort`` is False."""
        pieces, self._file = self._file, []
        if not pieces:
            return
        times = [p[0] for p in pieces]
        ordered = all(bool(np.all(t[1:] >= t[:-1])) for t in times) and all(
            a[-1] <= b[0] for a, b in zip(times[:-1], times[1:]) if a.size and b.size)
        if not sort or ordered:  # a stable sort would be the identity
            self.pieces.extend(pieces)
            return
        t = np.concatenate(times)
        order = np.argsort(t, kind="stable")
        cols = {n: np.concatenate([p[1][n] for p in pieces])[order] for n in self.fields or ()}
        data = None
        if self.fields is None:
            flat = [d for p in pieces for d in p[2]]
            data = [flat[i] for i in order]
        self.pieces.append((t[order], cols, data))

    def result(self, store) -> TopicColumns:
        """The topic's columns (the pieces are consumed: call once)."""
        out = TopicColumns(self.topic, self.msgtype)
        pieces, self.pieces = self.pieces, []
        if pieces:
            out.log_time = np.concatenate([p[0] for p in pieces])
            for n in self.fields or ():
                out.fields[n] = np.concatenate([p[1][n] for p in pieces])
                for p in pieces:  # free this field's pieces before the next field is joined
                    del p[1][n]
            if self.fields is None:
                out.data = [d for p in pieces for d in p[2]]
        elif self.fields is None:
            out.data = []
        elif self.msgtype:
            out.fields = {n: _empty_field(store, self.msgtype, n) for n in self.fields}
        return out


def _empty_field(store, msgtype: str, name: str) -> np.ndarray:
    """A field of no messages: shape ``(0,)``, or ``(0, k)`` for a fixed array of k."""
    desc = (Nodetype.NAME, msgtype)
    for part in name.split("."):
        fields = dict(store.get_msgdef(desc[1]).fields) if desc[0] == Nodetype.NAME else {}
        if part not in fields:
            raise KeyError(f"{msgtype} has no field {name!r}")
        desc = fields[part]
    if desc[0] == Nodetype.BASE:
        typ = desc[1][0]
        return np.zeros(0, dtype=bool if typ == "bool" else _PRIMITIVES.get(typ, "O"))
    if desc[0] == Nodetype.ARRAY and desc[1][0][0] == Nodetype.BASE:
        typ = desc[1][0][1][0]
        return np.zeros((0, desc[1][1]), dtype=bool if typ == "bool" else _PRIMITIVES.get(typ, "O"))
    return np.zeros(0, dtype="O")


def _gather(buf: np.ndarray, starts: np.ndarray, size: int) -> np.ndarray:
    """``(n, size)`` bytes of ``buf`` from each of ``starts`` (one row copy each: the rows of a
    read-only strided view of ``buf`` with a row starting at every byte)."""
    windows = np.lib.stride_tricks.as_strided(buf, shape=(buf.size - size + 1, size), strides=(1, 1),
                                              writeable=False)
    return windows[starts]


def _decode_rows(store, col: _Collector, rows: np.ndarray) -> dict[str, np.ndarray]:
    """Decode byte rows of one size (messages of ``col``'s topic), layouts as needed."""
    n, size = rows.shape
    out: dict[str, np.ndarray] = {}
    todo = np.ones(n, dtype=bool)
    layouts = col.layouts.setdefault(size, [])
    if layouts:  # the common case: every row has the layout of the last chunk
        layout = layouts[-1]
        if layout.matches(rows).all():
            return decode(layout, rows, col.fields)
    k = 0
    while todo.any():
        if k == len(layouts):  # a new layout from the first message no layout describes
            layouts.append(cdr_layout(store, col.msgtype, rows[int(np.argmax(todo))].tobytes()))
        layout = layouts[k]
        k += 1
        sel = todo & layout.matches(rows)
        if not sel.any():
            continue
        vals = decode(layout, rows[sel], col.fields)
        for name, v in vals.items():
            if name not in out:
                out[name] = np.zeros((n, *v.shape[1:]), dtype=v.dtype)
            elif out[name].shape[1:] != v.shape[1:]:
                raise LayoutError(f"{col.topic}: field {name} changes its shape between messages "
                                  f"({out[name].shape[1:]} and {v.shape[1:]})")
            out[name][sel] = v
        todo &= ~sel
    return out


def _chunk_messages(store, collectors: dict[int, _Collector], buf: np.ndarray,
                    index: dict[int, np.ndarray]) -> None:
    """The messages of the wanted channels in one decompressed chunk (offsets from its index)."""
    for cid, offsets in index.items():
        col = collectors[cid]
        starts = np.sort(offsets.astype(np.intp))
        if starts.size == 0:
            continue
        head = _gather(buf, starts, _MESSAGE_HEAD)  # opcode, length, channel, sequence, times
        if (head[:, 0] != _OP_MESSAGE).any() or (head[:, 9:11].copy().view("<u2")[:, 0] != cid).any():
            raise LayoutError(f"{col.topic}: the chunk's message index does not point at its "
                              "message records")
        log_time = head[:, 15:23].copy().view("<i8")[:, 0]  # ns since the epoch: < 2**63
        sizes = head[:, 1:9].copy().view("<u8")[:, 0].astype(np.intp) - (_MESSAGE_HEAD - 9)
        if col.fields is None:
            data = [buf[s + _MESSAGE_HEAD:s + _MESSAGE_HEAD + z].tobytes() for s, z in zip(starts, sizes)]
            col.add(log_time, None, data)
            continue
        if (sizes == sizes[0]).all():  # the common case: one size
            col.add(log_time, _decode_rows(store, col, _gather(buf, starts + _MESSAGE_HEAD, int(sizes[0]))),
                    None)
            continue
        cols: dict[str, np.ndarray] = {}
        for size in np.unique(sizes):
            sel = sizes == size
            vals = _decode_rows(store, col, _gather(buf, starts[sel] + _MESSAGE_HEAD, int(size)))
            for name, v in vals.items():
                if name not in cols:
                    cols[name] = np.zeros((starts.size, *v.shape[1:]), dtype=v.dtype)
                cols[name][sel] = v
        col.add(log_time, cols, None)


#: decompressed chunk bytes decoded together: the numpy work per call grows with the
#: messages, its Python overhead does not (a chunk holds ~0.1-0.5 s of messages). The
#: batch and its gathered rows are the reading's transient memory (16 MiB: no less peak
#: memory measured, docs/recording.md)
BATCH_BYTES = 64 * 2**20


class _Batch:
    """Consecutive decompressed chunks of one file, decoded as one buffer (offsets shifted)."""

    def __init__(self) -> None:
        self.bufs: list[bytes] = []
        self.index: dict[int, list[np.ndarray]] = {}
        self.size = 0

    def add(self, data: bytes, index: dict[int, np.ndarray]) -> None:
        for cid, offsets in index.items():
            self.index.setdefault(cid, []).append(offsets.astype(np.intp) + self.size)
        self.bufs.append(data)
        self.size += len(data)

    def decode(self, store, by_channel: dict[int, _Collector]) -> None:
        bufs, index = self.bufs, self.index
        self.__init__()
        if bufs:
            joined = b"".join(bufs)
            del bufs[:]  # the chunks' own bytes go before the decoding's copies are made
            buf = np.frombuffer(joined, dtype=np.uint8)
            _chunk_messages(store, by_channel, buf, {c: np.concatenate(v) for c, v in index.items()})


def _message_index(region: bytes, start: int, offsets: Mapping[int, int],
                   wanted: Iterable[int]) -> dict[int, np.ndarray]:
    """The message offsets of the wanted channels from a chunk's MessageIndex records.

    ``region``: the file's bytes from ``start`` (the end of the chunk) over its
    message indexes; a MessageIndex record is opcode (1), length (8), channel
    id (2), records length (4), then (log time, offset) u64 pairs.
    """
    out = {}
    for cid in wanted:
        pos = offsets[cid] - start
        if region[pos] != _OP_MESSAGE_INDEX or int.from_bytes(region[pos + 9:pos + 11], "little") != cid:
            raise LayoutError(f"channel {cid}: no message index record at file offset {offsets[cid]}")
        nbytes = int.from_bytes(region[pos + 11:pos + 15], "little")
        pairs = np.frombuffer(region, dtype="<u8", count=nbytes // 8, offset=pos + 15)
        out[cid] = pairs[1::2]
    return out


def _read_mcap(path: Path, store, collectors: dict[str, _Collector]) -> None:
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
        if summary is None:
            raise LayoutError(f"{path}: no summary (cut short? `./maglev bag recover`)")
        by_channel: dict[int, _Collector] = {}
        batch = _Batch()
        for cid, ch in summary.channels.items():
            col = collectors.get(ch.topic)
            if col is None:
                continue
            if ch.message_encoding != "cdr":
                raise LayoutError(f"{ch.topic}: message encoding {ch.message_encoding!r}, not cdr")
            schema = summary.schemas.get(ch.schema_id)
            msgtype = schema.name if schema is not None else ""
            if col.msgtype and msgtype != col.msgtype:
                raise LayoutError(f"{ch.topic}: type {msgtype} here, {col.msgtype} before")
            col.msgtype = msgtype
            by_channel[cid] = col
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            if not ci.message_index_offsets:
                raise LayoutError(f"{path}: a chunk at {ci.chunk_start_offset} without message indexes")
            wanted = [c for c in ci.message_index_offsets if c in by_channel]
            if not wanted:
                continue
            fh.seek(ci.chunk_start_offset + 9)  # the Chunk record's opcode and length
            chunk = Chunk.read(ReadDataStream(fh))
            stream, length = get_chunk_data_stream(chunk, validate_crc=False)
            start = min(ci.message_index_offsets.values())  # the indexes follow the chunk
            fh.seek(start)
            region = fh.read(ci.message_index_length)
            batch.add(stream.read(length), _message_index(region, start, ci.message_index_offsets, wanted))
            if batch.size >= BATCH_BYTES:
                batch.decode(store, by_channel)
        batch.decode(store, by_channel)
        for col in collectors.values():
            col.end_file()


def _mcap_files(path: Path) -> list[Path] | None:
    """The MCAP files of a bag in rosbags' order, or None when it is not an MCAP bag."""
    if path.is_file():
        return [path] if path.suffix == ".mcap" else None
    info = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))
    info = info["rosbag2_bagfile_information"]
    if info.get("storage_identifier") != "mcap":
        return None
    return [path / Path(p).name for p in info.get("relative_file_paths") or []]


def _read_rosbags(path: Path, store, collectors: dict[str, _Collector]) -> None:
    """Any other bag: rosbags' reader and deserialiser, message by message."""
    from rosbags.rosbag2 import Reader

    from . import bagio

    datas: dict[str, list] = {t: [] for t in collectors}
    times: dict[str, list] = {t: [] for t in collectors}
    for topic, stamp, data in bagio.read_messages(path, list(collectors), store=store, raw=True):
        datas[topic].append(bytes(data))
        times[topic].append(stamp)
    with Reader(bagio._reader_path(path)) as reader:
        for c in reader.connections:
            if c.topic in collectors:
                collectors[c.topic].msgtype = c.msgtype
    for topic, col in collectors.items():
        if not datas[topic]:
            continue
        t = np.asarray(times[topic], dtype=np.int64)
        if col.fields is None:
            col.add(t, None, datas[topic])
        else:
            col.add(t, _fields_by_deserializing(store, col.msgtype, datas[topic], col.fields), None)
        col.end_file(sort=False)  # rosbags' order already


def _fields_by_deserializing(store, msgtype: str, datas: list, fields: tuple[str, ...]) -> dict:
    msgs = [store.deserialize_cdr(d, msgtype) for d in datas]
    out = {}
    for name in fields:
        vals = []
        for m in msgs:
            v = m
            for part in name.split("."):
                v = getattr(v, part)
            vals.append(v)
        out[name] = np.asarray(vals)
    return out


def release_free_memory() -> None:
    """Give the C heap's free pages back to the system (glibc ``malloc_trim``; elsewhere a no-op).

    The decoding allocates and frees many arrays of a few MiB (the pieces of
    every batch) from the heap, and the heap keeps the pages of the freed ones:
    without this the process's resident memory stayed near twice its live
    arrays through the rest of ``analyze`` (docs/recording.md, "Memory").
    """
    import ctypes
    import ctypes.util

    try:
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass


#: the readers of :func:`read_columns`
READERS = ("mcap", "rosbags")


def read_columns(path: os.PathLike | str, topics: Mapping[str, Iterable[str] | None],
                 store=None, reader: str = "mcap") -> dict[str, TopicColumns]:
    """Read the given topics of a bag as columns, in one pass over its files.

    Parameters
    ----------
    path : path
        A complete bag directory (``metadata.yaml``) or one ``.mcap`` file.
    topics : mapping
        Topic name -> field paths to decode (``"seq"``, ``"header.stamp.sec"``,
        ``"state"``), or None for the serialized messages themselves
        (:attr:`TopicColumns.data`, for the few messages that are best
        deserialized by rosbags, such as ``/diagnostics``).
    store : rosbags Typestore, optional
        Default :func:`maglev_analysis.bagio.typestore`.
    reader : {"mcap", "rosbags"}
        ``mcap``: decoded in bulk (a bag that is not MCAP, or a message no
        fixed layout describes, falls back to rosbags with a warning);
        ``rosbags``: every message deserialized by rosbags (the reference).

    Returns
    -------
    dict
        Topic -> :class:`TopicColumns` (empty for a topic the bag lacks).
    """
    from maglev_model.validation import check_choice

    from . import bagio

    check_choice("reader", reader, READERS)
    store = store or bagio.typestore()
    p = Path(path)
    collectors = {t: _Collector(t, None if f is None else tuple(f)) for t, f in topics.items()}
    files = _mcap_files(p) if reader == "mcap" else None
    if files is None:
        _read_rosbags(p, store, collectors)
        return {t: c.result(store) for t, c in collectors.items()}
    try:
        for f in files:
            _read_mcap(f, store, collectors)
    except LayoutError as exc:
        warnings.warn(f"{p}: {exc}; reading it message by message with rosbags (slow)", stacklevel=2)
        collectors = {t: _Collector(t, c.fields) for t, c in collectors.items()}
        _read_rosbags(p, store, collectors)
    out = {t: c.result(store) for t, c in collectors.items()}
    release_free_memory()
    return out
