"""rosbag2 input/output with the ``rosbags`` library (no rclpy).

- :func:`typestore` : the ROS 2 Jazzy type store plus the ``maglev_msgs``
  definitions, parsed from the installed ``share/maglev_msgs/msg/*.msg`` (or
  the repository's ``src/maglev_msgs/msg`` when nothing is installed), so that
  message definitions and RIHS01 type hashes written into a bag are the real
  ones and any rosbag2 reader can decode the messages.
- :func:`read_messages` / :func:`topic_counts` : iterate a bag (directory,
  one file, or several split files) and deserialize with that type store.
- :func:`salvage` : recover the complete chunks of an MCAP file that was
  never closed (recorder killed with SIGKILL, power loss) into a new bag.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

__all__ = [
    "MSG_PACKAGES",
    "find_msg_dir",
    "read_messages",
    "salvage",
    "topic_counts",
    "typestore",
]

#: Message packages of this workspace registered on top of the Jazzy store.
MSG_PACKAGES: tuple[str, ...] = ("maglev_msgs",)

_CACHE: dict[tuple[str, ...], Any] = {}


def find_msg_dir(package: str) -> Path | None:
    """Directory holding ``<package>``'s ``.msg`` files (installed share first)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # pragma: no cover - ament_index_python ships with rclpy
        pass
    else:
        try:
            candidate = Path(get_package_share_directory(package)) / "msg"
        except (PackageNotFoundError, ValueError, LookupError, OSError):
            candidate = None
        if candidate is not None and candidate.is_dir() and any(candidate.glob("*.msg")):
            return candidate
    for parent in Path(__file__).resolve().parents:
        candidate = parent / "src" / package / "msg"
        if candidate.is_dir() and any(candidate.glob("*.msg")):
            return candidate
    return None


def msg_types_from_dir(package: str, directory: Path) -> dict[str, Any]:
    """Parse every ``<Type>.msg`` of ``directory`` as ``<package>/msg/<Type>``."""
    types: dict[str, Any] = {}
    for path in sorted(Path(directory).glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(encoding="utf-8"), f"{package}/msg/{path.stem}"))
    return types


def typestore(packages: Iterable[str] = MSG_PACKAGES, extra_dirs: dict[str, os.PathLike] | None = None):
    """Jazzy type store with this workspace's messages registered (cached).

    Raises ``LookupError`` when a package's ``.msg`` files cannot be found.
    """
    key = tuple(packages) + tuple(sorted((extra_dirs or {}).items()))
    if key in _CACHE:
        return _CACHE[key]
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for pkg in packages:
        directory = (extra_dirs or {}).get(pkg) or find_msg_dir(pkg)
        if directory is None:
            raise LookupError(f"message package {pkg!r}: no share/{pkg}/msg/*.msg found (is it built?)")
        types.update(msg_types_from_dir(pkg, Path(directory)))
    store.register(types)
    _CACHE[key] = store
    return store


def register_package(store, package: str) -> bool:
    """Register ``package``'s installed ``.msg`` files in ``store``; False when not found."""
    directory = find_msg_dir(package)
    if directory is None:
        return False
    store.register(msg_types_from_dir(package, directory))
    return True


def _reader_path(path: os.PathLike | str) -> Path:
    p = Path(path)
    if p.is_dir() and not (p / "metadata.yaml").is_file():
        raise FileNotFoundError(f"{p}: not a rosbag2 directory (no metadata.yaml); "
                                "if the recorder was killed, run maglev_analysis.bagio.salvage")
    return p


def topic_counts(path: os.PathLike | str) -> dict[str, int]:
    """Message count per topic from the bag's metadata."""
    with Reader(_reader_path(path)) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def read_messages(path: os.PathLike | str, topics: Iterable[str] | None = None,
                  store=None, raw: bool = False) -> Iterator[tuple[str, int, Any]]:
    """Yield ``(topic, receive_time_ns, message)`` in time order per file.

    ``topics`` filters by exact topic name; messages of types the store does
    not know are skipped when deserializing (``raw=True`` yields bytes).
    """
    store = store or typestore()
    wanted = set(topics) if topics is not None else None
    with Reader(_reader_path(path)) as reader:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        for conn, stamp, data in reader.messages(connections=conns):
            if raw:
                yield conn.topic, stamp, data
                continue
            try:
                msg = store.deserialize_cdr(data, conn.msgtype)
            except KeyError:
                continue
            yield conn.topic, stamp, msg


# ----------------------------------------------------------------------------
# salvage of an MCAP file that was never closed

_MAGIC = b"\x89MCAP0\r\n"


def _mcap_string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    pos += 4
    return bytes(buf[pos:pos + n]).decode("utf-8"), pos + n


def _mcap_bytes(buf: memoryview, pos: int, width: str = "<I") -> tuple[bytes, int]:
    (n,) = struct.unpack_from(width, buf, pos)
    pos += struct.calcsize(width)
    return bytes(buf[pos:pos + n]), pos + n


def _scan_records(buf: memoryview, pos: int, end: int) -> Iterator[tuple[int, memoryview]]:
    while pos + 9 <= end:
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        start = pos + 9
        if start + length > end:
            return  # truncated record: the file ends here
        yield op, buf[start:start + length]
        pos = start + length


def salvage_mcap_records(path: os.PathLike | str) -> tuple[dict, dict, list]:
    """Parse a possibly truncated MCAP file written by ``rosbags``.

    Returns ``(schemas, channels, messages)``: schemas ``{id: (name,
    encoding, data)}``, channels ``{id: (topic, schema_id, encoding,
    metadata)}``, messages ``[(channel_id, log_time_ns, data)]`` from every
    complete record (top-level and inside complete, uncompressed chunks).
    """
    data = Path(path).read_bytes()
    buf = memoryview(data)
    if bytes(buf[:8]) != _MAGIC:
        raise ValueError(f"{path}: not an MCAP file")
    schemas: dict[int, tuple[str, str, bytes]] = {}
    channels: dict[int, tuple[str, int, str, dict]] = {}
    messages: list[tuple[int, int, bytes]] = []

    def handle(op: int, rec: memoryview) -> None:
        if op == 0x03:  # schema
            (sid,) = struct.unpack_from("<H", rec, 0)
            name, pos = _mcap_string(rec, 2)
            enc, pos = _mcap_string(rec, pos)
            body, _ = _mcap_bytes(rec, pos)
            schemas[sid] = (name, enc, body)
        elif op == 0x04:  # channel
            cid, sid = struct.unpack_from("<HH", rec, 0)
            topic, pos = _mcap_string(rec, 4)
            enc, pos = _mcap_string(rec, pos)
            (mlen,) = struct.unpack_from("<I", rec, pos)
            pos += 4
            meta: dict[str, str] = {}
            stop = pos + mlen
            while pos < stop:
                k, pos = _mcap_string(rec, pos)
                v, pos = _mcap_string(rec, pos)
                meta[k] = v
            channels[cid] = (topic, sid, enc, meta)
        elif op == 0x05:  # message
            cid, _seq, log_time, _pub = struct.unpack_from("<HIQQ", rec, 0)
            messages.append((cid, log_time, bytes(rec[22:])))
        elif op == 0x06:  # chunk
            pos = 8 + 8 + 8 + 4
            comp, pos = _mcap_string(rec, pos)
            (clen,) = struct.unpack_from("<Q", rec, pos)
            pos += 8
            if comp != "" or pos + clen > len(rec):
                return
            inner = rec[pos:pos + clen]
            for iop, irec in _scan_records(inner, 0, len(inner)):
                handle(iop, irec)

    for op, rec in _scan_records(buf, 8, len(buf)):
        if op == 0x01:  # header
            continue
        if op == 0x02:  # footer: the file was closed after all
            break
        handle(op, rec)
    return schemas, channels, messages


def salvage(source: os.PathLike | str, destination: os.PathLike | str) -> int:
    """Write the recoverable messages of an unclosed ``.mcap`` file as a new bag.

    ``source`` is the ``.mcap`` file (or a directory holding exactly one);
    ``destination`` a bag directory that must not exist. Returns the number
    of messages recovered. Only complete MCAP chunks survive (the ``rosbags``
    writer keeps up to 1 MiB of messages in memory before writing a chunk).
    """
    src = Path(source)
    if src.is_dir():
        files = sorted(src.glob("*.mcap"))
        if len(files) != 1:
            raise ValueError(f"{src}: expected exactly one .mcap file, found {len(files)}")
        src = files[0]
    schemas, channels, messages = salvage_mcap_records(src)
    store = typestore()
    with Writer(Path(destination), version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for cid, (topic, sid, enc, _meta) in sorted(channels.items()):
            if sid not in schemas:
                continue
            name, _senc, body = schemas[sid]
            msgtype = name
            try:
                rihs = store.hash_rihs01(msgtype)
            except KeyError:
                continue
            conns[cid] = writer.add_connection(topic, msgtype, msgdef=body.decode("utf-8"),
                                               rihs01=rihs, serialization_format=enc)
        count = 0
        for cid, stamp, data in messages:
            if cid in conns:
                writer.write(conns[cid], stamp, data)
                count += 1
    return count
