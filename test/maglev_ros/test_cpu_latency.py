"""maglev_ros.cpu_latency: the PM QoS request that keeps the CPUs quick to wake."""

from __future__ import annotations

import struct
import subprocess
import sys

import pytest

from maglev_ros.cpu_latency import PM_QOS_DEVICE

_CHILD = """
import struct
from maglev_ros.cpu_latency import PM_QOS_DEVICE, hold_cpus_awake
first, again = hold_cpus_awake(), hold_cpus_awake()
try:
    with open(PM_QOS_DEVICE, "rb") as f:
        value = struct.unpack("=i", f.read(4))[0]
except OSError:
    value = None
print(first); print(again); print(value)
"""


def _target() -> int | None:
    """The kernel's present CPU latency target (µs), None when it cannot be read."""
    try:
        with open(PM_QOS_DEVICE, "rb") as f:
            return struct.unpack("=i", f.read(4))[0]
    except OSError:
        return None


def test_the_request_holds_0_us_while_the_process_lives_and_ends_with_it():
    before = _target()
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    first, again, value = out.stdout.split("\n")[:3]
    assert again == first
    if first.startswith("CPU wake-up latency not held ("):     # no device or not root
        pytest.skip(f"no PM QoS request possible here: {first}")
    assert first == "CPU wake-up latency 0 us"
    assert value == "0"                  # the kernel's target while the child held it
    assert _target() == before           # the child's exit closed its request
