"""maglev_ros.run: the real-time promotion of a thread and of a process."""

from __future__ import annotations

import os
import threading

from maglev_ros.run import promote_thread


def _in_thread(fn):
    out = {}

    def body():
        out["note"] = fn()
        out["policy"] = os.sched_getscheduler(0)

    t = threading.Thread(target=body)
    t.start()
    t.join()
    return out


def test_promote_thread_changes_the_calling_thread_only():
    """The thread that asks is at SCHED_FIFO (or says why not); the others keep their policy."""
    before = os.sched_getscheduler(0)
    got = _in_thread(lambda: promote_thread(1))
    if "refused" in got["note"]:           # no permission (not root, RLIMIT_RTPRIO 0)
        assert got["policy"] == before and got["note"].startswith("SCHED_FIFO 1 refused (")
    else:
        assert got["policy"] == os.SCHED_FIFO and got["note"] == "thread at SCHED_FIFO 1"
    assert os.sched_getscheduler(0) == before
