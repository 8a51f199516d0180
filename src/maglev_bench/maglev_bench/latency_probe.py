"""Sample-to-command latency probe, a process of its own (``python -m maglev_bench.latency_probe``).

Subscribes ``actuator_command`` of a real-time rig (namespace ``--ns``) and,
for each command, records its seq and arrival (``CLOCK_REALTIME``) minus its
header stamp (the stamp of the answered sample, the sim's wall-clock tick);
and ``raw_sample``, counting the samples flagged ``FLAG_POLE_CONTACT`` (the
sim's and the board emulator's: the ball touches the pole face).
Runs the C++ ``EventsExecutor`` from a ``spin_once`` loop in the main thread
(light, and it stops on SIGINT/SIGTERM), optionally at SCHED_FIFO
(``--rt-priority``) so that its own wake-up delay stays out of the figures.
On SIGINT/SIGTERM it prints one JSON line: count, missing seqs, latency
percentiles (ms), the fraction that arrived within one period, the samples
and those with the ball at the pole face.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="latency_probe")
    p.add_argument("--ns", default="")
    p.add_argument("--period", type=float, default=1e-3)
    p.add_argument("--rt-priority", type=int, default=0)
    p.add_argument("--capacity", type=int, default=600_000)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    if args.rt_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except OSError:
            pass

    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.node import Node

    from maglev_msgs.msg import ActuatorCommand, RawSample
    from maglev_ros.qos import CONTROL

    from maglev_bringup.spinning import install_stop_handlers

    ros = ["--ros-args", "-r", f"__ns:=/{args.ns.strip('/')}"] if args.ns else []
    rclpy.init(args=["latency_probe", *ros], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = install_stop_handlers()
    seqs = np.zeros(args.capacity, dtype=np.int64)
    lat = np.zeros(args.capacity)
    n = [0]
    node = Node("latency_probe")

    def on_cmd(msg):
        now = time.time_ns()
        i = n[0]
        if i < args.capacity:
            seqs[i] = msg.seq
            lat[i] = (now - (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)) * 1e-9
            n[0] = i + 1

    samples = [0, 0]     # all, at the pole face

    def on_sample(msg):
        samples[0] += 1
        if msg.flags & RawSample.FLAG_POLE_CONTACT:
            samples[1] += 1

    node.create_subscription(ActuatorCommand, "actuator_command", on_cmd, CONTROL)
    node.create_subscription(RawSample, "raw_sample", on_sample, CONTROL)
    ex = EventsExecutor()
    ex.add_node(node)
    print("latency_probe: ready", flush=True)
    try:
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)
    finally:
        k = n[0]
        out: dict = {"commands": int(k), "samples": samples[0], "pole_contact_samples": samples[1]}
        if k:
            s = np.unique(seqs[:k])
            out["missing_commands"] = int(s[-1] - s[0] + 1 - len(s))
            ms = lat[:k] * 1e3
            out.update(latency_p50_ms=float(np.percentile(ms, 50)), latency_p90_ms=float(np.percentile(ms, 90)),
                       latency_p99_ms=float(np.percentile(ms, 99)), latency_max_ms=float(ms.max()),
                       arrived_within_period=float(np.mean(ms < args.period * 1e3)))
        print(json.dumps(out), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
