"""rosbag2 input/output with the ``rosbags`` library (no rclpy).

- :func:`typestore` : the ROS 2 Jazzy type store plus the ``maglev_msgs``
  definitions, parsed from the installed ``share/maglev_msgs/msg/*.msg`` (or
  the repository's ``src/maglev_msgs/msg`` when nothing is installed), so that
  message definitions and RIHS01 type hashes written into a bag are the real
  ones and any rosbag2 reader can decode the messages.
- :func:`read_messages` / :func:`topic_counts` : iterate a bag (directory,
  one file, or several split files) and deserialize with that type store.

A bag whose recorder was killed is made readable by
:func:`maglev_analysis.bagtools.recover` (``./maglev bag recover DIR``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

__all__ = [
    "MSG_PACKAGES",
    "find_msg_dir",
    "read_messages",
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
                                f"if its recorder was killed, run `./maglev bag recover {p}`")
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
