"""maglev_sim sensors: aliasing of the PWM interference and the G5 filter (6.8), encoders (2.1),
noise (R_k), thermal drift, A/D, faults, determinism."""

import math

import numpy as np
import pytest
import scipy.signal

from maglev_model import hall
from maglev_model.params import default_params
from maglev_sim.options import SimOptions
from maglev_sim.reference import Command
from maglev_sim.rig import FLAG_SATURATED_ADC, Rig
from maglev_sim.sensors import G5_DEN, G5_NUM, g5_discretise, g5_state_space

DT = 1.0e-3


@pytest.fixture(scope="module")
def params():
    return default_params()


def hall_record(rig, n, cmd):
    out = []
    for _ in range(n):
        rig.step(cmd, DT)
        smp = rig.sample()
        out.append(np.r_[smp.current, smp.hall])
    return np.array(out)


def alias_amplitude(signal, fs, f):
    """Amplitude of the tone at ``f`` (Hz) of a record an integer number of periods long."""
    spectrum = np.fft.rfft(signal - signal.mean())
    freqs = np.fft.rfftfreq(len(signal), 1 / fs)
    peak = int(np.argmax(np.abs(spectrum)))
    return freqs[peak], 2 * np.abs(spectrum[np.argmin(np.abs(freqs - f))]) / len(signal)


@pytest.mark.parametrize("f_pwm", [12.2e3, 7.31e3])
def test_pwm_interference_aliases_and_g5_attenuates_it(params, f_pwm):
    """A carrier above Nyquist appears at |f - round(f/fs) fs| in the samples while the
    slider moves; with the anti-alias filter on it drops by |G5(j 2 pi f)| of (6.8)."""
    fs = 1.0 / DT
    f_alias = abs(f_pwm - round(f_pwm / fs) * fs)
    assert 0 < f_alias < fs / 2
    base = dict(noise_variance_hall=0.0, noise_variance_current=0.0, pwm_frequency=f_pwm,
                pwm_amplitude_hall=0.2, pwm_amplitude_current=0.1, hall_drift=(0.0,) * 4)
    amplitude = {}
    for filt in (False, True):
        rig = Rig(params, SimOptions(anti_alias_filter=filt, **base), seed=2)
        moving = Command(0.0, (0.05, 0.0), True)            # ball on the support, y slider moving
        hall_record(rig, 100, moving)                        # past the acceleration
        rec = hall_record(rig, 1000, moving)
        amplitude[filt] = []
        for ch in range(5):
            f_peak, a = alias_amplitude(rec[:, ch], fs, f_alias)
            assert f_peak == pytest.approx(f_alias, abs=1.0)
            amplitude[filt].append(a)
        # standing slider: no interference
        still = hall_record(rig, 300, Command(0.0, (0.0, 0.0), True))[200:]
        assert np.ptp(still[:, 1]) < 1e-3
    assert amplitude[False][1] == pytest.approx(0.2, rel=0.01)
    assert amplitude[False][0] == pytest.approx(0.1, rel=0.01)
    _, g = scipy.signal.freqs(G5_NUM, G5_DEN, worN=[2 * np.pi * f_pwm])
    ratio = np.array(amplitude[True]) / np.array(amplitude[False])
    np.testing.assert_allclose(ratio, abs(g[0]), rtol=0.03)
    assert abs(g[0]) < 0.25


def test_g5_discretisation_is_exact_for_linear_inputs():
    h = 1.0e-4
    phi, ga, gb, c, x_unit = g5_discretise(h)
    A, B, C = g5_state_space()
    assert c @ x_unit == pytest.approx(1.0)              # DC gain of (6.8)
    t = np.arange(400) * h
    u = np.sin(2 * np.pi * 230 * t) + 0.2 * np.sin(2 * np.pi * 3100 * t)
    x, y = np.zeros(4), [0.0]
    for n in range(len(t) - 1):
        x = phi @ x + ga * u[n] + gb * u[n + 1]
        y.append(c @ x)
    _, y_ref, _ = scipy.signal.lsim((A, B[:, None], C[None, :], 0.0), u, t, interp=True)
    np.testing.assert_allclose(y, y_ref, atol=1e-12)
    _, g = scipy.signal.freqs(G5_NUM, G5_DEN, worN=[2 * np.pi * 5e3])
    assert abs(g[0]) == pytest.approx(1 / math.sqrt(2), rel=0.01)   # f_c = 5 kHz


def test_filter_delays_the_signal_but_keeps_dc(params):
    on = Rig(params, SimOptions(anti_alias_filter=True, noise_variance_hall=0.0,
                                noise_variance_current=0.0, hall_drift=(0.0,) * 4))
    off = Rig(params, SimOptions(anti_alias_filter=False, noise_variance_hall=0.0,
                                 noise_variance_current=0.0, hall_drift=(0.0,) * 4))
    np.testing.assert_allclose(on.sample().hall, off.sample().hall)   # starts settled
    cmd = Command(4.0, (0.0, 0.0), True)
    r_on, r_off = hall_record(on, 200, cmd), hall_record(off, 200, cmd)
    # a signal slow against 5 kHz lags by G5's group delay at DC, 2.6131 / (2 pi 5 kHz) = 83.2 us
    # (4th-order Butterworth): the least-squares lag of the current's rise (A/D-quantised)
    i_on, i_off = r_on[:, 0], r_off[:, 0]
    rate = np.gradient(i_off, DT)[1:60]
    lag = float(np.dot(rate, (i_off - i_on)[1:60]) / np.dot(rate, rate))
    assert lag == pytest.approx(2.6131 / (2 * math.pi * 5e3), rel=0.05)
    np.testing.assert_allclose(i_on[-1], i_off[-1], atol=2e-4)


def test_encoder_quantum_and_velocity_from_count_differences(params):
    rig = Rig(params, SimOptions())
    q = 6.0e-3 / 2048
    quantum = q / DT                                   # (2.1): 2.93e-3 m/s per count
    v = 0.02
    rec = []
    for _ in range(600):
        rig.step(Command(0.0, (v, -v / 3), True), DT)
        smp = rig.sample()
        rec.append(np.r_[smp.slider_position, smp.slider_velocity, rig.state[7], rig.state[9]])
    rec = np.array(rec)
    counts_v = rec[:, 2:4] / quantum
    np.testing.assert_allclose(counts_v, np.round(counts_v), atol=1e-9)
    assert set(np.round(counts_v[300:, 0]).astype(int)) == {6, 7}  # 0.02 m/s = 6.83 counts/ms
    np.testing.assert_allclose(rec[:, 0:2] / q, np.round(rec[:, 0:2] / q), atol=1e-9)
    np.testing.assert_allclose(rec[:, 0], np.floor(rec[:, 4] / q) * q)
    assert np.all(np.abs(rec[:, 0] - rec[:, 4]) < q)
    assert rec[300:, 2].mean() == pytest.approx(v, abs=quantum / 250)


def test_white_noise_has_the_configured_variance(params):
    rig = Rig(params, SimOptions(), seed=11)
    rec = hall_record(rig, 6000, Command(0.0, (0.0, 0.0), False))   # coil off: i = 0 exactly
    var = rec.var(axis=0)
    np.testing.assert_allclose(var, 5e-6, rtol=0.08)
    assert abs(rec[:, 0].mean()) < 1e-4
    corr = np.corrcoef(rec[:-1, 1], rec[1:, 1])[0, 1]
    assert abs(corr) < 0.05                                         # white


def test_samples_are_deterministic_per_seed(params):
    def run(seed):
        rig = Rig(params, SimOptions(pwm_frequency_jitter=50.0), seed=seed)
        return hall_record(rig, 300, Command(4.0, (0.03, 0.01), True))
    a, b, c = run(4), run(4), run(5)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-4
    rig = Rig(params, SimOptions(), seed=4)
    first = hall_record(rig, 50, Command(4.0, (0.0, 0.0), True))
    rig.reset()
    np.testing.assert_array_equal(hall_record(rig, 50, Command(4.0, (0.0, 0.0), True)), first)


def test_hall_models_on_the_support(params):
    """Ball on the support at zero current: (3.16) gives b (p/(X1 + support_x) + s)."""
    quiet = dict(noise_variance_hall=0.0, noise_variance_current=0.0, hall_drift=(0.0,) * 4,
                 adc_bits=24)
    rig = Rig(params, SimOptions(**quiet))
    expected = hall.hall_nonlinear(1.5e-3, 0.0, 0.0, 0.0, params)
    np.testing.assert_allclose(rig.sample().hall, expected, atol=1e-6)
    rig = Rig(params, SimOptions(hall_model="per_sensor", **quiet))
    expected = hall.hall_per_sensor(1.5e-3, 0.0, 0.0, -params.plant.I_eq, params, "table_6_3")
    np.testing.assert_allclose(rig.sample().hall, expected, atol=1e-6)


def test_adc_resolution(params):
    rig = Rig(params, SimOptions(noise_variance_hall=0.0, noise_variance_current=0.0))
    lsb = 20.0 / 2 ** 16
    h = rig.sample().hall
    np.testing.assert_allclose(h / lsb, np.round(h / lsb), atol=1e-9)


def test_thermal_drift_first_order(params):
    opts = SimOptions(thermal_drive="time", hall_drift_tau=2.0, resistance_drift_tau=3.0,
                      hall_drift=(-4e-3, -3e-3, -5e-3, -4e-3), resistance_drift=0.3,
                      noise_variance_hall=0.0, noise_variance_current=0.0, adc_bits=24)
    rig = Rig(params, opts)
    h0 = rig.sample().hall.copy()
    for _ in range(4000):
        rig.step(Command(0.0, (0.0, 0.0), False), DT)
    tr = rig.truth()
    np.testing.assert_allclose(tr.hall_drift, np.array(opts.hall_drift) * -math.expm1(-4.0 / 2.0),
                               rtol=1e-9)
    assert tr.resistance == pytest.approx(params.plant.R + 0.3 * -math.expm1(-4.0 / 3.0), rel=1e-9)
    np.testing.assert_allclose(rig.sample().hall - h0, tr.hall_drift, atol=2e-6)
    # power-driven: no coil loss, no heating
    rig = Rig(params, SimOptions(thermal_drive="power"))
    for _ in range(2000):
        rig.step(Command(0.0, (0.0, 0.0), False), DT)
    assert rig.thermal_state == (0.0, 0.0) and rig.truth().resistance == params.plant.R


def test_coil_resistance_drift_lowers_the_current_at_constant_voltage(params):
    """Fig. 6.1: constant voltage, rising resistance, falling current."""
    opts = SimOptions(thermal_drive="time", resistance_drift_tau=0.5, resistance_drift=0.3)
    rig = Rig(params, opts)
    for _ in range(3000):
        rig.step(Command(4.0, (0.0, 0.0), True), DT)
    R = rig.truth().resistance
    assert R == pytest.approx(params.plant.R + 0.3 * -math.expm1(-6.0), rel=1e-6)
    assert rig.state[6] == pytest.approx(4.0 / R, rel=1e-3)


def test_sensor_faults(params):
    rig = Rig(params, SimOptions(), seed=1)
    cmd = Command(4.0, (0.0, 0.0), True)
    hall_record(rig, 400, cmd)                          # current settled (L/R = 29 ms)
    held = rig.sample().hall[0]
    rig.set_sensor_fault("h1", "stuck")
    rig.set_sensor_fault("h2", "saturated")
    rig.set_sensor_fault("h3", "open")
    rig.set_sensor_fault("current", "open")
    rec = hall_record(rig, 200, cmd)
    assert np.all(rec[:, 1] == held)
    assert np.all(rec[:, 2] == pytest.approx(10.0 * (2 ** 15 - 1) / 2 ** 15))
    assert abs(rec[:, 3].mean()) < 1e-3 and abs(rec[:, 0].mean()) < 1e-3
    assert rec[:, 4].mean() == pytest.approx(hall.hall_nonlinear(1.5e-3, 0, 0, 4.0 / params.plant.R,
                                                                params)[3], abs=2e-3)
    assert rig.sample().flags & FLAG_SATURATED_ADC
    assert "sensor h1: stuck" in rig.truth().faults
    rig.set_sensor_fault("h2", "none")
    rig.step(cmd, DT)
    assert not rig.sample().flags & FLAG_SATURATED_ADC
    with pytest.raises(ValueError, match="channel"):
        rig.set_sensor_fault("h5", "open")
    with pytest.raises(ValueError, match="mode"):
        rig.set_sensor_fault("h1", "broken")


def test_options_change_at_run_time_keeps_state_and_time(params):
    rig = Rig(params, SimOptions(), seed=3)
    for _ in range(600):                            # current settled (L/R = 29 ms)
        rig.step(Command(4.0, (0.0, 0.0), True), DT)
    state, t, seq = rig.state.copy(), rig.t, rig.seq
    rig.configure(rig.options.replace(noise_variance_hall=0.0, noise_variance_current=0.0,
                                      anti_alias_filter=True, adc_bits=24))
    assert rig.t == t and rig.seq == seq
    np.testing.assert_array_equal(rig.state, state)
    rec = hall_record(rig, 50, Command(4.0, (0.0, 0.0), True))
    assert np.ptp(rec[-10:, 1]) < 1e-5              # noise off from now on
    assert rig.current_limited is False
