"""A lossy / delaying relay for the fault cases (``python -m maglev_bringup.bench.relay``).

Put between two nodes by remapping the consumer's topic:

``--drop F``  ``raw_sample`` -> ``raw_sample_relay``: each sample is dropped with
              probability F (the estimator is started with
              ``-r raw_sample:=raw_sample_relay``): sample loss between the rig
              and the estimator.
``--late F``  ``actuator_command`` -> ``actuator_command_relay``: each command is
              held with probability F until the rig's next sample exists, then
              sent (the sim is started with ``-r actuator_command:=actuator_command_relay``):
              the command arrives after the tick it was due at, i.e. late.

Seeded (``--seed``); prints one JSON line of counters when stopped (SIGINT/SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import random
import sys


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="relay")
    p.add_argument("--drop", type=float, default=0.0)
    p.add_argument("--late", type=float, default=0.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--ns", default="")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    for name in ("drop", "late"):
        v = getattr(args, name)
        if not 0.0 <= v <= 1.0:
            print(f"error: --{name} = {v}: expected 0..1", file=sys.stderr)
            return 2

    import rclpy
    from rclpy.node import Node

    from maglev_msgs.msg import ActuatorCommand, RawSample
    from maglev_ros.qos import CONTROL

    from maglev_bringup.pingpong import install_stop_handlers, make_executor, spin_until

    ros = ["--ros-args", "-r", f"__ns:=/{args.ns.strip('/')}"] if args.ns else []
    rclpy.init(args=["relay", *ros], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = install_stop_handlers()
    rng = random.Random(args.seed)
    counts = {"samples": 0, "dropped": 0, "commands": 0, "delayed": 0}
    node = Node("fault_relay")
    held: list = []
    if args.drop > 0:
        out = node.create_publisher(RawSample, "raw_sample_relay", CONTROL)

        def on_sample(msg):
            counts["samples"] += 1
            if rng.random() < args.drop:
                counts["dropped"] += 1
                return
            out.publish(msg)

        node.create_subscription(RawSample, "raw_sample", on_sample, CONTROL)
    if args.late > 0:
        cmd_out = node.create_publisher(ActuatorCommand, "actuator_command_relay", CONTROL)

        def on_command(msg):
            counts["commands"] += 1
            if rng.random() < args.late:
                counts["delayed"] += 1
                held.append(msg)
                return
            cmd_out.publish(msg)

        def on_tick(msg):
            while held and held[0].seq < msg.seq:
                cmd_out.publish(held.pop(0))

        node.create_subscription(ActuatorCommand, "actuator_command", on_command, CONTROL)
        node.create_subscription(RawSample, "raw_sample", on_tick, CONTROL)
    executor = make_executor("single")
    executor.add_node(node)
    print("relay: ready", flush=True)
    try:
        spin_until(executor, stop, "spin")
    finally:
        print(json.dumps(counts), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
