"""Board emulator logic and UDP endpoint, with a small stand-in backend.

The stand-in (a first-order coil and a slider integrator) keeps these tests
about the board's behaviour: latching, watchdog, re-enable, rejections.  The
simulator-backed scenarios are in test_board_rig.py.
"""
import random
import socket
import time
from dataclasses import replace
from types import SimpleNamespace

import pytest
import yaml

from maglev_driver import conversions as cv
from maglev_driver import fuzz
from maglev_driver import protocol as pr
from maglev_driver.config import build_config
from maglev_driver.core import FLAG_LATE_COMMAND, FLAG_LINK_LOSS, DriverCore
from maglev_model.params import load_params
from maglev_sim import kernel as K
from maglev_sim.rig import Rig
from maglev_sim.board_emulator import (LOCKSTEP, RUN, TRIPPED, WAITING, BoardConfig, BoardCore,
                                       BoardEmulator, config_from_dict)

DT = 1e-3
DRIVER = ("127.0.0.1", 47001)
BOARD = ("127.0.0.1", 47002)
S = BoardConfig().scales                                    # plant.yaml's scales section


class FakeRig:
    """Rig API stand-in: coil i' = (e - R i)/L, sliders integrate their command."""

    R, L = 4.57, 0.131

    def __init__(self):
        self.reset()

    def reset(self, state=None):
        self.i, self.ys, self.zs, self.t = 0.0, 0.0, 0.0, 0.0
        self.latched = SimpleNamespace(coil_voltage=0.0, slider_velocity=(0.0, 0.0), enable=False)
        self.steps = []

    def step(self, command, dt):
        c = self.latched
        e = c.coil_voltage if c.enable else 0.0
        self.i += dt * (e - self.R * self.i) / self.L
        self.ys += dt * c.slider_velocity[0]
        self.zs += dt * c.slider_velocity[1]
        self.t += dt
        self.latched = command
        self.steps.append(command)

    def sample(self):
        return SimpleNamespace(current=self.i, hall=(1.25, 1.25, 1.25, 1.25),
                               slider_position=(self.ys, self.zs))

    def truth(self):
        return SimpleNamespace(on_support=self.i < 0.3, pole_contact=False)


class Loop:
    """Driver core and board core wired in memory: one call = one period."""

    def __init__(self, board_cfg=None, driver_values=None):
        self.rig = FakeRig()
        self.board = BoardCore(board_cfg or BoardConfig(), self.rig, lockstep=True)
        self.driver = DriverCore(build_config(driver_values or {}))
        self.samples = []
        self._deliver(self.board.start())

    def _deliver(self, datagram):
        s = self.driver.on_datagram(datagram, BOARD, now=self.board.time)
        assert s is not None
        self.samples.append(s)
        return s

    def period(self, coil=3.49, slider=(0.0, 0.0), enable=True, answer=True):
        last = self.samples[-1]
        if answer:
            dg = self.driver.command_datagram(last.seq, coil, slider, enable, now=self.board.time)
            assert self.board.receive(dg, DRIVER, now=self.board.time)
        return self._deliver(self.board.tick())

    def run(self, n, **kw):
        return [self.period(**kw) for _ in range(n)]


def test_board_yaml_is_the_default_config(config_dir):
    doc = yaml.safe_load((config_dir / "board.yaml").read_text())
    assert config_from_dict(doc) == BoardConfig()


def test_board_driver_and_simulator_read_one_set_of_scales(config_dir, tmp_path):
    plant = yaml.safe_load((config_dir / "plant.yaml").read_text())
    assert BoardConfig().scales == build_config({}).scales == load_params(config_dir / "plant.yaml").scales
    assert (S.encoder_cpr, S.screw_lead, S.current_adc_gain) == (2048, 6.0e-3, 1.0)     # (2.1), SPEC 1, 10
    # another rig: a 4096-count encoder and a 0.2 ohm shunt, in the plant file alone
    plant["scales"].update(encoder_cpr=4096, shunt_resistance=0.2)
    other = tmp_path / "plant.yaml"
    other.write_text(yaml.safe_dump(plant))
    board = BoardConfig(plant_file=str(other)).scales
    assert board == build_config({"plant_file": str(other)}).scales
    assert (board.encoder_cpr, board.current_adc_gain) == (4096, 2.0)
    rig = Rig(load_params(other))
    assert rig.sensors.b.scalars[K.S_ENC_Q] == pytest.approx(6.0e-3 / 4096, rel=1e-15)
    assert rig.sensors.b.adc_gain[0] == pytest.approx(2.0, rel=1e-15)


@pytest.mark.parametrize("section,key,value,words", [
    ("timing", "command_timeout", -1.0, "timing.command_timeout"),
    ("timing", "mode", "fast", "timing.mode"),
    ("timing", "perod", 1e-3, "perod"),
    ("converters", "dac_full_scale", 10.0, "converters"),   # the scales are the plant file's
    ("network", "port", 70000, "network.port"),
])
def test_bad_board_config_is_rejected_with_a_reason(section, key, value, words):
    from maglev_model.validation import ParameterError
    with pytest.raises(ParameterError) as err:
        config_from_dict({section: {key: value}})
    assert words in str(err.value)


def test_boot_state_is_safe_and_waiting():
    loop = Loop()
    s0 = loop.samples[0]
    assert not s0.enabled and s0.board_flags & pr.S_WAITING and s0.board_flags & pr.S_LOCKSTEP
    assert s0.coil_voltage == 0.0 and s0.slider_command == (0.0, 0.0)
    # no command: stays waiting, safe output, no trip however long
    for _ in range(200):
        loop._deliver(loop.board.tick())
    assert loop.board.state == WAITING and loop.board.counters.trips == 0
    assert not loop.samples[-1].enabled


def test_one_sample_delay_and_reported_applied_input():
    loop = Loop()
    coils = [3.0 + 0.01 * k for k in range(20)]
    out = [loop.period(coil=c, slider=(0.225, -0.1)) for c in coils]
    assert loop.board.state == RUN
    for k, s in enumerate(out):
        # sample k+1 reports the command that answered sample k, applied over [t_k+1, t_k+2)
        assert s.coil_voltage == pytest.approx(coils[k], abs=10 / 32768)
        assert s.slider_command[0] == pytest.approx(0.225, abs=1e-4)
        assert s.enabled and not s.flags & FLAG_LATE_COMMAND
        assert loop.rig.steps[k].coil_voltage == pytest.approx(coils[k], abs=10 / 32768)
    sample = pr.decode_sample(loop.board._sample_datagram())
    assert sample.cmd_seq == loop.board.seq - 1
    # the slider integrated 0.225 m/s over 19 latched periods (the first period ran the safe output)
    assert out[-1].slider_position[0] == pytest.approx(19 * DT * 0.225, abs=2 * S.metres_per_count)
    assert out[-1].slider_velocity[0] == pytest.approx(0.225, abs=cv.slider_speed(1, DT, S))


def test_missing_command_holds_the_last_one_and_flags_it():
    loop = Loop()
    loop.run(5, coil=4.0)
    s = loop.period(answer=False)
    assert s.flags & FLAG_LATE_COMMAND and s.enabled
    assert s.coil_voltage == pytest.approx(4.0, abs=1e-3)          # held
    assert not loop.period(coil=4.0).flags & FLAG_LATE_COMMAND


def test_disable_gives_the_safe_output_without_a_trip():
    loop = Loop(BoardConfig(safe_coil_voltage=-1.0))
    loop.run(5, coil=4.0)
    s = loop.period(coil=4.0, slider=(0.2, 0.2), enable=False)
    s = loop.period(coil=4.0, slider=(0.2, 0.2), enable=False)
    assert not s.enabled and s.coil_voltage == pytest.approx(-1.0, abs=1e-3)
    assert s.slider_command == (0.0, 0.0) and loop.board.state == RUN
    assert loop.period(coil=4.0).enabled


def test_command_timeout_trips_after_50_ms_and_needs_an_explicit_reenable():
    loop = Loop()
    loop.run(20, coil=4.0)
    # 100 ms of link loss: the driver stops answering
    lost = [loop.period(answer=False) for _ in range(100)]
    tripped_at = next(k for k, s in enumerate(lost) if s.flags & FLAG_LINK_LOSS)
    # last valid command arrived during the period before the loss; > 50 ms later the board trips
    assert tripped_at in (49, 50)
    assert all(s.enabled for s in lost[:tripped_at])                # held until the time-out
    for s in lost[tripped_at:]:
        assert not s.enabled and s.coil_voltage == 0.0 and s.slider_command == (0.0, 0.0)
        assert s.board_flags & pr.S_TRIPPED
    assert loop.driver.board_tripped and loop.driver.board_trips == 1
    level, message, _ = loop.driver.diagnostics(loop.board.time)
    assert level == 2 and "time-out" in message
    assert loop.rig.i < 0.2 * 4.0 / FakeRig.R                       # coil current decaying (L/R = 29 ms)
    # commands come back: the board stays at the safe output
    back = loop.run(30, coil=4.0)
    assert all(not s.enabled and s.flags & FLAG_LINK_LOSS for s in back)
    assert loop.board.state == TRIPPED
    # explicit re-enable: the next command carries the bit, the tick after applies it
    loop.driver.request_reenable()
    s = loop.period(coil=4.0)
    assert s.enabled and s.board_flags & pr.S_REENABLED and not s.flags & FLAG_LINK_LOSS
    assert s.coil_voltage == pytest.approx(4.0, abs=1e-3)
    assert loop.board.state == RUN and loop.board.counters.reenables == 1
    assert not loop.driver.board_tripped and not loop.driver.reenable_pending
    assert all(s.enabled for s in loop.run(10, coil=4.0))


def test_reenable_while_running_changes_nothing():
    loop = Loop()
    loop.run(3)
    loop.driver.request_reenable()
    s = loop.period()
    assert s.enabled and not s.board_flags & pr.S_REENABLED and loop.board.state == RUN


def test_board_rejects_bad_command_datagrams():
    loop = Loop()
    loop.run(5)
    b, d = loop.board, loop.driver
    k = loop.samples[-1].seq
    good = d.command_datagram(k, 3.0, [0, 0], True, 0.0)
    assert not b.receive(good, ("127.0.0.1", 47009))                # foreign port
    assert not b.receive(good, ("10.1.1.1", 47001))                 # foreign host
    assert not b.receive(good[:-1] + bytes([good[-1] ^ 1]), DRIVER)  # bad CRC
    assert not b.receive(good + b"x", DRIVER)
    assert not b.receive(pr.encode_sample(pr.decode_sample(b._sample_datagram())), DRIVER)  # wrong type
    future = pr.encode_command(pr.CommandPacket(k + 1, 99, pr.C_ENABLE, (0, 0, 0)))
    assert not b.receive(future, DRIVER)
    assert b.receive(good, DRIVER)
    assert not b.receive(good, DRIVER)                              # duplicate
    older = pr.encode_command(pr.CommandPacket(k - 1, 1000, pr.C_ENABLE, (0, 0, 0)))
    assert not b.receive(older, DRIVER)                             # out of order
    newer_same_seq = d.command_datagram(k, 3.5, [0, 0], True, 0.0)  # re-sent answer: newer tx_count
    assert b.receive(newer_same_seq, DRIVER)
    assert b.counters.commands_rejected == 8
    s = loop._deliver(b.tick())
    assert s.board_flags & pr.S_CMD_REJECTED and s.coil_voltage == pytest.approx(3.5, abs=1e-3)
    assert not loop.period().board_flags & pr.S_CMD_REJECTED


def test_board_command_parser_fuzz():
    rng = random.Random(11)
    loop = Loop()
    loop.run(3)
    b = loop.board
    good = [loop.driver.command_datagram(loop.samples[-1].seq, rng.uniform(-5, 5), [0, 0], True, 0.0)
            for _ in range(20)]
    accepted = 0
    for n in range(20_000):
        r = rng.random()
        data = (fuzz.mutate(rng, rng.choice(good)) if r < 0.6 else
                bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 160))) if r < 0.8 else
                pr.encode_command(fuzz.random_command(rng)))
        accepted += b.receive(data, DRIVER if rng.random() < 0.95 else ("127.0.0.1", 1))
        if n % 500 == 0:
            b.tick()
    c = b.counters
    assert c.commands_accepted + c.commands_rejected == 3 + 20_000
    assert c.commands_accepted == 3 + accepted
    assert c.commands_rejected > 19_000 and b.state in (RUN, TRIPPED, WAITING)
    # still works afterwards
    loop._deliver(b.tick())
    loop.driver.request_reenable()
    for _ in range(3):
        s = loop.period(coil=2.0)
    assert s.enabled and s.coil_voltage == pytest.approx(2.0, abs=1e-3)


# --- over UDP ------------------------------------------------------------------

def udp_pair(mode, driver=None, **over):
    drv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    drv.bind(("127.0.0.1", 0))
    drv.settimeout(2.0)
    cfg = replace(BoardConfig(), port=0, driver_port=drv.getsockname()[1], mode=mode, **over)
    emu = BoardEmulator(cfg, backend=FakeRig())
    core = DriverCore(build_config({"board_port": emu.endpoint[1], "bind_port": drv.getsockname()[1],
                                    **(driver or {})}),
                      start_time=time.monotonic())
    return drv, emu, core


def test_lockstep_over_udp_is_deterministic():
    runs = []
    for _ in range(2):
        drv, emu, core = udp_pair(LOCKSTEP)
        emu.start_thread(duration=0.2)
        try:
            seqs, coils = [], []
            while len(seqs) < 201:
                data, src = drv.recvfrom(pr.RECV_BUFFER_SIZE)
                s = core.on_datagram(data, src, time.monotonic())
                assert s is not None
                seqs.append(s.seq)
                coils.append(s.coil_voltage)
                dg = core.command_datagram(s.seq, 2.0 + 0.001 * s.seq, [0.0, 0.0], True, time.monotonic())
                drv.sendto(dg, emu.endpoint)
        finally:
            emu.stop()
            drv.close()
        assert seqs == list(range(201))
        assert core.link.counters.gaps == 0 and core.link.counters.late == 0
        assert emu.core.counters.late_ticks == 0                    # every answer was in time
        runs.append(coils)
    assert runs[0] == runs[1]
    assert runs[0][10] == pytest.approx(2.009, abs=1e-3)             # answer to seq 9


def test_realtime_over_udp_samples_on_its_clock_and_trips_on_silence():
    """Counts on the board's own clock, no wall-clock bound: 300 samples answered in turn
    come with increasing seqs, and every seq missing between them is a tick the board
    skipped (it ran late: stepped, not sent), none lost on the way; then silent, the board trips no earlier than its command
    time-out in sample periods, and reports it (a time-out of 0.5 s: a stall of this
    process while it answers does not trip the board; the driver's timing supervision, which
    would drop samples this process reads late, relaxed as for the lockstep emulator)."""
    drv, emu, core = udp_pair("realtime", driver={"link_timeout": 10.0, "stale_age": 10.0,
                                                  "late_tolerance": 1.0}, command_timeout=0.5)
    emu.start_thread()
    try:
        got = []
        while len(got) < 300:                                       # answering every sample
            data, src = drv.recvfrom(pr.RECV_BUFFER_SIZE)
            s = core.on_datagram(data, src, time.monotonic())
            if s is not None:
                got.append(s)
                drv.sendto(core.command_datagram(s.seq, 3.0, [0.0, 0.0], True, time.monotonic()),
                           emu.endpoint)
        seqs = [g.seq for g in got]
        assert all(b > a for a, b in zip(seqs, seqs[1:]))
        assert seqs[-1] - seqs[0] + 1 - 300 <= emu.skipped_ticks
        assert got[-1].enabled and not got[-1].flags & FLAG_LINK_LOSS
        # now silent: the board trips and reports it
        drv.settimeout(10.0)
        tripped = None
        while tripped is None:
            data, src = drv.recvfrom(pr.RECV_BUFFER_SIZE)
            s = core.on_datagram(data, src, time.monotonic())
            if s is not None and s.flags & FLAG_LINK_LOSS:
                tripped = s
        periods = round(emu.cfg.command_timeout / emu.cfg.period)
        assert tripped.seq - got[-1].seq >= periods, (tripped.seq, got[-1].seq)
        assert not tripped.enabled and emu.core.state == TRIPPED
    finally:
        emu.stop()
        drv.close()


def test_a_late_board_keeps_its_clock_stepping_the_ticks_it_passed_without_sending_them():
    late, punctual = Loop(), Loop()
    for loop in (late, punctual):
        loop.run(5, coil=4.0)
    # punctual: three ticks, each sample answered on time but the last two (nothing came)
    for _ in range(2):
        punctual.board.tick()
    # late: the same three periods in one tick that skips the first two
    dg = late.board.tick(skip=2)
    assert dg == punctual.board.tick()                  # the same sample k+3, same flags
    assert late.board.seq == punctual.board.seq == 8 and late.board.counters.ticks == 8
    assert late.rig.steps == punctual.rig.steps and late.rig.t == pytest.approx(8 * DT)
    s = late.driver.on_datagram(dg, BOARD, now=late.board.time)
    assert s.seq == 8 and s.flags & FLAG_LATE_COMMAND   # the held command, reported late
    with pytest.raises(ValueError, match="skip"):
        late.board.tick(skip=-1)


def test_skipped_ticks_count_for_the_command_watchdog():
    loop = Loop()
    loop.run(3, coil=4.0)
    loop.board.tick(skip=60)                            # 61 periods without a command (> 50 ms)
    assert loop.board.state == TRIPPED and loop.board.counters.trips == 1
