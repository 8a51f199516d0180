"""Fuzz the board-link parser and the driver's state machine (benchmark command).

``python -m maglev_driver.fuzz [--count 100000] [--seed 0]`` feeds random and
mutated datagrams (bit flips, truncation, extension, random bodies with a
correct CRC, wrong types, foreign sources, replays, reordering) to
``decode_sample``/``decode_command`` and to a :class:`DriverCore`, and checks
after every datagram that

- nothing but ``DecodeError`` escapes a decoder, and nothing at all escapes
  ``DriverCore.on_datagram``;
- a decoded packet re-encodes to exactly the same bytes (the layout is canonical);
- every datagram is counted exactly once (accepted, stale, duplicate,
  out-of-order or rejected by reason); a published sample is finite and its
  seq is the link's last seq; the last seq only moves back on a counted resync;

and, at the end, that a valid continuation of the stream is still accepted.
Exit status 0 when every check held.
"""
from __future__ import annotations

import argparse
import math
import random
import struct
import sys
import time
import zlib
from collections import Counter
from typing import Dict, List, Optional, Tuple

from . import protocol as pr
from .config import build_config
from .core import DriverCore

BOARD = ("127.0.0.1", 47002)


def random_sample(rng: random.Random, seq: int, t_ns: int) -> pr.SamplePacket:
    return pr.SamplePacket(
        seq=seq, board_time_ns=t_ns, period_ns=1_000_000,
        flags=rng.getrandbits(10) if rng.random() < 0.3 else pr.S_ENABLED,
        encoder=(rng.randint(pr.INT32_MIN, pr.INT32_MAX), rng.randint(-5000, 5000)),
        cmd_seq=max(0, seq - 1), rx_commands=rng.getrandbits(32), rx_rejected=rng.getrandbits(8),
        adc=tuple(rng.randint(pr.INT16_MIN, pr.INT16_MAX) for _ in range(5)),
        dac=tuple(rng.randint(pr.INT16_MIN, pr.INT16_MAX) for _ in range(3)))


def random_command(rng: random.Random) -> pr.CommandPacket:
    return pr.CommandPacket(seq=rng.getrandbits(64), tx_count=rng.getrandbits(32),
                            flags=rng.getrandbits(2),
                            dac=tuple(rng.randint(pr.INT16_MIN, pr.INT16_MAX) for _ in range(3)))


def fix_crc(data: bytes) -> bytes:
    if len(data) < pr.MIN_PACKET_SIZE:
        return data
    body = data[:-4]
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def mutate(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    op = rng.randrange(7)
    if op == 0 and b:                                   # bit flips
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif op == 1 and b:                                 # byte overwrite
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] = rng.getrandbits(8)
    elif op == 2:                                       # truncate
        del b[rng.randrange(len(b) + 1):]
    elif op == 3:                                       # extend
        b += bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 200)))
    elif op == 4 and len(b) >= 8:                       # header field edits
        field = rng.randrange(3)
        if field == 0:
            b[4] = rng.getrandbits(8)                   # version
        elif field == 1:
            b[5] = rng.getrandbits(8)                   # type
        else:
            b[6:8] = struct.pack("<H", rng.getrandbits(16))
    elif op == 5 and len(b) > 8:                        # random body, header kept
        for i in range(8, len(b)):
            b[i] = rng.getrandbits(8)
    else:                                               # splice with a random tail
        cut = rng.randrange(len(b) + 1)
        b = b[:cut] + bytearray(rng.getrandbits(8) for _ in range(rng.randint(0, 100)))
    out = bytes(b)
    return fix_crc(out) if rng.random() < 0.5 else out


class FuzzFailure(AssertionError):
    pass


def check_decoders(data: bytes) -> Optional[str]:
    """Decode ``data`` both ways; returns the reason of a rejection or None."""
    reason = None
    for decode, encode in ((pr.decode_sample, pr.encode_sample), (pr.decode_command, pr.encode_command)):
        try:
            pkt = decode(data)
        except pr.DecodeError as exc:
            if exc.reason not in pr.REJECT_REASONS:
                raise FuzzFailure(f"unknown reject reason {exc.reason!r}")
            reason = reason or exc.reason
            continue
        except Exception as exc:  # noqa: BLE001 - this is what the fuzzer looks for
            raise FuzzFailure(f"{decode.__name__} raised {type(exc).__name__}: {exc} on {data.hex()}") from exc
        if encode(pkt) != bytes(data):
            raise FuzzFailure(f"{decode.__name__}: re-encoding differs for {data.hex()}")
    return reason


def _accounted(core: DriverCore) -> int:
    c = core.link.counters
    return c.accepted + c.stale + c.duplicates + c.out_of_order + c.rejected_total


def run(count: int = 100_000, seed: int = 0) -> Dict[str, int]:
    """Run ``count`` fuzz cases; raises FuzzFailure on the first broken check."""
    rng = random.Random(seed)
    core = DriverCore(build_config({}), start_time=0.0)
    now = 0.0
    seq, t_ns = 0, 0
    history: List[bytes] = []
    kinds: Counter = Counter()
    for n in range(count):
        now += 1e-4 * rng.random() * 20
        r = rng.random()
        src: Tuple[str, int] = BOARD
        if r < 0.25:                                     # valid next sample (sometimes with a gap)
            seq += 1 if rng.random() < 0.9 else rng.randint(2, 50)
            t_ns = seq * 1_000_000
            data = pr.encode_sample(random_sample(rng, seq, t_ns))
            history.append(data)
            history = history[-200:]
            kind = "valid"
        elif r < 0.55 and history:                       # mutated valid packet
            data = mutate(rng, rng.choice(history))
            kind = "mutated"
        elif r < 0.65 and history:                       # replay (duplicate / out of order)
            data = rng.choice(history)
            kind = "replay"
        elif r < 0.75:                                   # random bytes
            data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 200)))
            kind = "random"
        elif r < 0.82:                                   # valid command sent to the driver
            data = pr.encode_command(random_command(rng))
            kind = "command"
        elif r < 0.9:                                    # valid layout, random values
            p = random_sample(rng, rng.getrandbits(64), rng.getrandbits(64))
            data = pr.encode_sample(p)
            kind = "random_fields"
        else:                                            # foreign source
            data = pr.encode_sample(random_sample(rng, seq + 1, t_ns))
            src = (rng.choice(["127.0.0.1", "127.0.0.2", "10.0.0.1"]), rng.choice([47002, 47003, 1]))
            kind = "foreign" if src != BOARD else "valid_dup"
        kinds[kind] += 1
        check_decoders(data)
        before_seq, before_resyncs = core.link.last_seq, core.link.counters.resyncs
        before = _accounted(core)
        try:
            sample = core.on_datagram(data, src, now)
            if rng.random() < 0.2:
                core.poll(now)
            if rng.random() < 0.2 and core.last_sample is not None:
                core.command_datagram(core.last_sample.seq, rng.uniform(-50, 50),
                                      [rng.uniform(-2, 2), rng.choice([0.1, math.nan, math.inf])],
                                      rng.random() < 0.5, now)
        except Exception as exc:  # noqa: BLE001
            raise FuzzFailure(f"case {n} ({kind}): DriverCore raised {type(exc).__name__}: {exc}") from exc
        if _accounted(core) != before + 1 or core.link.counters.datagrams != _accounted(core):
            raise FuzzFailure(f"case {n} ({kind}): datagram not counted exactly once")
        if sample is not None:
            vals = [sample.current, sample.coil_voltage, *sample.hall, *sample.slider_position,
                    *sample.slider_velocity, *sample.slider_command]
            if not all(math.isfinite(v) for v in vals):
                raise FuzzFailure(f"case {n} ({kind}): non-finite sample {sample}")
            if sample.seq != core.link.last_seq:
                raise FuzzFailure(f"case {n} ({kind}): published seq {sample.seq} != last seq")
        if before_seq is not None and core.link.last_seq is not None and core.link.last_seq < before_seq \
                and core.link.counters.resyncs == before_resyncs:
            raise FuzzFailure(f"case {n} ({kind}): last seq moved back without a resync")
        core.drain_logs()
    # the stream still works: after a silence (link lost) a restarted board is accepted,
    # and so is its next sample
    now += 1.0
    core.poll(now)
    for k in (0, 1):
        data = pr.encode_sample(random_sample(rng, k, k * 1_000_000))
        if core.on_datagram(data, BOARD, now + k * 1e-3) is None:
            raise FuzzFailure(f"valid sample {k} after the fuzz run was not accepted")
    core.diagnostics(now)
    stats = dict(kinds)
    stats.update({f"rejected_{k}": v for k, v in core.link.counters.rejected.items()})
    stats.update(accepted=core.link.counters.accepted, stale=core.link.counters.stale,
                 duplicates=core.link.counters.duplicates, out_of_order=core.link.counters.out_of_order,
                 resyncs=core.link.counters.resyncs)
    return stats


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="maglev_driver.fuzz", description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=100_000, help="number of datagrams (default 1e5)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        stats = run(args.count, args.seed)
    except FuzzFailure as exc:
        print(f"fuzz: FAILED: {exc}", file=sys.stderr)
        return 1
    dt = time.perf_counter() - t0
    print(f"fuzz: {args.count} datagrams in {dt:.2f} s ({args.count / dt:.0f}/s), seed {args.seed}: all checks held")
    for k in sorted(stats):
        print(f"  {k}: {stats[k]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
