"""maglev_ros.cpu_latency: the PM QoS request that keeps the CPUs quick to wake."""

from __future__ import annotations

import struct
import subprocess
import sys

import pytest

from maglev_ros.cpu_latency import PM_QOS_DEVICE, idle_driver

#: a child that points the driver file at argv[1], holds the request twice, and prints
#: both messages and the kernel's target while it holds it
_CHILD = """
import struct, sys
from maglev_ros import cpu_latency
cpu_latency.CPUIDLE_DRIVER = sys.argv[1]
first, again = cpu_latency.hold_cpus_awake(), cpu_latency.hold_cpus_awake()
try:
    with open(cpu_latency.PM_QOS_DEVICE, "rb") as f:
        value = struct.unpack("=i", f.read(4))[0]
except OSError:
    value = None
print(first); print(again); print(value)
"""

HELD = "CPU wake-up latency 0 us"
NO_EFFECT = "CPU wake-up latency 0 us held without effect (no cpuidle driver: idle CPUs halt)"


def _target() -> int | None:
    """The kernel's present CPU latency target (µs), None when it cannot be read."""
    try:
        with open(PM_QOS_DEVICE, "rb") as f:
            return struct.unpack("=i", f.read(4))[0]
    except OSError:
        return None


@pytest.mark.parametrize("driver, expected", [("haltpoll\n", HELD), ("none\n", NO_EFFECT),
                                              (None, NO_EFFECT)])
def test_the_request_holds_0_us_while_the_process_lives_and_ends_with_it(tmp_path, driver,
                                                                         expected):
    path = tmp_path / "current_driver"
    if driver is not None:              # None: the kernel has no cpuidle sysfs at all
        path.write_text(driver)
    before = _target()
    out = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    first, again, value = out.stdout.split("\n")[:3]
    assert again == first
    if first.startswith("CPU wake-up latency not held ("):     # no device or not root
        pytest.skip(f"no PM QoS request possible here: {first}")
    assert first == expected
    assert value == "0"                  # the kernel's target while the child held it
    assert _target() == before           # the child's exit closed its request


def test_the_idle_driver_is_read_from_sysfs(tmp_path, monkeypatch):
    from maglev_ros import cpu_latency

    path = tmp_path / "current_driver"
    monkeypatch.setattr(cpu_latency, "CPUIDLE_DRIVER", str(path))
    assert idle_driver() is None         # no file
    path.write_text("none\n")
    assert idle_driver() is None
    path.write_text("intel_idle\n")
    assert idle_driver() == "intel_idle"
