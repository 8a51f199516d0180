"""``pingpong``: a ping-pong node pair for the rclpy latency floor (``./maglev bench floor``).

The floor is what one hop of the node graph costs with nothing to compute:
the same message types (``maglev_msgs/RawSample`` out, ``ActuatorCommand``
back), the same QoS, the same executors, in separate processes. Roles::

    pingpong pong  [options]            # answers every raw_sample with an actuator_command
    pingpong est | ctl [options]        # one half of a chain: raw_sample -> state_estimate
                                        #   (est), state_estimate -> actuator_command (ctl)
    pingpong chain [--direct] [options] # both halves, two nodes in one process, one executor
    pingpong ping  [options] --count N  # sends N samples, prints one JSON line of statistics
    pingpong flood [options] --count N --rate HZ  # raw_sample, ground_truth, state_estimate,
                                        #   actuator_command at HZ each (recorder benchmark)

``ping`` publishes ``raw_sample`` (header stamp = its ``CLOCK_MONOTONIC``
send time, ``seq`` = k) either back to back (``--rate 0``: the next one as
soon as the answer to the previous one is in) or paced on the wall clock
(``--rate HZ``: sleep to just before the tick, then spin on the clock). The
answer carries ``seq`` and, as its header stamp, the answering process' send
time, so ping gets the round trip and, because ``CLOCK_MONOTONIC`` is one
clock for every process of the host, each one-way hop.

Options shared by every role: ``--executor single|multi|events``,
``--spin spin|once`` (``executor.spin()`` in a worker thread vs a
``spin_once(timeout)`` loop), ``--reliability reliable|best_effort``,
``--depth N``, ``--ns NS``. ``chain`` hosts both chain nodes in one
process and one executor (each still its own node); ``chain --direct`` also
hands the estimate to the controller-like node by a direct call (no
DDS hop), the design that ``composed`` offers the real nodes.

The process stops on SIGINT/SIGTERM (a flag; the executor is shut down from
the main thread) or, for ``ping``, when done.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from typing import Sequence

from maglev_bringup.spinning import EXECUTORS, install_stop_handlers, make_executor, spin_until

SPINS = ("spin", "once")
RELIABILITIES = ("reliable", "best_effort")


# ----------------------------------------------------------------------------
# helpers


def make_qos(reliability: str = "reliable", depth: int = 10):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    rel = ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth), reliability=rel,
                      durability=DurabilityPolicy.VOLATILE)


def _mono_ns() -> int:
    return time.monotonic_ns()


def _stamp(header, ns: int) -> None:
    header.stamp.sec = ns // 1_000_000_000
    header.stamp.nanosec = ns % 1_000_000_000


def _stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


# ----------------------------------------------------------------------------
# the answering side


def make_pong_node(qos, name: str = "pong"):
    from maglev_msgs.msg import ActuatorCommand, RawSample
    from rclpy.node import Node

    class Pong(Node):
        def __init__(self):
            super().__init__(name)
            self.pub = self.create_publisher(ActuatorCommand, "actuator_command", qos)
            self.sub = self.create_subscription(RawSample, "raw_sample", self.on_sample, qos)
            self.count = 0

        def on_sample(self, msg):
            out = ActuatorCommand()
            out.seq = msg.seq
            out.coil_voltage = msg.current
            _stamp(out.header, _mono_ns())
            self.pub.publish(out)
            self.count += 1

    return Pong()


def make_chain_nodes(qos, direct: bool = False):
    """An estimator-like and a controller-like node: raw_sample -> state_estimate -> actuator_command."""
    from maglev_msgs.msg import ActuatorCommand, RawSample, StateEstimate
    from rclpy.node import Node

    class Ctl(Node):
        def __init__(self):
            super().__init__("chain_controller")
            self.pub = self.create_publisher(ActuatorCommand, "actuator_command", qos)
            self.sub = None if direct else self.create_subscription(
                StateEstimate, "state_estimate", self.on_estimate, qos)

        def on_estimate(self, est):
            out = ActuatorCommand()
            out.seq = est.seq
            out.coil_voltage = est.current
            _stamp(out.header, _mono_ns())
            self.pub.publish(out)

    ctl = Ctl()

    class Est(Node):
        def __init__(self):
            super().__init__("chain_estimator")
            self.pub = self.create_publisher(StateEstimate, "state_estimate", qos)
            self.sub = self.create_subscription(RawSample, "raw_sample", self.on_sample, qos)

        def on_sample(self, msg):
            est = StateEstimate()
            est.header = msg.header
            est.seq = msg.seq
            est.current = msg.current
            est.valid = True
            self.pub.publish(est)
            if direct:
                ctl.on_estimate(est)

    return [Est(), ctl]


# ----------------------------------------------------------------------------
# the measuring side


def make_ping_node(qos, count: int, rate: float, warmup: int, timeout: float):
    from maglev_msgs.msg import ActuatorCommand, RawSample
    from rclpy.node import Node

    class Ping(Node):
        def __init__(self):
            super().__init__("ping")
            self.pub = self.create_publisher(RawSample, "raw_sample", qos)
            self.sub = self.create_subscription(ActuatorCommand, "actuator_command", self.on_reply, qos)
            self.total = warmup + count
            self.sent = {}
            self.rtt = []
            self.back = []
            self.forward = []
            self.next_seq = 0
            self.replies = 0
            self.late = 0  # paced: answer arrived after the next tick
            self.finished = threading.Event()
            self.lock = threading.Lock()
            self.last_send = 0
            self.period_ns = int(1e9 / rate) if rate > 0 else 0

        def send(self):
            with self.lock:
                seq = self.next_seq
                if seq >= self.total:
                    return False
                self.next_seq += 1
                msg = RawSample()
                msg.seq = seq
                msg.period = 1.0 / rate if rate > 0 else 0.0
                msg.current = 0.764
                msg.header.frame_id = "magnet"
                now = _mono_ns()
                _stamp(msg.header, now)
                self.sent[seq] = now
                self.last_send = now
            self.pub.publish(msg)
            return True

        def on_reply(self, msg):
            now = _mono_ns()
            with self.lock:
                t0 = self.sent.pop(msg.seq, None)
            if t0 is None:
                return
            self.replies += 1
            if msg.seq >= warmup:
                back = now - _stamp_ns(msg.header)
                rtt = now - t0
                self.rtt.append(rtt)
                self.back.append(back)
                self.forward.append(rtt - back)
                if self.period_ns and rtt > self.period_ns:
                    self.late += 1
            if msg.seq + 1 >= self.total:
                self.finished.set()
            elif not self.period_ns:
                self.send()

        def ready(self) -> bool:
            return self.pub.get_subscription_count() > 0 and self.sub.get_publisher_count() > 0

        def resend_lost(self):
            """Back to back: a lost sample (best effort) would stop the chain; resend after 50 ms."""
            if self.period_ns or self.finished.is_set():
                return
            if _mono_ns() - self.last_send > 50_000_000:
                with self.lock:
                    self.sent.clear()
                self.send()

    return Ping()


def flood(qos, count: int, rate: float, timeout: float, stop: threading.Event) -> dict:
    """Publish ``count`` messages on each of the four control topics at ``rate`` Hz
    (0: as fast as possible); waits for a subscriber on each first."""
    from maglev_msgs.msg import ActuatorCommand, GroundTruth, RawSample, StateEstimate
    from rclpy.node import Node

    node = Node("flood")
    kinds = [("raw_sample", RawSample), ("ground_truth", GroundTruth),
             ("state_estimate", StateEstimate), ("actuator_command", ActuatorCommand)]
    pubs = [(node.create_publisher(T, name, qos), T()) for name, T in kinds]
    deadline = time.monotonic() + timeout
    while any(p.get_subscription_count() < 1 for p, _ in pubs):
        if time.monotonic() > deadline or stop.is_set():
            node.destroy_node()
            return {"ok": False, "error": "no subscriber"}
        time.sleep(0.01)
    time.sleep(0.3)
    period = 1.0 / rate if rate > 0 else 0.0
    t0 = time.monotonic()
    sent = 0
    for k in range(count):
        if stop.is_set():
            break
        if period:
            target = t0 + k * period
            while True:
                left = target - time.monotonic()
                if left <= 0:
                    break
                time.sleep(min(left, 0.0005))
        ns = _mono_ns()
        for pub, msg in pubs:
            msg.seq = k
            _stamp(msg.header, ns)
            pub.publish(msg)
        sent += 1
    wall = time.monotonic() - t0
    time.sleep(0.5)
    node.destroy_node()
    return {"ok": True, "sent_per_topic": sent, "topics": len(pubs), "wall_s": wall,
            "achieved_rate_hz": sent / wall if wall > 0 else None, "requested_rate_hz": rate}


def _pace(node, period_ns: int, stop: threading.Event) -> None:
    """Send at t0 + k*period: sleep to 200 us before the tick, then spin on the clock."""
    t0 = _mono_ns() + 10_000_000
    k = 0
    while not stop.is_set():
        tick = t0 + k * period_ns
        while True:
            left = tick - _mono_ns()
            if left <= 0:
                break
            if left > 300_000:
                time.sleep((left - 200_000) / 1e9)
        if not node.send():
            return
        k += 1


def percentile(values: Sequence[float], q: float) -> float:
    if not values:
        return float("nan")
    s = sorted(values)
    idx = min(len(s) - 1, max(0, int(round(q / 100.0 * (len(s) - 1)))))
    return float(s[idx])


def summarize_ns(values: Sequence[int]) -> dict:
    us = [v / 1000.0 for v in values]
    return {"p50_us": percentile(us, 50), "p90_us": percentile(us, 90), "p99_us": percentile(us, 99),
            "max_us": max(us) if us else float("nan"), "n": len(us)}


def cpu_seconds(pid: int | str = "self") -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rpartition(")")[2].split()
    tck = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / tck


# ----------------------------------------------------------------------------


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="pingpong", description=__doc__.split("\n\n")[0])
    p.add_argument("role", choices=("ping", "pong", "est", "ctl", "chain", "flood"))
    p.add_argument("--executor", choices=EXECUTORS, default="single")
    p.add_argument("--spin", choices=SPINS, default="spin")
    p.add_argument("--reliability", choices=RELIABILITIES, default="reliable")
    p.add_argument("--depth", type=int, default=10)
    p.add_argument("--ns", default="", help="namespace of the nodes")
    p.add_argument("--count", type=int, default=3000, help="ping: measured samples")
    p.add_argument("--warmup", type=int, default=300, help="ping: samples not measured")
    p.add_argument("--rate", type=float, default=0.0, help="ping: Hz, 0 = back to back")
    p.add_argument("--timeout", type=float, default=60.0, help="ping: give up after S")
    p.add_argument("--direct", action="store_true",
                   help="chain: the estimate reaches the controller-like node by a direct call")
    args = p.parse_args(list(argv))
    return args


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    args = parse_args(argv)
    if args.ns:
        ros_args = (ros_args or ["--ros-args"]) + ["-r", f"__ns:=/{args.ns.strip('/')}"]

    import rclpy

    rclpy.init(args=["pingpong", *ros_args],
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = install_stop_handlers()
    qos = make_qos(args.reliability, args.depth)
    executor = make_executor(args.executor)
    code = 0
    nodes = []
    try:
        if args.role in ("pong", "est", "ctl", "chain"):
            if args.role == "pong":
                nodes = [make_pong_node(qos)]
            else:
                chain = make_chain_nodes(qos, direct=args.direct and args.role == "chain")
                nodes = {"est": chain[:1], "ctl": chain[1:], "chain": chain}[args.role]
                for n in chain:
                    if n not in nodes:
                        n.destroy_node()
            for n in nodes:
                executor.add_node(n)
            print("pingpong: ready", flush=True)
            spin_until(executor, stop, args.spin)
            return 0
        if args.role == "flood":
            print(json.dumps(flood(qos, args.count, args.rate, args.timeout, stop)), flush=True)
            return 0
        ping = make_ping_node(qos, args.count, args.rate, args.warmup, args.timeout)
        nodes = [ping]
        executor.add_node(ping)
        deadline = time.monotonic() + args.timeout
        result = {"ok": False}

        def worker():
            # wait for discovery, then run the measurement
            while not stop.is_set() and not ping.ready():
                if time.monotonic() > deadline:
                    result["error"] = "no answer: pong not discovered"
                    stop.set()
                    return
                time.sleep(0.02)
            time.sleep(0.2)
            c0, w0 = cpu_seconds(), time.monotonic()
            if ping.period_ns:
                pacer = threading.Thread(target=_pace, args=(ping, ping.period_ns, stop), daemon=True)
                pacer.start()
            else:
                ping.send()
            while not ping.finished.wait(0.05):
                ping.resend_lost()
                if stop.is_set() or time.monotonic() > deadline:
                    result["error"] = "timed out"
                    break
            result["cpu_fraction"] = (cpu_seconds() - c0) / max(1e-9, time.monotonic() - w0)
            result["wall_s"] = time.monotonic() - w0
            result["ok"] = ping.finished.is_set()
            stop.set()

        t = threading.Thread(target=worker, daemon=True)
        t.start()
        spin_until(executor, stop, args.spin)
        t.join(5.0)
        lost = ping.total - args.warmup - len(ping.rtt)
        result.update({
            "executor": args.executor, "spin": args.spin, "reliability": args.reliability,
            "depth": args.depth, "rate_hz": args.rate, "count": args.count,
            "received": len(ping.rtt), "lost": max(0, lost),
            "rtt": summarize_ns(ping.rtt), "forward": summarize_ns(ping.forward),
            "back": summarize_ns(ping.back),
            "hop_latency_us": percentile([v / 1000.0 for v in ping.back + ping.forward], 50),
            "late": ping.late,
            "rmw": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
            "profile": os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", ""),
            "publication_mode": os.environ.get("RMW_FASTRTPS_PUBLICATION_MODE", ""),
        })
        print(json.dumps(result), flush=True)
        code = 0 if result["ok"] else 1
    finally:
        for n in nodes:
            try:
                n.destroy_node()
            except Exception:  # noqa: BLE001
                pass
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
