"""The board link as a hardware interface of the control loop (no ROS; a UDP socket).

:class:`BoardLink` is the I/O board's UDP link (docs/board_protocol.md) with
:class:`~maglev_driver.core.DriverCore` (conversions, link and board
supervision): :meth:`~BoardLink.receive` takes what the board sent and gives
the newest accepted sample, :meth:`~BoardLink.send` turns a command in SI into
the command datagram. As a hardware interface of
:class:`maglev_model.loop.ControlLoop` (ros2_control's ``SystemInterface``),
:meth:`~BoardLink.read` is a receive that gives the sample at its stamp's time
and :meth:`~BoardLink.write` sends the command answering it.

No backlog, and no work that grows with lateness: when several datagrams wait
in the socket (the host was late), the receive takes them all from the kernel
(a copy each, at most :data:`BURST`) but decodes only the newest one from the
board; the older ones are counted ``superseded`` (received, dropped undecoded,
never queued: a command for an old sample would act on a state that is gone)
and fill the seq gap before it, so the core's ``samples_lost`` stays what never
arrived. Decoding every one of them (the core's checks and conversions) made
a late cycle later by a decode per waiting datagram (docs/performance.md).
"""

from __future__ import annotations

import os
import select
import socket
import time
from typing import Any, List, Optional, Tuple

from maglev_ros.stamps import Stamped

from . import protocol as pr
from .config import DriverConfig
from .core import DriverCore, SampleSI

__all__ = ["BoardLink"]

#: datagrams taken at most per receive (a bounded burst)
BURST = 256


class BoardLink:
    """The board's UDP link and the driver's core.

    Parameters
    ----------
    cfg : DriverConfig
        Network endpoints, scales, limits and supervision settings.
    start_time : float
        ``time.monotonic()`` at start (the core's "no sample yet" supervision).

    Raises
    ------
    ValueError
        When ``bind_address:bind_port`` cannot be bound (names the endpoint).
    """

    def __init__(self, cfg: DriverConfig, start_time: float) -> None:
        self.cfg = cfg
        self.core = DriverCore(cfg, start_time=start_time)
        self.superseded = 0      # board datagrams dropped undecoded for a newer one (receive)
        self.send_errors = 0
        self._anchor_ns = 0
        self._last: Optional[SampleSI] = None
        self._realtime = False      # wait(): the calling thread's policy, looked at each second
        self._policy_checked = -1e9
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((cfg.bind_address, cfg.bind_port))
        except OSError as exc:
            self.sock.close()
            raise ValueError(f"bind_address:bind_port = {cfg.bind_address}:{cfg.bind_port}: "
                             f"expected a free local UDP endpoint ({exc.strerror or exc})") from None
        self.sock.setblocking(False)

    # -- receive ----------------------------------------------------------------------
    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a datagram; True when one is waiting.

        Around the time the next sample is due (:meth:`Link.next_due
        <maglev_driver.link.Link.next_due>`, +- ``receive_spin`` periods) it polls the
        socket instead of sleeping in ``select``: a sleeping thread is woken
        50-100 us after the datagram on this VM (more when the core's caches
        went to other processes meanwhile), a polling one within a few us.
        Outside that window, with ``receive_spin`` 0, and when the calling thread
        is not at a real-time policy (polling would then buy no punctuality and
        cost the other processes), it sleeps."""
        sock = self.sock
        now = time.monotonic()
        end = now + max(0.0, timeout)
        link = self.core.link
        if now >= self._policy_checked + 1.0:     # promoted after start: look again each second
            self._policy_checked = now
            self._realtime = os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
        due = link.next_due() if self.cfg.receive_spin > 0 and self._realtime else None
        spin = 0.0 if due is None else self.cfg.receive_spin * link.period
        try:
            if due is not None and due + spin > now:
                start = due - spin
                if start > now:               # sleep until the window (a datagram ends it early)
                    if select.select([sock], [], [], min(start, end) - now)[0]:
                        return True
                stop = min(due + spin, end)
                while time.monotonic() < stop:
                    if select.select([sock], [], [], 0.0)[0]:
                        return True
            remaining = end - time.monotonic()
            return remaining > 0 and bool(select.select([sock], [], [], remaining)[0])
        except (OSError, ValueError):
            return False                  # socket closed under us: shutting down

    def receive(self, timeout: float) -> Optional[SampleSI]:
        """Wait up to ``timeout`` s for datagrams, take every one waiting, decode the newest
        from the board (the older ones counted ``superseded``), supervise the link; returns
        that sample when the core accepts it, else None. The caller serialises it with
        :meth:`send`."""
        sock = self.sock
        try:
            ready, _, _ = select.select([sock], [], [], timeout)
        except (OSError, ValueError):
            return None                  # socket closed under us: shutting down
        core = self.core
        board = core.cfg.board_endpoint
        newest = None
        waiting = 0              # board datagrams before ``newest`` in this drain
        if ready:
            recv = sock.recvfrom
            for _ in range(BURST):
                try:
                    data, src = recv(pr.RECV_BUFFER_SIZE)
                except (BlockingIOError, InterruptedError, OSError):
                    break
                if tuple(src[:2]) != board:
                    core.on_datagram(data, src, time.monotonic())     # (counted, rejected)
                    continue
                if newest is not None:
                    waiting += 1
                newest = data
        s = None
        if newest is not None:
            s = core.on_datagram(newest, board, time.monotonic(), superseded=waiting)
            self.superseded += waiting
            if s is not None and s.resync:
                self._anchor_ns = time.time_ns() - int(round(s.board_time * 1e9))
        core.poll(time.monotonic())
        if s is not None:
            self._last = s
        return s

    def stamp_ns(self, s: SampleSI) -> int:
        """The sample's stamp (ns, system clock): the board's time on the system clock's
        axis, anchored at the first sample of each (re)started stream (:meth:`receive`)."""
        return max(0, self._anchor_ns + int(round(s.board_time * 1e9)))

    # -- send -------------------------------------------------------------------------
    def send(self, seq: int, coil_voltage: float, slider_velocity, enable: bool) -> List[Tuple[str, str]]:
        """Send the command answering sample ``seq`` (when the core lets it go); returns
        the core's log lines."""
        datagram = self.core.command_datagram(int(seq), float(coil_voltage),
                                              [float(v) for v in slider_velocity], bool(enable),
                                              time.monotonic())
        logs = self.core.drain_logs()
        if datagram is not None:
            try:
                self.sock.sendto(datagram, self.cfg.board_endpoint)
            except OSError as exc:
                self.send_errors += 1
                if self.send_errors == 1 or self.send_errors % 1000 == 0:
                    logs.append(("warn", f"sending a command to the board failed ({exc}); "
                                         f"{self.send_errors} failures so far"))
        return logs

    # -- the hardware interface ---------------------------------------------------------
    def read(self, time_s: float, period: float, timeout: float = 0.0) -> Any:
        """The newest sample (received within ``timeout`` s) at its stamp's time, or None."""
        s = self.receive(timeout)
        return None if s is None else Stamped(s, self.stamp_ns(s) * 1e-9)

    def write(self, time_s: float, period: float, command: Any) -> None:
        """Send ``command`` (``coil_voltage``, ``slider_velocity``, ``enable``) as the answer
        to the last sample read."""
        if self._last is not None:
            self.send(self._last.seq, command.coil_voltage, command.slider_velocity, command.enable)

    def close(self) -> None:
        self.sock.close()
