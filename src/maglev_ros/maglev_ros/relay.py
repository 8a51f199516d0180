"""A relay process: another process makes the DDS writes for a real-time thread.

rclpy holds the GIL through ``rcl_publish``, and a DDS write to a reader in
another process costs 66-115 µs in the sim's 1 kHz tick (docs/performance.md,
fifth pass): another *thread* cannot take that off the tick, another
*process* can. :class:`Relay` starts one (``python -m maglev_ros.relay``), and
:meth:`Relay.publisher` gives an in-process publisher a twin there: same
topic, type and QoS. :meth:`RelayPublisher.publish` serializes the message
(``rclpy.serialization``, the CDR the DDS write would make; ~5 µs warm) and
writes it to a pipe (one ``write``); the relay reads the pipe every
:data:`POLL_S` on the other core (doubling the wait while it finds nothing,
up to :data:`POLL_MAX_S`) and publishes the bytes as they are
(``Publisher.publish(bytes)``: no conversion). A reader sees the same message
from the relay's node instead of the original's: a 1 kHz topic up to
:data:`POLL_S` later, a sparse one up to :data:`POLL_MAX_S`.
The relay polls rather than waits because a write that wakes a process on
the other core costs the writer (measured, paired: a relay woken by each
write shortened the tick by nothing and lost on-time periods beside a
recorder; polling, it gained; docs/performance.md, sixth pass). With no
reader matched it looks only every :data:`COUNT_PERIOD_S`.

What the tick pays: the count of matched readers (a shared-memory word the
relay keeps up to date, every :data:`COUNT_PERIOD_S`), the serialization and
one system call. Nothing blocks: the pipe is non-blocking (1 MiB where the
kernel allows it); a full pipe drops the copy and counts it
(``relay_dropped``). A relay that has died (``BrokenPipeError``), or is
closed, or a message too long for one atomic pipe write (> ``PIPE_BUF``)
make :meth:`RelayPublisher.publish` return False: the caller publishes
itself, so nothing is lost to observers that the original would have given them.
So does a twin with fewer readers than the original (a reader not matched to
the relay's node yet: it is discovered later than the owner's).

The relay ends at end of file on its pipe: when :meth:`Relay.close` closes
it, and also when the owning process dies (however), so it never outlives
it. SIGINT is ignored there (a terminal's Ctrl-C reaches the whole process
group; the owner decides); SIGTERM ends it cleanly (its node destroyed, so
Fast DDS leaves no shared-memory locks). In a real-time graph
(``$MAGLEV_RT_PRIORITY`` = p) it takes SCHED_FIFO p - 1: below the control
path, above what could starve it.

Records on the pipe: ``<index u16><length u32><payload>``; index
:data:`CREATE` announces a publisher (payload: JSON topic, type, QoS).
"""

from __future__ import annotations

import json
import mmap
import os
import select
import signal
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Sequence

from maglev_model.validation import ParameterError, check_int, check_range

#: record header: publisher index, payload length
HEADER = struct.Struct("<HI")
#: index of a record that announces a publisher
CREATE = 0xFFFF
#: at most this many publishers per relay (the shared count table's length)
MAX_PUBLISHERS = 64
#: s: how often the relay refreshes its publishers' reader counts
COUNT_PERIOD_S = 0.05
#: s: the relay reads its pipe this often (it sleeps, and is never woken by a write: a
#: wake-up of a process on the other core from the tick costs the tick itself)
POLL_S = 0.001
#: s: ... doubling, while it finds nothing, up to this (a sparse topic: fewer wake-ups)
POLL_MAX_S = 0.008
#: bytes asked for the pipe (F_SETPIPE_SZ; the kernel's pipe-max-size bounds it)
PIPE_SIZE = 1 << 20
#: the longest record one non-blocking write puts whole or not at all (POSIX PIPE_BUF)
ATOMIC_WRITE = select.PIPE_BUF


@dataclass
class RelayStats:
    """What went through the relay (the owner's side)."""
    sent: int = 0          # copies written to the pipe
    skipped: int = 0       # copies not made: no reader matched to the relay's twin
    dropped: int = 0       # pipe full: the copy is lost (counted)
    refused: int = 0       # handed back to the caller (relay gone or closed, too long)
    unmatched: int = 0     # handed back: a reader of the original is not matched to the twin yet
    bytes: int = 0         # payload bytes written


class Relay:
    """The owner's end: starts the relay process, makes twins, counts what it sends.

    Parameters
    ----------
    name, namespace : str
        The relay's node name and namespace (its twins publish the fully qualified
        topics they are given, so the namespace only names the node).
    python : str
        The interpreter to run it (default: this one; it inherits this environment).
    poll_s : float
        s between the relay's reads of its pipe (0: it waits, and each write wakes it:
        measured worse, kept to measure it again).
    """

    def __init__(self, name: str, namespace: str = "/", python: str | None = None,
                 poll_s: float = POLL_S):
        if not name or not name.replace("_", "").isalnum():
            raise ParameterError(f"name = {name!r}: expected a ROS node name "
                                 "(letters, digits, underscores)")
        poll_s = check_range("poll_s", poll_s, 0.0, 1.0, "s")
        self.stats = RelayStats()
        self.closed = False
        self._count = 0
        read_fd, self._write_fd = os.pipe()
        try:
            import fcntl
            fcntl.fcntl(self._write_fd, fcntl.F_SETPIPE_SZ, PIPE_SIZE)
        except (OSError, AttributeError):
            pass                      # (the default 64 KiB: still ~300 copies of slack)
        os.set_blocking(self._write_fd, False)
        counts_fd = os.memfd_create("maglev_relay_counts")
        os.ftruncate(counts_fd, 4 * MAX_PUBLISHERS)
        self._map = mmap.mmap(counts_fd, 4 * MAX_PUBLISHERS)
        self.counts = memoryview(self._map).cast("i")
        try:
            self.process = subprocess.Popen(
                [python or sys.executable, "-m", "maglev_ros.relay", "--fd", str(read_fd),
                 "--counts-fd", str(counts_fd), "--name", name, "--namespace", namespace or "/",
                 "--poll", repr(poll_s)],
                pass_fds=(read_fd, counts_fd), stdin=subprocess.DEVNULL)
        except OSError:
            os.close(self._write_fd)
            raise
        finally:                      # (the child has its own copies)
            os.close(read_fd)
            os.close(counts_fd)

    @property
    def alive(self) -> bool:
        return not self.closed and self.process.poll() is None

    def publisher(self, pub) -> "RelayPublisher":
        """The relay's twin of rclpy publisher ``pub`` (same topic, type, QoS)."""
        if self._count >= MAX_PUBLISHERS:
            raise ParameterError(f"publishers = {self._count + 1}: expected at most "
                                 f"{MAX_PUBLISHERS} per relay")
        index = self._count
        t = pub.msg_type
        qos = pub.qos_profile
        from rclpy.qos import DurabilityPolicy

        if qos.durability != DurabilityPolicy.VOLATILE:
            # (a late reader of a latched topic expects the last message, and the relay
            # makes no copy while no reader is matched)
            raise ParameterError(f"{pub.topic_name}: durability = {qos.durability.name}: "
                                 "expected VOLATILE for a relayed topic")
        spec = {"index": index, "topic": pub.topic_name,
                "type": f"{t.__module__.split('.')[0]}/msg/{t.__name__}",
                "qos": {"history": int(qos.history), "depth": int(qos.depth),
                        "reliability": int(qos.reliability), "durability": int(qos.durability)}}
        payload = json.dumps(spec).encode()
        self._write_blocking(HEADER.pack(CREATE, len(payload)) + payload)
        self._count += 1
        return RelayPublisher(self, index, pub.topic_name, pub)

    def _write_blocking(self, data: bytes) -> None:
        """Set-up records (not in a tick): wait for room rather than drop them."""
        view = memoryview(data)
        deadline = time.monotonic() + 5.0
        while view:
            try:
                view = view[os.write(self._write_fd, view):]
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise TimeoutError("relay: its pipe stayed full for 5 s") from None
                time.sleep(0.001)

    def summary(self) -> dict[str, str]:
        """``relay_*`` key/values for a /diagnostics status."""
        s = self.stats
        return {"relay_alive": str(self.alive).lower(), "relay_sent": str(s.sent),
                "relay_skipped": str(s.skipped), "relay_dropped": str(s.dropped),
                "relay_refused": str(s.refused), "relay_unmatched": str(s.unmatched),
                "relay_bytes": str(s.bytes)}

    def close(self, timeout: float = 3.0) -> int | None:
        """Close the pipe (the relay publishes what is in it, then ends) and reap the
        process (SIGTERM, then SIGKILL, if it does not end in ``timeout`` s). Returns its
        exit status."""
        if not self.closed:
            self.closed = True
            try:
                os.close(self._write_fd)
            except OSError:
                pass
        try:
            return self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.terminate()
            try:
                return self.process.wait(2.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                return self.process.wait()


class RelayPublisher:
    """One twin: :meth:`publish` sends a copy to the relay's publisher of ``topic``.

    ``local``: the original publisher. A reader matched to it but not to the twin yet
    (discovery of the relay's node takes its time: ~1-2 s here after the relay starts,
    and again for each new reader) would get nothing from the relay: while the twin has
    fewer readers than the original, :meth:`publish` hands the message back (the caller
    publishes it itself). The original's count is read at most every
    :data:`COUNT_PERIOD_S` (it costs 1-3 µs; the tick asks for every copy)."""

    def __init__(self, relay: Relay, index: int, topic: str, local=None):
        from rclpy.serialization import serialize_message

        self.relay, self.index, self.topic = relay, index, topic
        self._serialize = serialize_message
        self._local = None if local is None else local.get_subscription_count
        self._local_n = 0
        self._local_next_ns = 0

    def get_subscription_count(self) -> int:
        """Readers matched to the relay's twin (as the relay last saw them)."""
        return self.relay.counts[self.index]

    def local_readers(self) -> int:
        """Readers matched to the original publisher (read at most every COUNT_PERIOD_S)."""
        if self._local is None:
            return 0
        now = time.monotonic_ns()
        if now >= self._local_next_ns:
            self._local_next_ns = now + int(COUNT_PERIOD_S * 1e9)
            self._local_n = self._local()
        return self._local_n

    def publish(self, msg) -> bool:
        """Send ``msg`` to the relay (True: sent, or no reader to send it to, or dropped
        on a full pipe; False: the relay cannot take it, or a reader of the original is
        not matched to the twin yet: publish it yourself)."""
        relay = self.relay
        stats = relay.stats
        if relay.closed:
            stats.refused += 1
            return False
        n = relay.counts[self.index]
        if n < self.local_readers():
            stats.unmatched += 1
            return False
        if not n:
            stats.skipped += 1
            return True
        data = self._serialize(msg)
        if len(data) + HEADER.size > ATOMIC_WRITE:
            stats.refused += 1
            return False
        try:
            os.write(relay._write_fd, HEADER.pack(self.index, len(data)) + data)
        except BlockingIOError:
            stats.dropped += 1
            return True
        except OSError:               # BrokenPipeError: the relay is gone
            relay.closed = True
            stats.refused += 1
            return False
        stats.sent += 1
        stats.bytes += len(data)
        return True


# --- the relay process ---------------------------------------------------------------
def _qos(spec: dict):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy(spec["history"]), depth=spec["depth"],
                      reliability=ReliabilityPolicy(spec["reliability"]),
                      durability=DurabilityPolicy(spec["durability"]))


def _message_type(name: str):
    import importlib

    package, sep, cls = name.partition("/msg/")
    if not sep:
        raise ParameterError(f"type = {name!r}: expected package/msg/Name")
    return getattr(importlib.import_module(f"{package}.msg"), cls)


def serve(read_fd: int, counts, node, stop=lambda: False, poll_s: float = POLL_S) -> int:
    """Read records from ``read_fd`` and publish them with ``node``'s publishers until end
    of file (or ``stop()``); keep ``counts`` (the shared table) up to date. Returns the
    number of messages published. ``poll_s`` > 0: read every ``poll_s`` s (a write never
    wakes this process); 0: wait for data (each write wakes it)."""
    pubs: list = []
    buf = bytearray()
    published = 0
    next_count = 0.0
    os.set_blocking(read_fd, poll_s <= 0)
    idle = True
    sleep_s = poll_s
    while not stop():
        eof = False
        if poll_s > 0:      # (no reader: nothing comes but set-up; the counts' period will do)
            time.sleep(COUNT_PERIOD_S if idle else sleep_s)
            ready = True
        else:
            ready, _, _ = select.select([read_fd], [], [], COUNT_PERIOD_S)
        if ready:
            try:
                chunk = os.read(read_fd, PIPE_SIZE)
                eof = not chunk
                buf += chunk
                sleep_s = poll_s
            except BlockingIOError:
                sleep_s = min(2.0 * sleep_s, max(poll_s, POLL_MAX_S))
        offset = 0
        while len(buf) - offset >= HEADER.size:
            index, length = HEADER.unpack_from(buf, offset)
            end = offset + HEADER.size + length
            if len(buf) < end:
                break
            payload = bytes(buf[offset + HEADER.size:end])
            offset = end
            if index == CREATE:
                spec = json.loads(payload)
                pubs.append(node.create_publisher(_message_type(spec["type"]), spec["topic"],
                                                  _qos(spec["qos"])))
                next_count = 0.0
            else:
                pubs[index].publish(payload)
                published += 1
        if offset:
            del buf[:offset]
        now = time.monotonic()
        if now >= next_count:
            next_count = now + COUNT_PERIOD_S
            idle = True
            for i, pub in enumerate(pubs):
                counts[i] = n = pub.get_subscription_count()
                idle = idle and n == 0
        if eof:
            break
    return published


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m maglev_ros.relay --fd N --counts-fd M --name NAME [--namespace NS]``
    (started by :class:`Relay`, not by hand)."""
    import argparse

    p = argparse.ArgumentParser(prog="maglev_ros.relay", description=__doc__.split("\n\n")[0])
    p.add_argument("--fd", type=int, required=True, help="read end of the owner's pipe")
    p.add_argument("--counts-fd", type=int, required=True, help="memfd of the reader counts")
    p.add_argument("--name", required=True)
    p.add_argument("--namespace", default="/")
    p.add_argument("--poll", type=float, default=POLL_S, help="s between reads (0: woken by each write)")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        check_int("--fd", args.fd, 0)
        check_int("--counts-fd", args.counts_fd, 0)
    except ParameterError as exc:
        print(f"maglev_ros.relay: error: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    try:                              # (the owner's policy is not inherited, see below)
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    counts_map = mmap.mmap(args.counts_fd, 4 * MAX_PUBLISHERS)
    counts = memoryview(counts_map).cast("i")
    import rclpy

    rclpy.init(args=["maglev_relay"], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node(args.name, namespace=args.namespace)
    # a real-time graph ($MAGLEV_RT_PRIORITY): one below the control path, so that it never
    # takes a core from the tick and no normal process starves it (the pipe would fill)
    from maglev_ros.run import RT_PRIORITY_ENV, promote_self

    try:
        priority = int(os.environ.get(RT_PRIORITY_ENV, "0") or 0)
    except ValueError:
        priority = 0
    if priority > 1:
        promote_self(priority - 1)
    try:
        serve(args.fd, counts, node, stop=lambda: bool(stopping), poll_s=args.poll)
    finally:
        for i in range(MAX_PUBLISHERS):
            counts[i] = 0
        node.destroy_node()
        rclpy.try_shutdown()
        counts.release()
        counts_map.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
