"""maglev_ros.run: the real-time promotion of a thread and of a process."""

from __future__ import annotations

import json
import os
import subprocess
import sys


_CHILD = """
import json, os, threading
from maglev_ros.cpu_latency import hold_cpus_awake
from maglev_ros.run import promote_thread
before, out = os.sched_getscheduler(0), {}
def body():
    out["note"] = promote_thread(1)
    out["policy"] = os.sched_getscheduler(0)
t = threading.Thread(target=body)
t.start()
t.join()
print(json.dumps({**out, "before": before, "after": os.sched_getscheduler(0),
                  "cpu_latency": hold_cpus_awake()}))
"""


def test_promote_thread_changes_the_calling_thread_only():
    """The thread that asks is at SCHED_FIFO with the CPUs held awake (or says why not); the
    others keep their policy. In a child process: the CPU latency request lasts as long as the
    process that holds it, and must not outlive this test."""
    run = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout)
    if "refused" in got["note"]:           # no permission (not root, RLIMIT_RTPRIO 0)
        assert got["policy"] == got["before"] and got["note"].startswith("SCHED_FIFO 1 refused (")
    else:
        assert got["policy"] == os.SCHED_FIFO
        assert got["note"] == f"thread at SCHED_FIFO 1, {got['cpu_latency']}"
    assert got["after"] == got["before"]
