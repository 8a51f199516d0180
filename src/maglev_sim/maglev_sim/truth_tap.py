"""The board emulator's ground truth, shared with the process that watches it.

A real board has no ground truth and takes no disturbance, so the UDP link
cannot carry either. The demo (``./maglev demo --board emulator``) still
measures its targets on the true state, and schedules the thesis impulses. It
runs the board emulator as a process of its own, as the board is, and the two
share one memory-mapped file (:class:`TruthStore`, on ``/dev/shm``):

- the emulator's board thread appends each tick's truth row, then raises the
  row count (a reader copies ``rows[:count]``, never a half-written row);
- a watcher posts a disturbance request in the request slot; the board thread
  takes it between two ticks and writes the answer (accepted, or the refusal's
  reason), so a force never lands amid a step and no lock is shared.

The board thread does no system call and no allocation for this: one row
write and one counter poll per tick. The watcher's copies run in its own
process, under its own interpreter lock, so they can never hold the board.

Row layout (:data:`COLUMNS`, float64), the same as
``maglev_bringup.graph.RigClient``'s ground-truth rows:
``t [s], seq, state (11, maglev_model.signals), force (3) [N], pole_contact,
on_support, stamp [s]`` (the stamp is the board time again: the board has no
other clock).

The file's memory ordering relies on a processor that keeps stores in order
(x86-64's TSO); on a weakly ordered one the newest row may read stale.
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Optional

import numpy as np

from maglev_model.validation import ParameterError, check_int

#: float64 columns of a truth row (see the module docstring)
COLUMNS = 19

_HEADER = 64            # bytes: int64 count, capacity, request seq, answer seq, accepted, ...
_REQUEST = 64           # bytes: float64 kind, force (3), start_time, duration
_REASON = 448           # bytes: the refusal's reason, UTF-8, NUL-padded
_ROWS_AT = _HEADER + _REQUEST + _REASON     # 576, a multiple of 8
_COUNT, _CAPACITY, _REQ_SEQ, _ANS_SEQ, _ACCEPTED = range(5)


class TruthStore:
    """The shared file: truth rows and one disturbance request slot.

    Parameters
    ----------
    path : the file (created by :meth:`create`, opened by :meth:`open`).
    mode : ``"w+"`` (create) or ``"r+"``.
    capacity : rows the file holds (create only).
    """

    def __init__(self, path, mode: str, capacity: int = 0):
        self.path = Path(path)
        if mode == "w+":
            size = _ROWS_AT + capacity * COLUMNS * 8
            self._mem = np.memmap(self.path, dtype=np.uint8, mode="w+", shape=(size,))
        else:
            self._mem = np.memmap(self.path, dtype=np.uint8, mode="r+")
        self._hdr = self._mem[:_HEADER].view(np.int64)
        self._req = self._mem[_HEADER:_HEADER + _REQUEST].view(np.float64)
        self._reason = self._mem[_HEADER + _REQUEST:_ROWS_AT]
        if mode == "w+":
            self._hdr[_CAPACITY] = capacity
        cap = int(self._hdr[_CAPACITY])
        if self._mem.size != _ROWS_AT + cap * COLUMNS * 8:
            raise ParameterError(f"truth file {str(self.path)!r}: size {self._mem.size} B: expected "
                                 f"{_ROWS_AT + cap * COLUMNS * 8} B for its {cap} rows")
        self.rows = self._mem[_ROWS_AT:].view(np.float64).reshape(cap, COLUMNS)

    @classmethod
    def create(cls, capacity: int, directory: Optional[str] = None) -> "TruthStore":
        """A new, empty file of ``capacity`` rows in ``directory`` (default ``/dev/shm`` when
        it exists: memory, never written back to a disk). Its pages are taken as rows are
        written, so a large capacity costs nothing until it is used."""
        capacity = check_int("capacity", capacity, 1)
        if directory is None:
            directory = "/dev/shm" if os.path.isdir("/dev/shm") else None
        fd, name = tempfile.mkstemp(prefix="maglev_truth_", suffix=".bin", dir=directory)
        os.close(fd)
        return cls(name, "w+", capacity)

    @classmethod
    def open(cls, path) -> "TruthStore":
        """The file another process created (the emulator's side)."""
        return cls(path, "r+")

    @property
    def capacity(self) -> int:
        return int(self._hdr[_CAPACITY])

    # -- the board's side ------------------------------------------------------------
    def append(self, row: np.ndarray) -> bool:
        """Write one row, then count it; False (nothing written) once the file is full."""
        n = int(self._hdr[_COUNT])
        if n >= self.rows.shape[0]:
            return False
        self.rows[n] = row
        self._hdr[_COUNT] = n + 1
        return True

    def request(self) -> Optional[tuple]:
        """The posted request ``(kind, force, start_time, duration)`` not answered yet, or None."""
        if self._hdr[_REQ_SEQ] == self._hdr[_ANS_SEQ]:
            return None
        q = self._req
        return int(q[0]), (float(q[1]), float(q[2]), float(q[3])), float(q[4]), float(q[5])

    def answer(self, accepted: bool, reason: str = "") -> None:
        """Answer the posted request (the reason is cut to the slot's 448 bytes)."""
        text = reason.encode("utf-8", "replace")[:_REASON]
        self._reason[:] = 0
        self._reason[:len(text)] = np.frombuffer(text, dtype=np.uint8)
        self._hdr[_ACCEPTED] = 1 if accepted else 0
        self._hdr[_ANS_SEQ] = self._hdr[_REQ_SEQ]

    # -- the watcher's side -----------------------------------------------------------
    def count(self) -> int:
        return int(self._hdr[_COUNT])

    def full(self) -> bool:
        return self.count() >= self.capacity

    def copy(self) -> np.ndarray:
        """The rows written so far (a copy)."""
        return self.rows[:self.count()].copy()

    def last(self) -> Optional[np.ndarray]:
        n = self.count()
        return None if n == 0 else self.rows[n - 1].copy()

    def post(self, kind: int, force, start_time: float, duration: float,
             timeout: float = 5.0) -> tuple[bool, str]:
        """Post a request and wait (``timeout`` s, wall) for the board's answer;
        ``(accepted, reason)``, or ``(False, "no answer ...")`` when the board did not tick."""
        if self._hdr[_REQ_SEQ] != self._hdr[_ANS_SEQ]:
            return False, "a previous disturbance request is still unanswered"
        self._req[0] = kind
        self._req[1:4] = np.asarray(force, dtype=float).reshape(3)
        self._req[4], self._req[5] = start_time, duration
        seq = int(self._hdr[_REQ_SEQ]) + 1
        self._hdr[_REQ_SEQ] = seq
        deadline = time.monotonic() + timeout
        while self._hdr[_ANS_SEQ] != seq:
            if time.monotonic() > deadline:
                return False, f"no answer from the board emulator within {timeout:g} s"
            time.sleep(0.001)
        reason = bytes(self._reason).rstrip(b"\0").decode("utf-8", "replace")
        return bool(self._hdr[_ACCEPTED]), reason

    def close(self, remove: bool = False) -> None:
        """Drop the mapping; ``remove``: delete the file too (its creator's duty)."""
        mem, self._mem = self._mem, None
        if mem is not None:
            del mem
        self.rows = self._hdr = self._req = self._reason = None
        if remove:
            self.path.unlink(missing_ok=True)


class TruthTap:
    """A :class:`maglev_sim.rig.Rig` that writes each tick's truth to a :class:`TruthStore`
    and takes the store's disturbance requests between ticks.

    It has the Rig API that :class:`maglev_sim.board_emulator.BoardCore` uses
    (``reset``, ``sample``, ``truth``, ``step``, ``params``).
    """

    def __init__(self, rig, store: TruthStore):
        self.rig = rig
        self.params = rig.params
        self.store = store
        self._row = np.zeros(COLUMNS)
        self._record()

    def _record(self) -> None:
        tr = self.rig.truth(with_faults=False)
        r = self._row
        r[0], r[1] = tr.t, tr.seq
        r[2:13] = tr.state
        r[13:16] = tr.force
        r[16], r[17], r[18] = tr.pole_contact, tr.on_support, tr.t
        self.store.append(r)

    def reset(self, *a, **k):
        self.rig.reset(*a, **k)
        self._record()

    def sample(self):
        return self.rig.sample()

    def truth(self, with_faults: bool = True):
        return self.rig.truth(with_faults)

    def step(self, command, dt: float) -> None:
        req = self.store.request()
        if req is not None:
            self.store.answer(*self.inject(*req))
        self.rig.step(command, dt)
        self._record()

    def inject(self, kind: int, force, start_time: float, duration: float) -> tuple[bool, str]:
        """Schedule a force as ``sim/inject_disturbance`` does (:meth:`Rig.request_force`);
        ``kind``: the index in :data:`maglev_sim.engine.FORCE_KINDS`."""
        try:
            self.rig.request_force(kind, list(force), start_time, duration)
        except (ParameterError, ValueError, TypeError) as exc:
            return False, str(exc)
        return True, ""
