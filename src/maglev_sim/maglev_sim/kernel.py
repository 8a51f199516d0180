"""Inner loops of the simulator: one control period of RK4 substeps, and the A/D sample.

The functions here are written once, in the subset of Python that numba
compiles, and exist in two bindings (:func:`kernels`):

- ``"numba"``: every function compiled with ``numba.njit(cache=True)``; the
  plant derivative :func:`plant_derivative` and the Hall voltages
  :func:`hall_voltages` are line-by-line mirrors of
  :func:`maglev_model.dynamics.derivative_from_constants` and
  :func:`maglev_model.hall.hall_nonlinear` / ``hall_per_sensor`` (tested equal
  to 1e-12 relative on random states);
- ``"python"``: the *same* code objects run by the interpreter with
  ``plant_derivative`` and ``hall_voltages`` bound to adapters that call
  maglev_model's numpy functions, so the model equations used by the check
  path are the model's own (slow; for testing the compiled path).

One dispatch per control period: :func:`period` takes the packed buffers of
:class:`Buffers` (one float64 and one int64 array holding everything below as
named slices) and runs :func:`advance` (RK4 substeps, events, anti-alias
filter), the thermal drift and :func:`sense` (A/D sample).

Array layouts (all float64 unless noted; indices are module constants):

``s`` (11)
    simulator state ``[x, x_dot, y, y_dot, z, z_dot, i, ys, ys_dot, zs, zs_dot]``
    (m, m/s, A), x positive downward.
``c`` (21)
    plant constants in the order of :class:`maglev_model.dynamics.DynamicsConstants`
    (``c[C_R]`` is the *present* coil resistance, drift included), then the
    reciprocals ``1/m, k/m, 1/T, 1/(2W), 1/I_eq`` (:func:`constant_array`).
``lim`` (12)
    rig limits and contact geometry, ``L_*`` indices.
``mode`` (int64, 8)
    contact state and event counters, ``M_*`` indices.
``fs`` (n, 5)
    scheduled forces ``[start, end, fx, fy, fz]`` (s, s, N, N, N).
``hc`` (37)
    Hall constants, ``H_*`` offsets.
"""

from __future__ import annotations

import math
import types

import numpy as np

try:  # numba is pinned in the workspace venv; the module still imports without it
    import numba as _numba
except ImportError:  # pragma: no cover - exercised only where numba is missing
    _numba = None

__all__ = [
    "HAVE_NUMBA",
    "kernels",
    "C_R",
    "L_SUPPORT_X", "L_POLE_X", "L_I_LIMIT", "L_A_MAX", "L_YS_MIN", "L_YS_MAX",
    "L_ZS_MIN", "L_ZS_MAX", "L_RESTITUTION", "L_CURRENT_MODE", "L_REST_SPEED", "N_LIM",
    "M_ON_SUPPORT", "M_POLE", "M_POLE_EVENTS", "M_TRAVEL_Y", "M_TRAVEL_Z", "M_CURRENT_LIMITED",
    "M_LANDINGS", "N_MODE",
    "H_NL", "H_PS", "H_IEQ", "H_XMIN", "N_HC",
    "FAULT_CODES", "FLAG_SATURATED_ADC", "FLAG_POLE_CONTACT", "FLAG_ON_SUPPORT",
    "Buffers", "F_SLICES", "I_SLICES",
]

HAVE_NUMBA = _numba is not None

# plant constants (DynamicsConstants order)
C_M, C_G, C_R, C_K, C_X, C_Q, C_L0, C_KY, C_CY, C_KZ, C_CZ, C_T, C_IEQ, C_SAT, C_W, C_COUP = range(16)
# derived reciprocals (filled by :func:`constant_array`)
C_INV_M, C_K_M, C_INV_T, C_INV_2W, C_INV_IEQ = range(16, 21)
N_C = 21

# rig limits
(L_SUPPORT_X, L_POLE_X, L_I_LIMIT, L_A_MAX, L_YS_MIN, L_YS_MAX, L_ZS_MIN, L_ZS_MAX,
 L_RESTITUTION, L_CURRENT_MODE, L_REST_SPEED, L_SPARE) = range(12)
N_LIM = 12

# contact state and counters
(M_ON_SUPPORT, M_POLE, M_POLE_EVENTS, M_TRAVEL_Y, M_TRAVEL_Z, M_CURRENT_LIMITED,
 M_LANDINGS, M_SPARE) = range(8)
N_MODE = 8

# Hall constants: (3.16) block [a, b, p, q, r, s, X1, sy1..4, sz1..4]; (6.1) block
# [H1..4, k_x1..4, k_y1..4, k_z1..4, k_i1..4]; then I_eq.
H_NL = 0
H_PS = 15
H_IEQ = 35
H_XMIN = 36
N_HC = 37

#: sensor fault codes used in the kernel (index = position in options.FAULT_MODES)
FAULT_CODES = {"none": 0, "stuck": 1, "saturated": 2, "open": 3}
#: RawSample.FLAG_SATURATED_ADC, FLAG_POLE_CONTACT, FLAG_ON_SUPPORT
FLAG_SATURATED_ADC = 1
FLAG_POLE_CONTACT = 2
FLAG_ON_SUPPORT = 4

_TWO_PI = 2.0 * math.pi

# -----------------------------------------------------------------------------
# packed buffers: one float64 and one int64 array hold everything the period
# kernel reads and writes, so that one call costs one dispatch (numba unboxes
# each argument; with ~40 separate arrays the dispatch alone took ~10 us).

_F_FIELDS = (
    # meas, enc, u contiguous: one copy makes a Sample
    ("meas", 5), ("enc", 4), ("u", 3),
    ("state", 11), ("c", N_C), ("lim", 12), ("hc", N_HC), ("drift", 4),
    ("drift_size", 4), ("phi", 16), ("ga", 4), ("gb", 4), ("cf", 4), ("fx", 20), ("fu", 5),
    ("ana", 5), ("stats", 4), ("sigma", 5), ("pwm_amp", 5), ("pwm_theta", 10), ("adc_gain", 5),
    ("stuck", 5), ("work", 88), ("scalars", 24),
)
_I_FIELDS = (("mode", 8), ("counts", 2), ("faults", 5), ("iscalars", 8))


def _offsets(spec):
    out, n = {}, 0
    for name, size in spec:
        out[name] = (n, n + size)
        n += size
    return out, n


F_SLICES, F_SIZE = _offsets(_F_FIELDS)
I_SLICES, I_SIZE = _offsets(_I_FIELDS)
# the same as module constants (numba freezes global tuples; it cannot read dicts)
F_MEAS, F_ENC, F_U, F_STATE, F_C, F_LIM, F_HC, F_DRIFT, F_DRIFT_SIZE, F_PHI, F_GA, F_GB, F_CF, \
    F_FX, F_FU, F_ANA, F_STATS, F_SIGMA, F_PWM_AMP, F_PWM_THETA, F_ADC_GAIN, F_STUCK, F_WORK, \
    F_SCALARS = (F_SLICES[name] for name, _ in _F_FIELDS)
I_MODE, I_COUNTS, I_FAULTS, I_ISCALARS = (I_SLICES[name] for name, _ in _I_FIELDS)

# float scalars (fb[scalars])
(S_T0, S_H, S_DT, S_PWM_GAIN, S_PWM_SHIFT, S_PWM_PHASE, S_PWM_FREQ, S_PWM_JITTER, S_V_FULL,
 S_ADC_LSB, S_ADC_MAX, S_ENC_Q, S_THETA_H, S_THETA_R, S_TAU_H, S_TAU_R, S_R0, S_R_DRIFT,
 S_IEQ2, S_THERMAL_POWER) = range(20)
# int scalars (ib[iscalars])
I_NSUB, I_HALL_KIND, I_FILTER_ON, I_FLAGS = range(4)

_FS0 = F_SCALARS[0]
_IS0 = I_ISCALARS[0]


class Buffers:
    """The packed float/int buffers of one rig and named views into them.

    Every attribute named in ``F_SLICES``/``I_SLICES`` is a numpy view
    (``phi`` (4, 4), ``fx`` (5, 4), ``pwm_theta`` (5, 2), ``work`` (8, 11) reshaped);
    ``fb``/``ib`` are what the kernel gets.
    """

    _SHAPES = {"phi": (4, 4), "fx": (5, 4), "pwm_theta": (5, 2), "work": (8, 11)}

    def __init__(self):
        self.fb = np.zeros(F_SIZE)
        self.ib = np.zeros(I_SIZE, dtype=np.int64)
        for name, (a, b) in F_SLICES.items():
            view = self.fb[a:b]
            setattr(self, name, view.reshape(self._SHAPES[name]) if name in self._SHAPES else view)
        for name, (a, b) in I_SLICES.items():
            setattr(self, name, self.ib[a:b])


# -----------------------------------------------------------------------------
# model mirrors (compiled binding); the python binding replaces these two

def constant_array(constants) -> np.ndarray:
    """``c`` from the 16 values of a ``DynamicsConstants`` (plus the derived reciprocals)."""
    c = np.zeros(N_C)
    c[:16] = [float(v) for v in constants]
    c[C_INV_M] = 1.0 / c[C_M]
    c[C_K_M] = c[C_K] / c[C_M]
    c[C_INV_T] = 1.0 / c[C_T]
    c[C_INV_2W] = 1.0 / (2.0 * c[C_W]) if c[C_W] > 0.0 else 0.0
    c[C_INV_IEQ] = 1.0 / c[C_IEQ]
    return c




def plant_derivative(s, e, uy, uz, fx, fy, fz, c, out):
    """Mirror of ``maglev_model.dynamics.derivative_from_constants`` (2.14)-(2.23).

    Writes ds/dt of the 11-state ``s`` into ``out``. ``e`` coil voltage (V),
    ``uy, uz`` slider velocity commands (m/s), ``fx, fy, fz`` external force (N).
    Same equations, with the divisions by m, T, 2W and the gap done as
    multiplications by reciprocals (``c[C_INV_*]``, ``inv_gap``): equal to the
    model to a few ulp (tested to 1e-12 relative).
    """
    x = s[0]
    xd = s[1]
    y = s[2]
    yd = s[3]
    z = s[4]
    zd = s[5]
    i = s[6]
    ysd = s[8]
    zsd = s[10]
    inv_m = c[C_INV_M]
    X = c[C_X]
    gap = X + x  # (2.21)
    inv_gap = 1.0 / gap
    # horizontal restoring forces and coupling pull (maglev_model.dynamics._horizontal)
    q = c[C_KY] * y * y + c[C_KZ] * z * z
    if c[C_SAT] > 0.5:
        shape = math.exp(-q * c[C_INV_2W])
        potential = c[C_W] * (1.0 - shape)
    else:
        shape = 1.0
        potential = 0.5 * q
    if c[C_COUP] > 0.5:
        ratio = i * c[C_INV_IEQ]
        ratio = ratio * ratio
        scale = ratio * X * inv_gap
        f_couple = potential * ratio * X * (inv_gap * inv_gap)
    else:
        scale = 1.0
        f_couple = 0.0
    f_y = -c[C_KY] * y * shape * scale
    f_z = -c[C_KZ] * z * shape * scale
    i_gap = i * inv_gap
    xdd = c[C_G] - c[C_K_M] * (i_gap * i_gap) + (f_couple + fx) * inv_m  # (2.21)
    inductance = c[C_Q] * inv_gap + c[C_L0]  # (2.19)
    i_dot = (e - c[C_R] * i + c[C_Q] * i * xd * (inv_gap * inv_gap)) / inductance  # (2.22)
    ysdd = (uy - ysd) * c[C_INV_T]  # (2.23)
    zsdd = (uz - zsd) * c[C_INV_T]
    ydd = (-c[C_CY] * yd + f_y + fy) * inv_m - ysdd  # (2.15)
    zdd = (-c[C_CZ] * zd + f_z + fz) * inv_m - zsdd  # (2.16)
    out[0] = xd
    out[1] = xdd
    out[2] = yd
    out[3] = ydd
    out[4] = zd
    out[5] = zdd
    out[6] = i_dot
    out[7] = ysd
    out[8] = ysdd
    out[9] = zsd
    out[10] = zsdd


def hall_voltages(kind, hc, x, y, z, i, out):
    """Hall voltages h1..h4 (V) into ``out[0:4]``.

    ``kind`` 0: non-linear model (3.16), ``h_n = (a i + b)(p/(X1 + x) + sy_n q y
    + sz_n r z + s)``; 1: per-sensor linear model (6.1), ``h_n = H_1n + k_1n x +
    k_2n y + k_3n z + k_4n (i - I_eq)``.
    """
    if kind == 0:
        a = hc[H_NL + 0]
        b = hc[H_NL + 1]
        p = hc[H_NL + 2]
        q = hc[H_NL + 3]
        r = hc[H_NL + 4]
        so = hc[H_NL + 5]
        X1 = hc[H_NL + 6]
        gain = a * i + b
        gap_term = p / (X1 + x)
        for n in range(4):
            out[n] = gain * (gap_term + hc[H_NL + 7 + n] * q * y + hc[H_NL + 11 + n] * r * z + so)
    else:
        di = i - hc[H_IEQ]
        for n in range(4):
            out[n] = (hc[H_PS + n] + hc[H_PS + 4 + n] * x + hc[H_PS + 8 + n] * y
                      + hc[H_PS + 12 + n] * z + hc[H_PS + 16 + n] * di)


# -----------------------------------------------------------------------------
# rig: forces, constraints, events


def scheduled_force(fs, nf, t, out):
    """Sum of the scheduled forces active at ``t`` (``start <= t < end``) into ``out[0:3]`` (N)."""
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    for n in range(nf):
        if fs[n, 0] <= t < fs[n, 1]:
            out[0] += fs[n, 2]
            out[1] += fs[n, 3]
            out[2] += fs[n, 4]


def rig_derivative(s, u, f, c, lim, mode, out):
    """Plant derivative with the rig's actuator limits and contacts applied.

    - current limit: the amplifier cannot push ``|i|`` past ``lim[L_I_LIMIT]``;
      in current mode ``di/dt = 0`` (ideal current source);
    - slider: acceleration clipped to ``lim[L_A_MAX]``, none into a hard stop;
      the ball's relative acceleration sees the clipped slider acceleration;
    - ball on the support or stuck to the pole face: it moves with the magnet
      frame (held by friction): ``x_dot = y_dot = z_dot = 0`` and no acceleration.
    """
    plant_derivative(s, u[0], u[1], u[2], f[0], f[1], f[2], c, out)
    if lim[L_CURRENT_MODE] > 0.5:
        out[6] = 0.0
    elif s[6] >= lim[L_I_LIMIT] and out[6] > 0.0:
        out[6] = 0.0
    elif s[6] <= -lim[L_I_LIMIT] and out[6] < 0.0:
        out[6] = 0.0
    amax = lim[L_A_MAX]
    # y slider
    a = out[8]
    an = a
    if an > amax:
        an = amax
    elif an < -amax:
        an = -amax
    if s[7] >= lim[L_YS_MAX] and s[8] >= 0.0 and an > 0.0:
        an = 0.0
    if s[7] <= lim[L_YS_MIN] and s[8] <= 0.0 and an < 0.0:
        an = 0.0
    if an != a:
        out[8] = an
        out[3] += a - an
    # z slider
    a = out[10]
    an = a
    if an > amax:
        an = amax
    elif an < -amax:
        an = -amax
    if s[9] >= lim[L_ZS_MAX] and s[10] >= 0.0 and an > 0.0:
        an = 0.0
    if s[9] <= lim[L_ZS_MIN] and s[10] <= 0.0 and an < 0.0:
        an = 0.0
    if an != a:
        out[10] = an
        out[5] += a - an
    if mode[M_ON_SUPPORT] != 0 or mode[M_POLE] != 0:
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        out[3] = 0.0
        out[4] = 0.0
        out[5] = 0.0


def rig_events(s, u, f, c, lim, mode, scratch):
    """End-of-substep events: clamps, hard stops, landing, lift-off, pole contact.

    - ``|i|`` clamped to the current limit (RK4 overshoot);
    - a slider past its travel is stopped there; the ball (relative to the
      magnet) keeps its absolute velocity, i.e. gains the lost slider speed;
    - landing on the support ``x >= support_x``: inelastic unless a restitution
      is set (rest when the rebound is slower than ``lim[L_REST_SPEED]``);
      lift-off when the net vertical force points up;
    - pole contact ``x <= -X1`` (gap 0): the ball stops and sticks while the
      pull exceeds its weight; every contact is counted (a fault).
    """
    if lim[L_CURRENT_MODE] <= 0.5:
        if s[6] > lim[L_I_LIMIT]:
            s[6] = lim[L_I_LIMIT]
            mode[M_CURRENT_LIMITED] = 1
        elif s[6] < -lim[L_I_LIMIT]:
            s[6] = -lim[L_I_LIMIT]
            mode[M_CURRENT_LIMITED] = 1
        elif s[6] >= lim[L_I_LIMIT] or s[6] <= -lim[L_I_LIMIT]:
            mode[M_CURRENT_LIMITED] = 1
    held = mode[M_ON_SUPPORT] != 0 or mode[M_POLE] != 0
    # hard stops of the sliders
    if s[7] > lim[L_YS_MAX] or s[7] < lim[L_YS_MIN]:
        if s[7] > lim[L_YS_MAX]:
            s[7] = lim[L_YS_MAX]
            dv = s[8] if s[8] > 0.0 else 0.0
        else:
            s[7] = lim[L_YS_MIN]
            dv = s[8] if s[8] < 0.0 else 0.0
        s[8] -= dv
        if not held:
            s[3] += dv
        mode[M_TRAVEL_Y] += 1
    if s[9] > lim[L_ZS_MAX] or s[9] < lim[L_ZS_MIN]:
        if s[9] > lim[L_ZS_MAX]:
            s[9] = lim[L_ZS_MAX]
            dv = s[10] if s[10] > 0.0 else 0.0
        else:
            s[9] = lim[L_ZS_MIN]
            dv = s[10] if s[10] < 0.0 else 0.0
        s[10] -= dv
        if not held:
            s[5] += dv
        mode[M_TRAVEL_Z] += 1
    # contacts
    if mode[M_ON_SUPPORT] != 0:
        plant_derivative(s, u[0], u[1], u[2], f[0], f[1], f[2], c, scratch)
        if scratch[1] < 0.0:
            mode[M_ON_SUPPORT] = 0  # lift-off
    elif mode[M_POLE] != 0:
        plant_derivative(s, u[0], u[1], u[2], f[0], f[1], f[2], c, scratch)
        if scratch[1] > 0.0:
            mode[M_POLE] = 0  # pull below the weight: the ball falls away
    elif s[0] >= lim[L_SUPPORT_X]:
        s[0] = lim[L_SUPPORT_X]
        rebound = -lim[L_RESTITUTION] * s[1]
        if s[1] < 0.0 or -rebound < lim[L_REST_SPEED]:
            s[1] = 0.0
            s[3] = 0.0
            s[5] = 0.0
            mode[M_ON_SUPPORT] = 1
            mode[M_LANDINGS] += 1
        else:
            s[1] = rebound
    elif s[0] <= lim[L_POLE_X]:
        s[0] = lim[L_POLE_X]
        s[1] = 0.0
        s[3] = 0.0
        s[5] = 0.0
        mode[M_POLE] = 1
        mode[M_POLE_EVENTS] += 1


def analog_channels(s, hall_kind, hc, drift, scratch4, out):
    """Analog board inputs ``[i, h1 + d1, ..., h4 + d4]`` (A, V) before the anti-alias filter.

    The Hall model sees the gap clamped to ``X1 + hc[H_XMIN]`` (0.5 mm): (3.16)
    diverges at gap 0 (pole contact), where the real sensor saturates.
    """
    x = s[0]
    if x < hc[H_XMIN]:
        x = hc[H_XMIN]
    hall_voltages(hall_kind, hc, x, s[2], s[4], s[6], scratch4)
    out[0] = s[6]
    for n in range(4):
        out[1 + n] = scratch4[n] + drift[n]


def advance(s, mode, c, lim, u, fs, nf, t0, h, nsub, hall_kind, hc, drift,
            filter_on, phi, ga, gb, cf, fx, fu, work, ana, stats):
    """Integrate one control period ``[t0, t0 + nsub h)`` with the input ``u`` held.

    Fixed-step classical RK4 with step ``h`` (s); each substep sees the
    scheduled force at its midpoint. After each substep the events of
    :func:`rig_events` are applied and, if ``filter_on``, the five analog
    channels are passed through the discretised anti-alias filter G5 (6.8)
    (exact for inputs linear over a substep: ``x+ = phi x + ga u0 + gb u1``,
    output ``cf . x``; ``fx`` (5, 4) states, ``fu`` (5) last inputs).

    On return ``ana`` (5) holds the analog channels at ``t0 + nsub h`` (after the
    filter if on), ``stats[0]`` the mean of ``i^2`` over the period (A^2) and
    ``stats[1:4]`` the force at the last substep (N), ``mode[M_CURRENT_LIMITED]``
    whether the current limit acted in the period. ``work`` is (8, 11) scratch.
    """
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    f = work[5]
    a5 = work[6]
    sc4 = work[7]
    i2 = 0.0
    mode[M_CURRENT_LIMITED] = 0
    for n in range(nsub):
        tm = t0 + (n + 0.5) * h
        scheduled_force(fs, nf, tm, f)
        rig_derivative(s, u, f, c, lim, mode, k1)
        for j in range(11):
            tmp[j] = s[j] + 0.5 * h * k1[j]
        rig_derivative(tmp, u, f, c, lim, mode, k2)
        for j in range(11):
            tmp[j] = s[j] + 0.5 * h * k2[j]
        rig_derivative(tmp, u, f, c, lim, mode, k3)
        for j in range(11):
            tmp[j] = s[j] + h * k3[j]
        rig_derivative(tmp, u, f, c, lim, mode, k4)
        i_start = s[6]
        for j in range(11):
            s[j] += (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        rig_events(s, u, f, c, lim, mode, k1)
        i2 += 0.5 * (i_start * i_start + s[6] * s[6])
        if filter_on:
            analog_channels(s, hall_kind, hc, drift, sc4, a5)
            for ch in range(5):
                for r in range(4):
                    acc = ga[r] * fu[ch] + gb[r] * a5[ch]
                    for q in range(4):
                        acc += phi[r, q] * fx[ch, q]
                    tmp[r] = acc
                for r in range(4):
                    fx[ch, r] = tmp[r]
                fu[ch] = a5[ch]
    if filter_on:
        for ch in range(5):
            acc = 0.0
            for r in range(4):
                acc += cf[r] * fx[ch, r]
            ana[ch] = acc
    else:
        analog_channels(s, hall_kind, hc, drift, sc4, ana)
    stats[0] = i2 / nsub if nsub > 0 else s[6] * s[6]
    stats[1] = f[0]
    stats[2] = f[1]
    stats[3] = f[2]


def sense(ana, s, noise, sigma, pwm_amp, pwm_gain, pwm_shift, pwm_phase, pwm_theta, v_full,
          faults, stuck, adc_lsb, adc_gain, adc_max_code, enc_q, dt, counts, meas, enc):
    """Form one A/D sample of the five analog channels and the two encoders.

    Per channel: analog value ``ana`` (+ PWM interference of each slider drive,
    amplitude ``pwm_amp[ch] min(1, |v_axis| / v_full)``, through the filter gain
    ``pwm_gain`` and phase ``pwm_shift`` at the carrier frequency, sampled at
    carrier phase ``pwm_phase`` + ``pwm_theta[ch, axis]``) + white noise
    ``sigma[ch] noise[ch]``; then the A/D: ``code = round(gain v / lsb)`` clipped
    to ``+-adc_max_code``; the result in channel units. Faults (``faults[ch]``):
    1 stuck (``stuck[ch]``), 2 saturated (positive full scale), 3 open (the
    input reads 0: only noise). Encoders: ``counts = floor(ys / enc_q)``,
    position ``counts enc_q``, velocity ``(counts - previous) enc_q / dt`` (2.1).

    Writes ``meas`` (5), ``enc`` (4: ys, zs, ys_dot, zs_dot), updates ``counts``
    (int64, 2); returns the RawSample flags (FLAG_SATURATED_ADC).
    """
    flags = 0
    ay = abs(s[8]) / v_full
    if ay > 1.0:
        ay = 1.0
    az = abs(s[10]) / v_full
    if az > 1.0:
        az = 1.0
    for ch in range(5):
        code_f = faults[ch]
        if code_f == 1:
            meas[ch] = stuck[ch]
            continue
        if code_f == 2:
            meas[ch] = adc_max_code * adc_lsb / adc_gain[ch]
            flags |= FLAG_SATURATED_ADC
            continue
        v = 0.0
        if code_f != 3:
            v = ana[ch]
            if pwm_amp[ch] != 0.0 and (ay > 0.0 or az > 0.0):
                v += pwm_amp[ch] * pwm_gain * (
                    ay * math.sin(pwm_phase + pwm_theta[ch, 0] + pwm_shift)
                    + az * math.sin(pwm_phase + pwm_theta[ch, 1] + pwm_shift))
        v += sigma[ch] * noise[ch]
        r = v * adc_gain[ch] / adc_lsb + 0.5
        if not r < adc_max_code:  # also NaN
            code = adc_max_code
            flags |= FLAG_SATURATED_ADC
        elif r < -adc_max_code:
            code = -adc_max_code - 1.0
            flags |= FLAG_SATURATED_ADC
        else:
            code = float(math.floor(r))
        meas[ch] = code * adc_lsb / adc_gain[ch]
    cy = math.floor(s[7] / enc_q)
    cz = math.floor(s[9] / enc_q)
    enc[0] = cy * enc_q
    enc[1] = cz * enc_q
    enc[2] = (cy - counts[0]) * enc_q / dt
    enc[3] = (cz - counts[1]) * enc_q / dt
    counts[0] = np.int64(cy)
    counts[1] = np.int64(cz)
    return flags


def thermal_update(fb, dt, mean_i2):
    """First-order thermal states over one period (exact for a constant drive).

    Drive: ``mean(i^2) / I_eq^2`` (coil loss relative to the levitation loss) or
    1 (heating from t = 0); ``theta += (drive - theta)(1 - exp(-dt/tau))``.
    Updates the Hall drift ``drift = drift_size theta_h`` (V) and the coil
    resistance ``R = R0 + R_drift theta_r`` (ohm).
    """
    o = _FS0
    if fb[o + S_THERMAL_POWER] > 0.5:
        drive = mean_i2 / fb[o + S_IEQ2]
    else:
        drive = 1.0
    fb[o + S_THETA_H] += (drive - fb[o + S_THETA_H]) * -math.expm1(-dt / fb[o + S_TAU_H])
    fb[o + S_THETA_R] += (drive - fb[o + S_THETA_R]) * -math.expm1(-dt / fb[o + S_TAU_R])


def period(fb, ib, fs, nf, noise, t0, h, dt, nsub):
    """One control period: :func:`advance`, thermal drift, carrier phase, then :func:`sense`.

    ``fb``/``ib`` are the packed buffers (:class:`Buffers`), ``fs``/``nf`` the
    force schedule, ``noise`` (6) standard normal deviates (5 channels + the
    PWM frequency jitter), ``t0`` the period's start (s), ``nsub`` substeps of
    ``h`` (s) making ``dt`` (s). With ``nsub == 0`` only the sample is taken (at
    reset). Returns the RawSample flags (A/D saturation, pole contact, on support).
    """
    o = _FS0
    io = _IS0
    fb[o + S_T0] = t0
    fb[o + S_H] = h
    fb[o + S_DT] = dt
    ib[io + I_NSUB] = nsub
    s = fb[F_STATE[0]:F_STATE[1]]
    c = fb[F_C[0]:F_C[1]]
    drift = fb[F_DRIFT[0]:F_DRIFT[1]]
    drift_size = fb[F_DRIFT_SIZE[0]:F_DRIFT_SIZE[1]]
    ana = fb[F_ANA[0]:F_ANA[1]]
    stats = fb[F_STATS[0]:F_STATS[1]]
    mode = ib[I_MODE[0]:I_MODE[1]]
    if nsub > 0:
        lim = fb[F_LIM[0]:F_LIM[1]]
        u = fb[F_U[0]:F_U[1]]
        hc = fb[F_HC[0]:F_HC[1]]
        phi = fb[F_PHI[0]:F_PHI[1]].reshape((4, 4))
        ga = fb[F_GA[0]:F_GA[1]]
        gb = fb[F_GB[0]:F_GB[1]]
        cf = fb[F_CF[0]:F_CF[1]]
        fx = fb[F_FX[0]:F_FX[1]].reshape((5, 4))
        fu = fb[F_FU[0]:F_FU[1]]
        work = fb[F_WORK[0]:F_WORK[1]].reshape((8, 11))
        advance(s, mode, c, lim, u, fs, nf, t0, h, nsub,
                ib[io + I_HALL_KIND], hc, drift, ib[io + I_FILTER_ON] != 0, phi, ga, gb, cf,
                fx, fu, work, ana, stats)
        thermal_update(fb, dt, stats[0])
        for n in range(4):
            drift[n] = drift_size[n] * fb[o + S_THETA_H]
        c[C_R] = fb[o + S_R0] + fb[o + S_R_DRIFT] * fb[o + S_THETA_R]
        f = fb[o + S_PWM_FREQ] + fb[o + S_PWM_JITTER] * noise[5]
        fb[o + S_PWM_PHASE] = (fb[o + S_PWM_PHASE] + _TWO_PI * f * dt) % _TWO_PI
    sigma = fb[F_SIGMA[0]:F_SIGMA[1]]
    pwm_amp = fb[F_PWM_AMP[0]:F_PWM_AMP[1]]
    pwm_theta = fb[F_PWM_THETA[0]:F_PWM_THETA[1]].reshape((5, 2))
    adc_gain = fb[F_ADC_GAIN[0]:F_ADC_GAIN[1]]
    stuck = fb[F_STUCK[0]:F_STUCK[1]]
    meas = fb[F_MEAS[0]:F_MEAS[1]]
    enc = fb[F_ENC[0]:F_ENC[1]]
    faults = ib[I_FAULTS[0]:I_FAULTS[1]]
    counts = ib[I_COUNTS[0]:I_COUNTS[1]]
    flags = sense(ana, s, noise, sigma, pwm_amp, fb[o + S_PWM_GAIN], fb[o + S_PWM_SHIFT],
                  fb[o + S_PWM_PHASE], pwm_theta, fb[o + S_V_FULL], faults, stuck,
                  fb[o + S_ADC_LSB], adc_gain, fb[o + S_ADC_MAX], fb[o + S_ENC_Q], dt, counts,
                  meas, enc)
    if mode[M_POLE] != 0:
        flags |= FLAG_POLE_CONTACT
    if mode[M_ON_SUPPORT] != 0:
        flags |= FLAG_ON_SUPPORT
    ib[io + I_FLAGS] = flags
    return flags


# -----------------------------------------------------------------------------
# bindings

_KERNEL_NAMES = ("plant_derivative", "hall_voltages", "scheduled_force", "rig_derivative",
                 "rig_events", "analog_channels", "advance", "sense", "thermal_update", "period")
_PY_FUNCS = {name: globals()[name] for name in _KERNEL_NAMES}
_COMPILED: types.SimpleNamespace | None = None


def _compile() -> types.SimpleNamespace:
    """njit(cache=True) every kernel function; dependencies first (numba resolves globals)."""
    global _COMPILED
    if _COMPILED is None:
        module = globals()
        for name in _KERNEL_NAMES:
            module[name] = _numba.njit(cache=True, error_model="numpy")(_PY_FUNCS[name])
        _COMPILED = types.SimpleNamespace(**{n: module[n] for n in _KERNEL_NAMES})
    return _COMPILED


def _python_binding(model_derivative, model_hall) -> types.SimpleNamespace:
    """The kernel functions as plain Python, sharing one globals dict in which
    ``plant_derivative``/``hall_voltages`` are the given model adapters."""
    namespace = dict(globals())
    bound = {}
    for name in _KERNEL_NAMES:
        fn = _PY_FUNCS[name]
        bound[name] = types.FunctionType(fn.__code__, namespace, name, fn.__defaults__, fn.__closure__)
    namespace.update(bound)
    namespace["plant_derivative"] = model_derivative
    namespace["hall_voltages"] = model_hall
    bound["plant_derivative"] = model_derivative
    bound["hall_voltages"] = model_hall
    return types.SimpleNamespace(**bound)


def kernels(binding: str, model_derivative=None, model_hall=None) -> types.SimpleNamespace:
    """The kernel functions in one binding.

    Parameters
    ----------
    binding : ``"numba"`` (compiled mirrors; raises ``RuntimeError`` without
        numba) or ``"python"`` (interpreted, model adapters required).
    model_derivative, model_hall : for ``"python"``: callables with the
        signatures of :func:`plant_derivative` and :func:`hall_voltages`.
    """
    if binding == "numba":
        if not HAVE_NUMBA:
            raise RuntimeError("numba is not installed: use SimOptions(use_numba=False)")
        return _compile()
    if binding == "python":
        if model_derivative is None or model_hall is None:
            raise ValueError("the python binding needs the model adapters")
        return _python_binding(model_derivative, model_hall)
    raise ValueError(f"binding = {binding!r}: expected 'numba' or 'python'")
