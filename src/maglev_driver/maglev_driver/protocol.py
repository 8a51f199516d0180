"""Codec of the driver <-> I/O-board UDP link (pure; see docs/board_protocol.md).

Two fixed-layout, little-endian packet types share an 8-byte header and end
with a CRC32 (``zlib.crc32``) of every byte before it:

- ``SamplePacket`` (board -> driver, 76 bytes): one sample taken by the board
  on its own clock: raw ADC codes, cumulative encoder counts, the DAC codes
  latched over ``[t_k, t_{k+1})`` and status flags.
- ``CommandPacket`` (driver -> board, 32 bytes): the DAC codes answering one
  sample, an enable bit and a re-enable bit.

Decoding never raises anything but :class:`DecodeError`, whose ``reason`` is
one of :data:`REJECT_REASONS`, so a receiver can count rejections by cause.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Tuple

MAGIC = b"MLEV"
VERSION = 1

TYPE_SAMPLE = 1
TYPE_COMMAND = 2

#: largest datagram either side accepts; anything longer is rejected unread
MAX_PACKET_SIZE = 128
#: receive buffer: larger than MAX_PACKET_SIZE so oversized datagrams are seen as such
RECV_BUFFER_SIZE = 2048

HEADER = struct.Struct("<4sBBH")          # magic, version, type, length
SAMPLE_BODY = struct.Struct("<QQIIiiQII5h3h")
COMMAND_BODY = struct.Struct("<QIH3h")
CRC = struct.Struct("<I")

SAMPLE_SIZE = HEADER.size + SAMPLE_BODY.size + CRC.size      # 76
COMMAND_SIZE = HEADER.size + COMMAND_BODY.size + CRC.size    # 32
MIN_PACKET_SIZE = HEADER.size + CRC.size

#: ``cmd_seq`` of a sample when no command has been latched since boot
NO_COMMAND = 0xFFFF_FFFF_FFFF_FFFF

# --- sample status flags (u32) ---------------------------------------------
S_ENABLED = 1 << 0          # power stage enabled over [t_k, t_k+1)
S_TRIPPED = 1 << 1          # command time-out latched: safe output until re-enable
S_LATE_COMMAND = 1 << 2     # no new command since the previous tick: old/safe one held
S_ADC_SATURATED = 1 << 3    # an ADC channel is at its range limit
S_WAITING = 1 << 4          # no valid command since boot: safe output
S_CMD_REJECTED = 1 << 5     # the board rejected a command packet since the previous sample
S_REENABLED = 1 << 6        # a re-enable was accepted at this tick
S_LOCKSTEP = 1 << 7         # board clock is simulated (emulator lockstep): no wall-time checks
S_SIM_POLE_CONTACT = 1 << 8  # emulator only: the ball touches the pole face
S_SIM_ON_SUPPORT = 1 << 9    # emulator only: the ball rests on the landing support
SAMPLE_FLAGS_MASK = (1 << 10) - 1

# --- command flags (u16) ----------------------------------------------------
C_ENABLE = 1 << 0           # apply the DAC codes; clear: safe output
C_REENABLE = 1 << 1         # leave the tripped state (explicit operator re-enable)
COMMAND_FLAGS_MASK = C_ENABLE | C_REENABLE

INT16_MIN, INT16_MAX = -32768, 32767
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1
UINT32_MAX = (1 << 32) - 1
UINT64_MAX = (1 << 64) - 1

REJECT_REASONS = (
    "short",          # fewer bytes than header + CRC
    "oversized",      # more than MAX_PACKET_SIZE bytes
    "bad_magic",
    "bad_version",
    "bad_type",       # unknown type, or a valid type the receiver does not take
    "bad_length",     # length field disagrees with the datagram or the type's size
    "bad_crc",
    "bad_field",      # reserved flag bits set, zero period, ...
)


class DecodeError(ValueError):
    """A datagram that is not a valid packet; ``reason`` is in REJECT_REASONS."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class SamplePacket:
    """One board sample (all raw integers; conversions.py turns them into SI)."""

    seq: int                      # u64 sample index k, 0 after board reset
    board_time_ns: int            # u64 board clock at t_k [ns]
    period_ns: int                # u32 board sampling period [ns]
    flags: int                    # u32 S_* bits
    encoder: Tuple[int, int]      # i32 cumulative counts [ys, zs]
    cmd_seq: int                  # u64 seq answered by the latched command (NO_COMMAND: none)
    rx_commands: int              # u32 valid commands received since boot (wraps)
    rx_rejected: int              # u32 command packets rejected since boot (wraps)
    adc: Tuple[int, int, int, int, int]   # i16 [shunt, h1, h2, h3, h4]
    dac: Tuple[int, int, int]     # i16 latched [coil, slider_y, slider_z]


@dataclass(frozen=True)
class CommandPacket:
    """One command answering sample ``seq``."""

    seq: int                      # u64 seq of the sample answered
    tx_count: int                 # u32 driver's command counter (wraps)
    flags: int                    # u16 C_* bits
    dac: Tuple[int, int, int]     # i16 [coil, slider_y, slider_z]

    @property
    def enable(self) -> bool:
        return bool(self.flags & C_ENABLE)

    @property
    def reenable(self) -> bool:
        return bool(self.flags & C_REENABLE)


def _check_range(name: str, value: int, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not (low <= value <= high):
        raise ValueError(f"{name} = {value!r}: expected an integer in [{low}, {high}]")


def _seal(ptype: int, size: int, body: bytes) -> bytes:
    head = HEADER.pack(MAGIC, VERSION, ptype, size)
    data = head + body
    return data + CRC.pack(zlib.crc32(data) & 0xFFFFFFFF)


def encode_sample(p: SamplePacket) -> bytes:
    """Pack a sample; raises ValueError when a field does not fit its type."""
    _check_range("seq", p.seq, 0, UINT64_MAX)
    _check_range("board_time_ns", p.board_time_ns, 0, UINT64_MAX)
    _check_range("period_ns", p.period_ns, 1, UINT32_MAX)
    _check_range("flags", p.flags, 0, SAMPLE_FLAGS_MASK)
    _check_range("cmd_seq", p.cmd_seq, 0, UINT64_MAX)
    _check_range("rx_commands", p.rx_commands, 0, UINT32_MAX)
    _check_range("rx_rejected", p.rx_rejected, 0, UINT32_MAX)
    if len(p.encoder) != 2 or len(p.adc) != 5 or len(p.dac) != 3:
        raise ValueError("encoder/adc/dac: expected 2/5/3 values")
    for v in p.encoder:
        _check_range("encoder", v, INT32_MIN, INT32_MAX)
    for v in tuple(p.adc) + tuple(p.dac):
        _check_range("adc/dac", v, INT16_MIN, INT16_MAX)
    body = SAMPLE_BODY.pack(p.seq, p.board_time_ns, p.period_ns, p.flags,
                            p.encoder[0], p.encoder[1], p.cmd_seq,
                            p.rx_commands, p.rx_rejected, *p.adc, *p.dac)
    return _seal(TYPE_SAMPLE, SAMPLE_SIZE, body)


def encode_command(p: CommandPacket) -> bytes:
    """Pack a command; raises ValueError when a field does not fit its type."""
    _check_range("seq", p.seq, 0, UINT64_MAX)
    _check_range("tx_count", p.tx_count, 0, UINT32_MAX)
    _check_range("flags", p.flags, 0, COMMAND_FLAGS_MASK)
    if len(p.dac) != 3:
        raise ValueError("dac: expected 3 values")
    for v in p.dac:
        _check_range("dac", v, INT16_MIN, INT16_MAX)
    body = COMMAND_BODY.pack(p.seq, p.tx_count, p.flags, *p.dac)
    return _seal(TYPE_COMMAND, COMMAND_SIZE, body)


def _open(data, expected_type: int) -> memoryview:
    """Check size, header and CRC; return the body (between header and CRC)."""
    try:
        buf = memoryview(data).cast("B")
    except TypeError as exc:
        raise DecodeError("short", f"not a byte buffer ({type(data).__name__})") from exc
    n = len(buf)
    if n > MAX_PACKET_SIZE:
        raise DecodeError("oversized", f"{n} bytes > {MAX_PACKET_SIZE}")
    if n < MIN_PACKET_SIZE:
        raise DecodeError("short", f"{n} bytes < {MIN_PACKET_SIZE}")
    magic, version, ptype, length = HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        raise DecodeError("bad_magic", repr(bytes(magic)))
    if version != VERSION:
        raise DecodeError("bad_version", f"{version} != {VERSION}")
    sizes = {TYPE_SAMPLE: SAMPLE_SIZE, TYPE_COMMAND: COMMAND_SIZE}
    if ptype != expected_type:
        raise DecodeError("bad_type", f"type {ptype}, expected {expected_type}")
    if length != n or length != sizes[ptype]:
        raise DecodeError("bad_length", f"length field {length}, datagram {n}, type size {sizes[ptype]}")
    (crc,) = CRC.unpack_from(buf, n - CRC.size)
    if zlib.crc32(buf[:n - CRC.size]) & 0xFFFFFFFF != crc:
        raise DecodeError("bad_crc")
    return buf[HEADER.size:n - CRC.size]


def decode_sample(data) -> SamplePacket:
    """Parse a board sample; raises DecodeError (only) on any invalid input."""
    body = _open(data, TYPE_SAMPLE)
    f = SAMPLE_BODY.unpack_from(body, 0)
    seq, t_ns, period_ns, flags, e0, e1, cmd_seq, rx_ok, rx_rej = f[:9]
    if period_ns == 0:
        raise DecodeError("bad_field", "period_ns = 0")
    if flags & ~SAMPLE_FLAGS_MASK:
        raise DecodeError("bad_field", f"reserved flag bits 0x{flags & ~SAMPLE_FLAGS_MASK:x}")
    return SamplePacket(seq=seq, board_time_ns=t_ns, period_ns=period_ns, flags=flags,
                        encoder=(e0, e1), cmd_seq=cmd_seq, rx_commands=rx_ok,
                        rx_rejected=rx_rej, adc=tuple(f[9:14]), dac=tuple(f[14:17]))


def decode_command(data) -> CommandPacket:
    """Parse a driver command; raises DecodeError (only) on any invalid input."""
    body = _open(data, TYPE_COMMAND)
    seq, tx_count, flags, c0, c1, c2 = COMMAND_BODY.unpack_from(body, 0)
    if flags & ~COMMAND_FLAGS_MASK:
        raise DecodeError("bad_field", f"reserved flag bits 0x{flags & ~COMMAND_FLAGS_MASK:x}")
    return CommandPacket(seq=seq, tx_count=tx_count, flags=flags, dac=(c0, c1, c2))
