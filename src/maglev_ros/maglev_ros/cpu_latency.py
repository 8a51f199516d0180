"""The CPUs kept out of idle states that are slow to wake, while a real-time process runs.

A thread woken by a timer or by another process's datagram first waits for
its CPU to leave the idle state it fell into. The kernel's CPU-idle governor
picks that state; a process can bound its exit latency for as long as it holds
a PM QoS request open: it writes the bound, a signed 32-bit integer in µs, to
``/dev/cpu_dma_latency`` and keeps the file open (the kernel's "CPU latency
QoS" interface, ``Documentation/power/pm_qos_interface.rst``; cyclictest does
the same by default). The kernel drops the request when the file is closed,
and so when the process exits, however it exits.

The bound here is 0 µs: only the polling idle state is allowed, so an idle CPU
wakes at once. The price is a CPU that spins instead of halting while the rig
runs. What a halt costs a 1 kHz loop in a VM (the vCPU handed back to the host),
and a deep C-state on a rig's own computer, is the same kind of delay at every
wake-up (measured: docs/performance.md, "CPU wake-up latency").

The request acts through the kernel's CPU-idle governor, so only where the kernel
runs a cpuidle driver (``intel_idle``, ``acpi_idle``, ``haltpoll``...). Without
one (``/sys/devices/system/cpu/cpuidle/current_driver`` reads ``none``, as in a
VM guest booted without ``cpuidle_haltpoll``) the idle loop halts whatever is
requested; the request is still held, and the message says that it has no
effect, so that the operator knows the host needs ``idle=poll`` or, in a KVM
guest, ``cpuidle_haltpoll.force=1`` on its kernel command line.

No rclpy here: the timer floor (:mod:`maglev_bench.timer_floor`) holds the same
request as the graph it stands beside.
"""

from __future__ import annotations

import os
import struct

__all__ = ["hold_cpus_awake", "idle_driver", "CPUIDLE_DRIVER", "PM_QOS_DEVICE"]

#: the kernel's CPU latency QoS device
PM_QOS_DEVICE = "/dev/cpu_dma_latency"

#: the name of the kernel's cpuidle driver ("none" without one)
CPUIDLE_DRIVER = "/sys/devices/system/cpu/cpuidle/current_driver"

_held: int | None = None       # the open request's file descriptor, for the process's life


def hold_cpus_awake() -> str:
    """Hold a 0 µs CPU wake-up latency request for the rest of this process's life.

    Idempotent: the first call opens the request, later calls keep it. Never
    raises: without the device or the permission (it is root's) the CPUs keep
    the governor's choice and the returned message says so.

    Returns
    -------
    str
        ``"CPU wake-up latency 0 us"`` when held and a cpuidle driver acts on
        it; ``"CPU wake-up latency 0 us held without effect (no cpuidle
        driver: idle CPUs halt)"`` when held on a kernel without one; else
        ``"CPU wake-up latency not held (<reason>)"``.
    """
    global _held
    if _held is None:
        fd = None
        try:
            fd = os.open(PM_QOS_DEVICE, os.O_WRONLY | os.O_CLOEXEC)
            os.write(fd, struct.pack("=i", 0))
        except OSError as exc:
            if fd is not None:
                os.close(fd)
            return f"CPU wake-up latency not held ({PM_QOS_DEVICE}: {exc.strerror or exc})"
        _held = fd
    if idle_driver() is None:
        return "CPU wake-up latency 0 us held without effect (no cpuidle driver: idle CPUs halt)"
    return "CPU wake-up latency 0 us"


def idle_driver() -> str | None:
    """The kernel's cpuidle driver (:data:`CPUIDLE_DRIVER`); None when it has none
    (the file reads ``none`` or cannot be read), so that the CPU latency request
    cannot act."""
    try:
        with open(CPUIDLE_DRIVER, encoding="ascii") as f:
            name = f.read().strip()
    except OSError:
        return None
    return None if name in ("", "none") else name
