"""Board link codec (docs/board_protocol.md): layout, round trip, rejections."""
import struct
import zlib

import pytest

from maglev_driver import protocol as pr

SAMPLE = pr.SamplePacket(seq=123456789012, board_time_ns=987654321, period_ns=1_000_000,
                         flags=pr.S_ENABLED | pr.S_LATE_COMMAND, encoder=(-5, 2_000_000_000),
                         cmd_seq=123456789011, rx_commands=42, rx_rejected=3,
                         adc=(2444, 20110, -1, 32767, -32768), dac=(11436, 14746, -14746))
COMMAND = pr.CommandPacket(seq=123456789012, tx_count=7, flags=pr.C_ENABLE | pr.C_REENABLE,
                           dac=(11436, -1, 32767))


def crc(data: bytes) -> bytes:
    return struct.pack("<I", zlib.crc32(data) & 0xFFFFFFFF)


def test_sizes_match_the_document():
    assert pr.SAMPLE_SIZE == 76 and pr.COMMAND_SIZE == 32
    assert pr.SAMPLE_SIZE <= pr.MAX_PACKET_SIZE and pr.COMMAND_SIZE <= pr.MAX_PACKET_SIZE


def test_sample_layout_is_the_documented_one():
    # built field by field from the table in docs/board_protocol.md, not from the codec's structs
    body = (b"MLEV" + bytes([1, 1]) + (76).to_bytes(2, "little")
            + (123456789012).to_bytes(8, "little") + (987654321).to_bytes(8, "little")
            + (1_000_000).to_bytes(4, "little") + (0b101).to_bytes(4, "little")
            + (-5).to_bytes(4, "little", signed=True) + (2_000_000_000).to_bytes(4, "little", signed=True)
            + (123456789011).to_bytes(8, "little") + (42).to_bytes(4, "little") + (3).to_bytes(4, "little")
            + b"".join(v.to_bytes(2, "little", signed=True) for v in (2444, 20110, -1, 32767, -32768))
            + b"".join(v.to_bytes(2, "little", signed=True) for v in (11436, 14746, -14746)))
    golden = body + crc(body)
    assert len(golden) == 76
    assert pr.encode_sample(SAMPLE) == golden
    assert pr.decode_sample(golden) == SAMPLE


def test_command_layout_is_the_documented_one():
    body = (b"MLEV" + bytes([1, 2]) + (32).to_bytes(2, "little")
            + (123456789012).to_bytes(8, "little") + (7).to_bytes(4, "little") + (3).to_bytes(2, "little")
            + b"".join(v.to_bytes(2, "little", signed=True) for v in (11436, -1, 32767)))
    golden = body + crc(body)
    assert pr.encode_command(COMMAND) == golden
    cmd = pr.decode_command(golden)
    assert cmd == COMMAND and cmd.enable and cmd.reenable


def test_round_trip_extremes():
    for p in (pr.SamplePacket(0, 0, 1, 0, (pr.INT32_MIN, pr.INT32_MAX), pr.NO_COMMAND, 0, 0,
                              (0,) * 5, (0,) * 3),
              pr.SamplePacket(pr.UINT64_MAX, pr.UINT64_MAX, pr.UINT32_MAX, pr.SAMPLE_FLAGS_MASK, (0, 0),
                              0, pr.UINT32_MAX, pr.UINT32_MAX, (pr.INT16_MAX,) * 5, (pr.INT16_MIN,) * 3)):
        assert pr.decode_sample(pr.encode_sample(p)) == p
    c = pr.CommandPacket(pr.UINT64_MAX, pr.UINT32_MAX, 0, (pr.INT16_MIN, 0, pr.INT16_MAX))
    assert pr.decode_command(pr.encode_command(c)) == c
    assert pr.decode_command(bytearray(pr.encode_command(c))) == c          # any buffer type
    assert pr.decode_command(memoryview(pr.encode_command(c))) == c


@pytest.mark.parametrize("field,value", [("seq", -1), ("seq", 1 << 64), ("period_ns", 0), ("flags", 1 << 12),
                                         ("encoder", (1 << 31, 0)), ("adc", (40000, 0, 0, 0, 0)),
                                         ("dac", (0, 0)), ("rx_commands", 1 << 32)])
def test_encode_refuses_values_that_do_not_fit(field, value):
    from dataclasses import replace
    with pytest.raises(ValueError):
        pr.encode_sample(replace(SAMPLE, **{field: value}))


def reason(fn, data):
    with pytest.raises(pr.DecodeError) as err:
        fn(data)
    return err.value.reason


def reseal(data: bytes) -> bytes:
    return data[:-4] + crc(data[:-4])


def test_rejections_by_reason():
    good = pr.encode_sample(SAMPLE)
    assert reason(pr.decode_sample, b"") == "short"
    assert reason(pr.decode_sample, good[:11]) == "short"
    assert reason(pr.decode_sample, good + bytes(200)) == "oversized"
    assert reason(pr.decode_sample, bytes(pr.MAX_PACKET_SIZE + 1)) == "oversized"
    assert reason(pr.decode_sample, reseal(b"MLEX" + good[4:])) == "bad_magic"
    assert reason(pr.decode_sample, reseal(good[:4] + b"\x02" + good[5:])) == "bad_version"
    assert reason(pr.decode_sample, reseal(good[:5] + b"\x07" + good[6:])) == "bad_type"
    assert reason(pr.decode_sample, pr.encode_command(COMMAND)) == "bad_type"     # a command is no sample
    assert reason(pr.decode_command, good) == "bad_type"
    assert reason(pr.decode_sample, reseal(good[:6] + (75).to_bytes(2, "little") + good[8:])) == "bad_length"
    assert reason(pr.decode_sample, reseal(good[:-4] + b"\0\0\0\0" + good[-4:])) == "bad_length"   # 80 bytes
    assert reason(pr.decode_sample, good[:-1] + bytes([good[-1] ^ 1])) == "bad_crc"
    flipped = bytearray(good)
    flipped[40] ^= 0x10
    assert reason(pr.decode_sample, bytes(flipped)) == "bad_crc"
    no_period = bytearray(good)
    no_period[24:28] = bytes(4)
    assert reason(pr.decode_sample, reseal(bytes(no_period))) == "bad_field"
    reserved = bytearray(good)
    reserved[28:32] = (1 << 20).to_bytes(4, "little")
    assert reason(pr.decode_sample, reseal(bytes(reserved))) == "bad_field"
    cmd = bytearray(pr.encode_command(COMMAND))
    cmd[20:22] = (4).to_bytes(2, "little")
    assert reason(pr.decode_command, reseal(bytes(cmd))) == "bad_field"
    assert reason(pr.decode_sample, "not bytes") == "short"


def test_every_reason_is_documented():
    text = (__import__("pathlib").Path(__file__).resolve().parents[2] / "docs" / "board_protocol.md").read_text()
    for r in pr.REJECT_REASONS + ("foreign_source",):
        assert f"`{r}`" in text, r
