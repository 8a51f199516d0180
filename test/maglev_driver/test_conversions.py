"""Counts/codes <-> SI of the driver against SPEC §10 (thesis (2.1), (2.2))."""
import math
from dataclasses import replace

import pytest

from maglev_driver import conversions as cv
from maglev_driver import protocol as pr
from maglev_driver.config import build_config
from maglev_driver.core import (FLAG_LATE_COMMAND, FLAG_LINK_LOSS, FLAG_ON_SUPPORT, FLAG_POLE_CONTACT,
                                FLAG_SATURATED_ADC, DriverCore)

S = build_config({}).scales                                 # plant.yaml's scales section
BOARD = ("127.0.0.1", 47002)


def sample_packet(seq, encoder=(0, 0), adc=(0, 0, 0, 0, 0), dac=(0, 0, 0), flags=pr.S_ENABLED,
                  period_ns=1_000_000):
    return pr.encode_sample(pr.SamplePacket(
        seq=seq, board_time_ns=seq * period_ns, period_ns=period_ns, flags=flags, encoder=encoder,
        cmd_seq=pr.NO_COMMAND, rx_commands=0, rx_rejected=0, adc=adc, dac=dac))


def test_speed_command_0225_m_per_s_is_4_5_volt():
    # (2.2): V = 60 / (500 rpm/V * 6e-3 m) * u = 20 V/(m/s) * u
    assert S.volts_per_speed == pytest.approx(20.0)
    assert cv.speed_command_voltage(0.225, S) == pytest.approx(4.5, rel=1e-12)
    assert cv.speed_from_command_voltage(4.5, S) == pytest.approx(0.225, rel=1e-12)
    code, clamped = cv.speed_to_code(0.225, S)
    assert not clamped
    assert code == round(4.5 / 10.0 * 32768)                  # 14746 on a +-10 V DAC
    assert cv.code_to_volts(code, S.dac_full_scale) == pytest.approx(4.5, abs=10.0 / 32768)


def test_one_count_per_0_1_ms_is_29_3_mm_per_s():
    # (2.1): ys_dot = 6e-3 / (2048 * Ts) * dENC with Ts = 0.1 ms
    v = cv.slider_speed(1, 1e-4, S)
    assert v == pytest.approx(6e-3 / (2048 * 1e-4), rel=1e-15)
    assert v * 1e3 == pytest.approx(29.3, abs=0.005)          # 29.297 mm/s
    # the same speed at the 1 kHz loop period is 10 counts per sample
    assert cv.slider_speed(10, 1e-3, S) == pytest.approx(v, rel=1e-12)


def test_driver_core_velocity_from_encoder_counts_at_0_1_ms():
    core = DriverCore(build_config({"period": 1e-4, "link_timeout": 0.02}))
    out = [core.on_datagram(sample_packet(k, encoder=(k, -2 * k), period_ns=100_000), BOARD, k * 1e-4)
           for k in range(5)]
    assert out[0].slider_velocity == (0.0, 0.0)               # no difference yet
    for s in out[1:]:
        assert s.slider_velocity[0] * 1e3 == pytest.approx(29.297, abs=1e-3)
        assert s.slider_velocity[1] * 1e3 == pytest.approx(-58.594, abs=1e-3)
    assert out[4].slider_position[0] == pytest.approx(4 * 6e-3 / 2048)


def test_velocity_spans_a_gap_and_an_encoder_wrap():
    core = DriverCore(build_config({}))
    start = pr.INT32_MAX - 5
    core.on_datagram(sample_packet(0, encoder=(start, 0)), BOARD, 0.0)
    wrapped = cv.slider_position_to_counts((start + 30) * S.metres_per_count, S)
    assert wrapped < 0                                         # wrapped into int32
    s = core.on_datagram(sample_packet(3, encoder=(wrapped, 0)), BOARD, 3e-3)
    assert s.gap == 2
    # 30 counts over 3 samples of 1 ms: 10 counts per sample
    assert s.slider_velocity[0] == pytest.approx(cv.slider_speed(10, 1e-3, S))
    assert cv.count_delta(pr.INT32_MIN, pr.INT32_MAX) == 1
    assert cv.count_delta(pr.INT32_MAX, pr.INT32_MIN) == -1


def test_coil_current_through_shunt_and_x10_amplifier():
    # 0.764 A (I1, Table 2.1) -> 76.4 mV across 0.1 ohm -> 0.764 V after x10
    assert (S.shunt_resistance, S.shunt_amp_gain) == (0.1, 10.0)
    code, clamped = cv.current_to_code(0.764, S)
    assert not clamped
    assert code == round(0.764 * 0.1 * 10 / 10.0 * 32768)
    assert cv.current_from_code(code, S) == pytest.approx(0.764, abs=10.0 / 32768 / 2)
    assert cv.code_to_volts(code, S.shunt_adc_full_scale) / 10 / 0.1 == pytest.approx(
        cv.current_from_code(code, S))


def test_hall_voltages_are_the_amplified_board_values():
    # h of (3.16) / Table 3.3 is read after the x10 amplifier (docs/board_protocol.md section 4)
    assert S.hall_adc_gain == 1.0
    for h in (1.257, 1.256, 1.247, 1.251):                    # H11..H14, Table 3.3
        code, clamped = cv.hall_to_code(h, S)
        assert not clamped
        assert cv.code_to_volts(code, S.hall_adc_full_scale) == pytest.approx(h, abs=10.0 / 32768)
        assert cv.hall_from_code(code, 0, S) == pytest.approx(h, abs=10.0 / 32768 / 2)
    element = replace(S, hall_adc_gain=10.0)                     # the other reading: element voltage
    code, _ = cv.hall_to_code(0.1257, element)
    assert cv.code_to_volts(code, element.hall_adc_full_scale) == pytest.approx(1.257, abs=1e-3)


def test_calibration_is_gain_then_offset():
    cal = cv.Calibration(current_gain=1.1, current_offset=-0.01, hall_gain=(1, 1, 0.9, 1),
                         hall_offset=(0, 0, 0.02, 0), slider_position_offset=(0.1, -0.2))
    code, _ = cv.current_to_code(0.5, S)
    assert cv.current_from_code(code, S, cal) == pytest.approx(1.1 * cv.current_from_code(code, S) - 0.01)
    hc, _ = cv.hall_to_code(1.25, S)
    assert cv.hall_from_code(hc, 2, S, cal) == pytest.approx(0.9 * cv.hall_from_code(hc, 2, S) + 0.02)
    assert cv.slider_position(0, 1, S, cal) == -0.2


def test_dac_coil_code_roundtrip_and_clamping():
    code, clamped = cv.coil_voltage_to_code(3.49, S)
    assert not clamped and cv.coil_voltage_from_code(code, S) == pytest.approx(3.49, abs=10 / 32768)
    assert cv.coil_voltage_to_code(25.0, S) == (32767, True)
    assert cv.coil_voltage_to_code(-25.0, S) == (-32768, True)
    assert cv.volts_to_code(math.nan, 10.0) == (0, True)
    amp = replace(S, coil_amp_gain=2.0)
    code, _ = cv.coil_voltage_to_code(8.0, amp)               # 4 V at the DAC
    assert cv.code_to_volts(code, amp.dac_full_scale) == pytest.approx(4.0, abs=1e-3)


def test_command_clamped_to_limits_and_counted():
    core = DriverCore(build_config({"limits.coil_voltage_max": 8.0, "limits.slider_speed_max": 0.3}))
    core.on_datagram(sample_packet(0), BOARD, 0.0)
    cmd = pr.decode_command(core.command_datagram(0, 50.0, [1.0, -1.0], True, 0.0))
    assert cv.coil_voltage_from_code(cmd.dac[0], S) == pytest.approx(8.0, abs=1e-3)
    assert cv.speed_from_code(cmd.dac[1], S) == pytest.approx(0.3, abs=1e-4)
    assert cv.speed_from_code(cmd.dac[2], S) == pytest.approx(-0.3, abs=1e-4)
    assert cmd.enable and core.commands.clamped == 1
    # a non-finite command becomes a disable, never NaN codes
    cmd = pr.decode_command(core.command_datagram(0, math.nan, [0.0, 0.0], True, 0.0))
    assert not cmd.enable and cmd.dac == (0, 0, 0) and core.commands.invalid == 1


def test_sample_reports_applied_input_from_latched_dac_codes():
    core = DriverCore(build_config({}))
    dac = (cv.coil_voltage_to_code(3.49, S)[0], cv.speed_to_code(0.225, S)[0], cv.speed_to_code(-0.1, S)[0])
    s = core.on_datagram(sample_packet(0, dac=dac), BOARD, 0.0)
    assert s.coil_voltage == pytest.approx(3.49, abs=1e-3)
    assert s.slider_command[0] == pytest.approx(0.225, abs=1e-4)
    assert s.slider_command[1] == pytest.approx(-0.1, abs=1e-4)
    assert s.enabled


def test_board_flags_map_to_raw_sample_flags():
    core = DriverCore(build_config({}))
    flags = pr.S_TRIPPED | pr.S_LATE_COMMAND | pr.S_SIM_ON_SUPPORT | pr.S_SIM_POLE_CONTACT
    s = core.on_datagram(sample_packet(0, flags=flags, adc=(32767, 0, 0, 0, 0)), BOARD, 0.0)
    assert s.flags == FLAG_LINK_LOSS | FLAG_LATE_COMMAND | FLAG_ON_SUPPORT | FLAG_POLE_CONTACT | FLAG_SATURATED_ADC
    assert not s.enabled


def test_flag_values_match_the_message_definition():
    msg = pytest.importorskip("maglev_msgs.msg")
    r = msg.RawSample
    assert (r.FLAG_SATURATED_ADC, r.FLAG_POLE_CONTACT, r.FLAG_ON_SUPPORT, r.FLAG_LINK_LOSS,
            r.FLAG_LATE_COMMAND) == (FLAG_SATURATED_ADC, FLAG_POLE_CONTACT, FLAG_ON_SUPPORT,
                                     FLAG_LINK_LOSS, FLAG_LATE_COMMAND)
