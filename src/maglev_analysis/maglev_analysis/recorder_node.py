"""Node ``recorder``: record topics of the graph into a rosbag2 bag (rosbags).

Subscriptions are *raw* (``create_subscription(..., raw=True)``): the
callback receives the CDR bytes as they came off the wire and only puts
``(topic, receive time, bytes)`` into a bounded queue; a writer thread
drains the queue into :class:`maglev_analysis.bagwriter.SplitBagWriter`
(MCAP files written by the ``mcap`` library, one per split). No message is
deserialized or re-serialized in Python, and a slow disk never blocks the
executor: when the queue is full the message is dropped and counted. Drops,
queue depth and bag state are published on ``/diagnostics`` (target: zero
drops).

Message definitions: the type store is the Jazzy store plus every
``maglev_msgs`` ``.msg`` of the installed share directory
(:func:`maglev_analysis.bagio.typestore`), so each connection carries the
full definition and RIHS01 hash and any rosbag2 reader can decode it.

Topic types: a configured topic is ``name`` or ``name:pkg/msg/Type``. The
contract's topics (docs/architecture.md) have known types and are
subscribed at start; any other topic is subscribed once it appears in the
graph (checked every ``discovery_period``).

Shutdown: SIGINT and SIGTERM are handled explicitly (``maglev_ros.run``):
the node stops taking messages, the writer drains the queue, closes the
open file and writes ``metadata.yaml``. Against SIGKILL/power loss the open
file's chunk in progress is written every ``chunk_period`` seconds, so a
killed recording loses at most that much once ``./maglev bag recover`` has
rebuilt it (see docs/recording.md for the measured bound).
"""

from __future__ import annotations

import importlib
import os
import queue
import struct
import sys
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)

from maglev_ros import qos as maglev_qos
from maglev_ros.params import ParamSpec, declare_parameters
from maglev_ros.run import EXECUTOR_ENV, make_executor, print_help, spin_node, wants_help

from . import bagio
from .bagwriter import SplitBagWriter

#: Types of the topics of docs/architecture.md, by (relative) name.
KNOWN_TYPES: dict[str, str] = {
    "raw_sample": "maglev_msgs/msg/RawSample",
    "ground_truth": "maglev_msgs/msg/GroundTruth",
    "state_estimate": "maglev_msgs/msg/StateEstimate",
    "actuator_command": "maglev_msgs/msg/ActuatorCommand",
    "controller_status": "maglev_msgs/msg/ControllerStatus",
    "move_progress": "maglev_msgs/msg/MoveProgress",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/rosout": "rcl_interfaces/msg/Log",
}

#: Topics published best effort in this graph (maglev_ros.qos.CLOCK).
BEST_EFFORT = {"/clock"}

#: Topics with many publishers (sequence gaps are meaningless there).
MULTI_PUBLISHER = {"/diagnostics", "/rosout", "/parameter_events"}

DEFAULT_TOPICS = [
    "raw_sample", "ground_truth", "state_estimate", "actuator_command",
    "controller_status", "move_progress", "/diagnostics",
]


def _check_topics(value: Any) -> str | None:
    for entry in value:
        name = str(entry).split(":", 1)[0]
        if not name or " " in name:
            return f"topics = {list(value)!r}: expected names 'topic' or 'topic:pkg/msg/Type'"
        if ":" in str(entry) and str(entry).split(":", 1)[1].count("/") != 2:
            return f"topics = {list(value)!r}: expected a type of the form pkg/msg/Type after ':'"
    return None


SPECS = [
    ParamSpec("topics", DEFAULT_TOPICS,
              "topics to record: 'name' (type known or discovered) or 'name:pkg/msg/Type'",
              read_only=True, check=_check_topics),
    ParamSpec("output_dir", "bags", "directory in which the bag directory is created",
              read_only=True),
    ParamSpec("bag_name", "", "bag directory name; '' = maglev_<YYYYmmdd_HHMMSS>", read_only=True),
    ParamSpec("split_size", 0.0, "close the current file after this much message data, 0 = off",
              "MiB", 0.0, 1.0e6),
    ParamSpec("split_duration", 60.0, "close the current file after this receive-time span, 0 = off",
              "s", 0.0, 86400.0),
    ParamSpec("chunk_period", 0.5,
              "write the MCAP chunk in progress after this wall time or receive-time span: the "
              "bound on what a SIGKILL loses", "s", 0.01, 10.0),
    ParamSpec("queue_size", 50000, "messages held between the subscriptions and the writer thread",
              "", 10, 10000000, read_only=True),
    ParamSpec("qos_depth", 1000, "history depth of each recorder subscription", "", 1, 100000,
              read_only=True),
    ParamSpec("fsync", True, "fsync every written chunk, closed file and the metadata (power loss)",
              read_only=True),
    ParamSpec("discovery_period", 1.0, "how often topics of unknown type are looked up", "s",
              0.05, 60.0, read_only=True),
    ParamSpec("diagnostics_period", 1.0, "period of the /diagnostics status", "s", 0.05, 60.0,
              read_only=True),
]

SUMMARY = """\
Record topics into a rosbag2 bag of MCAP files without deserializing them.
Stops cleanly on SIGINT/SIGTERM (metadata written); writes its chunk every
chunk_period seconds so that a SIGKILL loses at most that (after
./maglev bag recover). The bag is <output_dir>/<bag_name>/ with one file
<bag_name>_<n>.mcap per split_duration or split_size.
"""


#: Types whose ``uint64 seq`` (one per sample) follows the header: gaps in it
#: are messages lost before the recorder (counted without deserializing).
SEQ_AFTER_HEADER = {
    "maglev_msgs/msg/RawSample", "maglev_msgs/msg/GroundTruth", "maglev_msgs/msg/StateEstimate",
    "maglev_msgs/msg/ActuatorCommand",
}

_U32 = struct.Struct("<I")
_U64_LE = struct.Struct("<Q")
_U64_BE = struct.Struct(">Q")


def header_seq(data: bytes) -> int | None:
    """The ``seq`` field right after ``std_msgs/Header`` in a CDR message (None if short).

    CDR: 4-byte encapsulation header, then ``stamp`` (int32 sec, uint32
    nanosec), ``frame_id`` (uint32 length incl. NUL + bytes), then the
    uint64 aligned to 8 bytes from the start of the payload.
    """
    if len(data) < 24:
        return None
    little = data[1] & 1
    (n,) = _U32.unpack_from(data, 12) if little else struct.unpack_from(">I", data, 12)
    off = 12 + n  # payload offset (after the 4-byte encapsulation header)
    off = (off + 7) & ~7
    if 4 + off + 8 > len(data):
        return None
    return (_U64_LE if little else _U64_BE).unpack_from(data, 4 + off)[0]


def _message_class(msgtype: str):
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class _TopicState:
    __slots__ = ("name", "msgtype", "handle", "received", "dropped", "last_pub_seq", "gaps", "sub",
                 "track_gaps", "stride")

    def __init__(self, name: str, msgtype: str, handle: int) -> None:
        self.name = name
        self.msgtype = msgtype
        self.handle = handle
        self.received = 0
        self.dropped = 0
        self.last_pub_seq = None
        self.gaps = 0
        self.stride: int | None = None  # step of the message seq (peek path), learnt
        self.sub = None
        # DDS publication sequence numbers are per publisher: gaps only mean
        # lost messages on single-publisher topics (not /diagnostics, /rosout)
        self.track_gaps = name not in MULTI_PUBLISHER


class Recorder(Node):
    """The recorder node (see the module docstring)."""

    def __init__(self, with_info: bool = True, **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        self.values = declare_parameters(self, SPECS, self._on_change)
        v = self.values
        self.store = bagio.typestore()
        name = v["bag_name"] or datetime.now().strftime("maglev_%Y%m%d_%H%M%S")
        self.bag_path = Path(v["output_dir"]).expanduser() / name
        try:
            self.writer = SplitBagWriter(
                self.bag_path, self.store,
                split_size=int(v["split_size"] * 1024 * 1024), split_duration=v["split_duration"],
                chunk_period=v["chunk_period"], fsync=bool(v["fsync"]))
        except FileExistsError as exc:
            raise ValueError(f"bag_name = {name!r}: expected a new bag directory ({exc})") from exc
        except OSError as exc:
            raise ValueError(f"output_dir = {v['output_dir']!r}: expected a writable directory ({exc})") from exc
        self.writer.custom_data["maglev.recorder.node"] = self.get_fully_qualified_name()
        self.queue: queue.Queue = queue.Queue(maxsize=int(v["queue_size"]))
        self.topics: dict[str, _TopicState] = {}
        self.pending: dict[str, str | None] = {}
        self.accepting = True
        self.max_queue = 0
        self.writer_error: str | None = None
        self.use_sim_time = bool(self.get_parameter("use_sim_time").value)
        #: callbacks take the rmw MessageInfo (receive stamp, publication
        #: sequence numbers -> gap count); the events executor cannot pass it
        self.with_info = with_info
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._write_loop, name="bag-writer", daemon=True)
        self._thread.start()
        for entry in v["topics"]:
            topic, _, msgtype = str(entry).partition(":")
            resolved = self.resolve_topic_name(topic)
            msgtype = msgtype or KNOWN_TYPES.get(topic) or KNOWN_TYPES.get(resolved)
            self.pending[resolved] = msgtype or None
        self._subscribe_pending()
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", maglev_qos.STATUS)
        self.create_timer(v["discovery_period"], self._subscribe_pending)
        self.create_timer(v["diagnostics_period"], self._publish_diagnostics)
        self.get_logger().info(f"recording {sorted(self.pending) + sorted(self.topics)} to {self.bag_path}")
        self._closed = False

    # -- parameters -------------------------------------------------------------
    def _on_change(self, name: str, value: Any) -> None:
        if name == "split_size":
            self.writer.split_size = int(value * 1024 * 1024)
        elif name == "split_duration":
            self.writer.split_duration_ns = int(value * 1e9)
        elif name == "chunk_period":
            self.writer.chunk_period = float(value)

    # -- subscriptions ------------------------------------------------------------
    def _qos_for(self, topic: str) -> QoSProfile:
        reliability = ReliabilityPolicy.RELIABLE
        if topic in BEST_EFFORT:
            reliability = ReliabilityPolicy.BEST_EFFORT
        else:
            try:
                infos = self.get_publishers_info_by_topic(topic)
            except Exception:  # noqa: BLE001 - graph query is best effort
                infos = []
            if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
                reliability = ReliabilityPolicy.BEST_EFFORT
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(self.values["qos_depth"]),
                          reliability=reliability, durability=DurabilityPolicy.VOLATILE)

    def _subscribe_pending(self) -> None:
        if not self.pending or not self.accepting:
            return
        graph = None
        for topic, msgtype in list(self.pending.items()):
            if msgtype is None:
                if graph is None:
                    graph = dict(self.get_topic_names_and_types())
                types = graph.get(topic)
                if not types:
                    continue
                msgtype = types[0]
            if not self._subscribe(topic, msgtype):
                continue
            del self.pending[topic]

    def _subscribe(self, topic: str, msgtype: str) -> bool:
        try:
            self.store.hash_rihs01(msgtype)
        except KeyError:
            if not bagio.register_package(self.store, msgtype.split("/")[0]):
                self.get_logger().error(f"{topic}: type {msgtype} has no message definition; not recorded")
                return True  # give up on it
        try:
            cls = _message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().error(f"{topic}: cannot import {msgtype} ({exc}); not recorded")
            return True
        handle = self.writer_add_topic(topic, msgtype)
        state = _TopicState(topic, msgtype, handle)
        put = self.queue.put_nowait
        use_sim = self.use_sim_time
        clock = self.get_clock()

        now_ns = time.time_ns

        if self.with_info:
            def callback(data: bytes, info: dict, state: _TopicState = state) -> None:
                if not self.accepting:
                    return
                stamp = clock.now().nanoseconds if use_sim else info["received_timestamp"]
                state.received += 1
                seq = info.get("publication_sequence_number") if state.track_gaps else None
                if seq is not None:
                    last = state.last_pub_seq
                    if last is not None and seq > last + 1:
                        state.gaps += seq - last - 1
                    state.last_pub_seq = seq
                try:
                    put((state.handle, stamp, data))
                except queue.Full:
                    state.dropped += 1
        else:
            peek = msgtype in SEQ_AFTER_HEADER

            def callback(data: bytes, state: _TopicState = state) -> None:
                if not self.accepting:
                    return
                state.received += 1
                if peek:
                    q = header_seq(data)
                    last = state.last_pub_seq
                    if q is not None:
                        if last is not None and q > last:
                            # the stream's step (a decimated ground truth steps by n): the
                            # smallest step seen; a larger one is a gap of whole steps
                            step = q - last
                            if state.stride is None or step < state.stride:
                                state.stride = step
                            state.gaps += step // state.stride - 1
                        state.last_pub_seq = q
                try:
                    put((state.handle, clock.now().nanoseconds if use_sim else now_ns(), data))
                except queue.Full:
                    state.dropped += 1

        state.sub = self.create_subscription(cls, topic, callback, self._qos_for(topic), raw=True)
        self.topics[topic] = state
        return True

    def writer_add_topic(self, topic: str, msgtype: str) -> int:
        with self._lock:  # the writer thread may be between files
            return self.writer.add_topic(topic, msgtype)

    # -- writer thread --------------------------------------------------------------
    def _write_loop(self) -> None:
        """Writer thread: drain the queue into the bag; on stop, drain and close it.

        The bag's files are opened, chunked, rotated and closed in this
        thread only.
        """
        get = self.queue.get
        while True:
            try:
                item = get(timeout=0.05)
            except queue.Empty:
                item = None
                if self._stop.is_set():
                    break
            if self.writer_error is not None:
                continue  # keep draining so callbacks count drops, not block
            try:
                with self._lock:
                    if item is not None:
                        self.writer.write(*item)
                        # drain what is there without waking up per message
                        for _ in range(200):
                            try:
                                item = self.queue.get_nowait()
                            except queue.Empty:
                                break
                            self.writer.write(*item)
                    self.writer.poll()
            except Exception as exc:  # noqa: BLE001 - report on diagnostics, keep node alive
                self.writer_error = f"{type(exc).__name__}: {exc}"
                print(f"recorder: writer failed: {self.writer_error}", file=sys.stderr, flush=True)
        c = self.counters()
        w = self.writer
        w.custom_data["maglev.recorder.received"] = str(c["received"])
        w.custom_data["maglev.recorder.dropped"] = str(c["dropped"])
        w.custom_data["maglev.recorder.middleware_gaps"] = str(c["middleware_gaps"])
        try:
            w.close()
        except Exception as exc:  # noqa: BLE001
            self.writer_error = f"closing failed: {type(exc).__name__}: {exc}"
            print(f"recorder: closing {self.bag_path} failed: {exc}", file=sys.stderr, flush=True)

    # -- diagnostics ------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        received = sum(t.received for t in self.topics.values())
        dropped = sum(t.dropped for t in self.topics.values())
        gaps = sum(t.gaps for t in self.topics.values())
        return {"received": received, "dropped": dropped, "middleware_gaps": gaps,
                "written": self.writer.stats.messages, "queued": self.queue.qsize()}

    def _publish_diagnostics(self) -> None:
        c = self.counters()
        self.max_queue = max(self.max_queue, c["queued"])
        status = DiagnosticStatus()
        status.name = f"{self.get_fully_qualified_name()}: recorder"
        status.hardware_id = str(self.bag_path)
        if self.writer_error:
            status.level = DiagnosticStatus.ERROR
            status.message = f"writer failed: {self.writer_error}"
        elif c["dropped"] or c["middleware_gaps"]:
            status.level = DiagnosticStatus.WARN
            status.message = f"{c['dropped']} dropped, {c['middleware_gaps']} lost upstream (seq gaps)"
        else:
            status.level = DiagnosticStatus.OK
            status.message = "recording"
        st = self.writer.stats
        values = dict(c, max_queued=self.max_queue, files_closed=st.files_closed,
                      messages_on_disk=st.messages_on_disk, bytes=st.bytes,
                      seconds_since_chunk=round(time.time() - st.last_chunk_wall, 3)
                      if st.last_chunk_wall else -1, pending_topics=len(self.pending))
        status.values = [KeyValue(key=k, value=str(val)) for k, val in values.items()]
        for t in self.topics.values():
            status.values.append(KeyValue(key=f"topic {t.name}",
                                          value=f"received={t.received} dropped={t.dropped} gaps={t.gaps}"))
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status]
        self.diag_pub.publish(msg)

    # -- shutdown ------------------------------------------------------------------------
    def close(self) -> None:
        """Stop taking messages, drain the queue, close the bag (idempotent)."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self.accepting = False
        for t in self.topics.values():
            if t.sub is not None:
                self.destroy_subscription(t.sub)
                t.sub = None
        self._stop.set()
        self._thread.join()
        c = self.counters()
        w = self.writer
        for t in self.topics.values():
            print(f"recorder: {t.name}: {t.received} received, {t.dropped} dropped, {t.gaps} lost upstream",
                  file=sys.stderr)
        status = "closed" if w.closed else f"NOT closed ({self.writer_error})"
        print(f"recorder: {c['received']} received, {w.stats.messages} written, {c['dropped']} dropped, "
              f"{c['middleware_gaps']} lost upstream (seq gaps); bag {status}: {self.bag_path}",
              file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    # hand the GIL from the writer thread to the executor within 0.2 ms (default 5 ms):
    # the graph's publishers keep only 10 samples (10 ms at 1 kHz) for a late reader
    sys.setswitchinterval(2.0e-4)
    if wants_help(argv):
        print_help("recorder", SUMMARY, SPECS,
                   topics=["subscribes: every configured topic (raw)", "publishes: /diagnostics"])
        return 0
    # rclpy's C++ events executor (twice the SingleThreadedExecutor's throughput of small
    # messages here) unless the graph's executor switch names another; only rclpy's
    # Python executors hand a callback the rmw MessageInfo
    kind = os.environ.get(EXECUTOR_ENV, "").strip()
    executor = None if kind else make_executor("events")
    return spin_node(lambda: Recorder(with_info=kind not in ("", "events")), argv,
                     executor=executor)


if __name__ == "__main__":
    sys.exit(main())
