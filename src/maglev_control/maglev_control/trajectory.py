"""Conveyance trajectory generator, SPEC section 8, source (5.21)-(5.22).

The acceleration of the slider is a triangular pulse of duration ``2 Ty``
(peak ``V_m / Ty`` at ``t = Ty``), a cruise of ``T_a`` and a mirror-image
deceleration pulse.  With ``D = |distance|``:

- ``D > 2 V_m Ty``:  ``T_a = D / V_m - 2 Ty`` and ``V_m`` as requested;
- otherwise:          ``T_a = 0`` and ``V_m = D / (2 Ty)`` (reduced speed).

Representation (exact, closed form at any ``t``)
-----------------------------------------------
The profile is a *raw velocity step signal* filtered by the unit-area
triangle kernel ``h`` of duration ``2 Ty`` (``h(t) = t/Ty^2`` on ``[0, Ty]``,
``(2Ty - t)/Ty^2`` on ``[Ty, 2Ty]``)::

    a(t) = sum_i dV_i h(t - t_i)      v(t) = sum_i dV_i H1(t - t_i)
    p(t) = sum_i dV_i H2(t - t_i)

with ``H1``/``H2`` the first/second integral of ``h`` (piecewise cubic), and
the steps ``(0, +V_m)``, ``(2 Ty + T_a, -V_m)``.  ``h`` is the convolution of
two rectangles of length ``Ty``; each rectangle has a zero of its spectrum at
``w_n = 2 pi / Ty``, so the undamped oscillator ``y'' + w_n^2 y = -ys''`` is left at
rest after every pulse.  This is why a cancel can simply move the negative step
to the cancel time (:meth:`Profile.stopped_at`): the stop is again a
natural-period pulse and the ideal oscillator is again left at rest, whatever
the cancel time.

Period bounds
-------------
``Ty`` must lie in ``[PERIOD_MIN, PERIOD_MAX] = [0.05, 5] s``.  The plant's
period is 0.400 s; 0.05 s keeps each pulse 100 samples long at 1 kHz and 50
slider time constants (T = 1 ms); 5 s would mean k_y ~ 0.1 N/m, far outside
any field the rig can make, and a 20 s pulse pair.  Anything outside is a
typo, not a plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from maglev_model.validation import ParameterError, check_finite, check_positive, format_value

__all__ = [
    "PERIOD_MAX",
    "PERIOD_MIN",
    "PlanarMove",
    "Profile",
    "ProfileParams",
    "check_period",
    "plan_move",
    "plan_profile",
]

#: Accepted natural periods (s) for planning, see module docstring.
PERIOD_MIN = 0.05
PERIOD_MAX = 5.0


def check_period(name: str, value, low: float = PERIOD_MIN, high: float = PERIOD_MAX) -> float:
    """Return the natural period ``value`` (s) or raise ParameterError naming the limit."""
    period = check_finite(name, value, "s")
    if not low <= period <= high:
        raise ParameterError(
            f"{name} = {format_value(period)}: expected a natural period "
            f">= {low!r} and <= {high!r} (s)"
        )
    return period


def _h(t: np.ndarray, ty: float) -> np.ndarray:
    """Unit-area triangle kernel of duration 2 ty (1/s)."""
    out = np.zeros_like(t)
    rise = (t >= 0.0) & (t <= ty)
    fall = (t > ty) & (t <= 2.0 * ty)
    out[rise] = t[rise] / ty**2
    out[fall] = (2.0 * ty - t[fall]) / ty**2
    return out


def _h1(t: np.ndarray, ty: float) -> np.ndarray:
    """Integral of the kernel: 0 before, 1 after 2 ty (dimensionless)."""
    out = np.zeros_like(t)
    rise = (t > 0.0) & (t <= ty)
    fall = (t > ty) & (t < 2.0 * ty)
    out[rise] = t[rise] ** 2 / (2.0 * ty**2)
    out[fall] = 1.0 - (2.0 * ty - t[fall]) ** 2 / (2.0 * ty**2)
    out[t >= 2.0 * ty] = 1.0
    return out


def _h2(t: np.ndarray, ty: float) -> np.ndarray:
    """Second integral of the kernel: t - ty after 2 ty (s)."""
    out = np.zeros_like(t)
    rise = (t > 0.0) & (t <= ty)
    fall = (t > ty) & (t < 2.0 * ty)
    after = t >= 2.0 * ty
    out[rise] = t[rise] ** 3 / (6.0 * ty**2)
    out[fall] = t[fall] - ty + (2.0 * ty - t[fall]) ** 3 / (6.0 * ty**2)
    out[after] = t[after] - ty
    return out


# The same three kernels at one time ``t`` (a float), in plain float arithmetic: the
# controller evaluates the profile once per sample, where building the array forms'
# masks would cost more than the rest of its step (docs/performance.md, "What ships").
def _h_at(t: float, ty: float) -> float:
    if t < 0.0 or t > 2.0 * ty:
        return 0.0
    return (t if t <= ty else 2.0 * ty - t) / ty**2


def _h1_at(t: float, ty: float) -> float:
    if t <= 0.0:
        return 0.0
    if t >= 2.0 * ty:
        return 1.0
    return t**2 / (2.0 * ty**2) if t <= ty else 1.0 - (2.0 * ty - t) ** 2 / (2.0 * ty**2)


def _h2_at(t: float, ty: float) -> float:
    if t <= 0.0:
        return 0.0
    if t >= 2.0 * ty:
        return t - ty
    return t**3 / (6.0 * ty**2) if t <= ty else t - ty + (2.0 * ty - t) ** 3 / (6.0 * ty**2)


#: each array kernel's form at one time
_AT = {_h: _h_at, _h1: _h1_at, _h2: _h2_at}


@dataclass(frozen=True)
class ProfileParams:
    """Planned parameters of a 1-D profile (SI; speeds are magnitudes)."""

    distance: float  #: m, signed
    requested_speed: float  #: m/s, V_m asked for
    max_speed: float  #: m/s, effective V_m (reduced for short moves)
    period: float  #: s, Ty used by the planner
    cruise_time: float  #: s, T_a
    accel_time: float  #: s, 2 Ty (the deceleration lasts the same)
    duration: float  #: s, 4 Ty + T_a (0 for a zero move)
    reduced: bool  #: True when V_m was reduced to D / (2 Ty)

    def as_dict(self) -> dict:
        return {
            "distance": self.distance,
            "requested_speed": self.requested_speed,
            "max_speed": self.max_speed,
            "period": self.period,
            "cruise_time": self.cruise_time,
            "accel_time": self.accel_time,
            "duration": self.duration,
            "reduced": self.reduced,
        }


class Profile:
    """A 1-D slider motion: steps of the raw velocity filtered by the kernel.

    ``steps`` is a tuple of ``(t_i, dV_i)`` (s, m/s, signed).  Evaluation
    methods accept scalars or arrays and return the same shape.
    """

    def __init__(self, params: ProfileParams, steps: tuple[tuple[float, float], ...]):
        self.params = params
        self.steps = tuple((float(t), float(dv)) for t, dv in steps)
        self.period = params.period

    # -- evaluation ------------------------------------------------------
    def _sum(self, kernel, t) -> np.ndarray | float:
        if isinstance(t, (float, int)) and not isinstance(t, bool):   # one sample's time
            at, ty = _AT[kernel], self.period
            return float(sum(dv * at(float(t) - t_i, ty) for t_i, dv in self.steps))
        tt = np.asarray(t, dtype=float)
        flat = np.atleast_1d(tt).astype(float)
        out = np.zeros_like(flat)
        for t_i, dv in self.steps:
            out += dv * kernel(flat - t_i, self.period)
        return out.reshape(tt.shape) if tt.ndim else float(out[0])

    def acceleration(self, t):
        """Reference slider acceleration (m/s^2) at ``t`` (s from the start)."""
        return self._sum(_h, t)

    def velocity(self, t):
        """Reference slider velocity (m/s); this is the servo's reference r."""
        return self._sum(_h1, t)

    def position(self, t):
        """Reference slider displacement from the start (m), closed form."""
        return self._sum(_h2, t)

    @property
    def duration(self) -> float:
        return self.params.duration

    @property
    def end_position(self) -> float:
        """Displacement reached after the last pulse (m)."""
        return float(self.position(self.end_time))

    @property
    def end_time(self) -> float:
        """Time the last pulse ends (s); equals ``duration`` unless stopped early."""
        return max((t_i + 2.0 * self.period for t_i, _ in self.steps), default=0.0)

    def sample(self, dt: float, *, include_end: bool = True) -> dict[str, np.ndarray]:
        """Sample at ``t_k = k dt`` over ``[0, end_time]`` (the end appended).

        Returns ``{"t", "a", "v", "p"}`` arrays.
        """
        dt = check_positive("dt", dt, "s")
        end = self.end_time
        n = int(math.floor(end / dt + 1e-9))
        t = np.arange(n + 1) * dt
        if include_end and (t.size == 0 or end - t[-1] > 1e-12):
            t = np.append(t, end)
        return {
            "t": t,
            "a": self.acceleration(t),
            "v": self.velocity(t),
            "p": self.position(t),
        }

    # -- cancel ----------------------------------------------------------
    def stopped_at(self, t_stop: float) -> "Profile":
        """Profile that begins its deceleration at ``t_stop`` (smooth cancel).

        The raw velocity step signal is cut at ``t_stop``: steps after it are
        dropped and one step brings the raw velocity to zero at ``t_stop``.
        The result is again a sum of natural-period pulses (continuous
        acceleration, no reversal, at rest ``2 Ty`` after ``t_stop``).  If the
        planned deceleration has already begun (``t_stop`` at or after its
        step), the profile is returned unchanged: it is already stopping.
        """
        t_stop = max(0.0, float(t_stop))
        kept = [(t_i, dv) for t_i, dv in self.steps if t_i < t_stop]
        if len(kept) == len(self.steps):
            return self
        raw = sum(dv for _, dv in kept)
        if raw != 0.0:
            kept.append((t_stop, -raw))
        end = max((t_i + 2.0 * self.period for t_i, _ in kept), default=0.0)
        cruise = max(0.0, t_stop - 2.0 * self.period) if kept else 0.0
        p = self.params
        if kept and t_stop < 2.0 * self.period:
            # a(t) is antisymmetric about Ty + t_stop/2, where v peaks
            peak = abs(float(self.__class__(p, tuple(kept)).velocity(self.period + 0.5 * t_stop)))
        else:
            peak = p.max_speed if kept else 0.0
        params = ProfileParams(
            distance=float(sum(dv * (end - t_i - self.period) for t_i, dv in kept)),
            requested_speed=p.requested_speed,
            max_speed=peak,
            period=p.period,
            cruise_time=min(cruise, p.cruise_time),
            accel_time=p.accel_time,
            duration=end,
            reduced=p.reduced,
        )
        return Profile(params, tuple(kept))


def plan_profile(distance, max_speed, period, *, speed_limit: float | None = None) -> Profile:
    """Plan the natural-period profile of a signed 1-D ``distance`` (m).

    ``max_speed`` (m/s, > 0, <= ``speed_limit`` if given) is V_m; ``period``
    (s) is Ty.  A zero distance gives a zero-duration profile.  Raises
    :class:`ParameterError` naming the value and its limit.
    """
    distance = check_finite("distance", distance, "m")
    speed = check_positive("max_speed", max_speed, "m/s")
    if speed_limit is not None and speed > speed_limit:
        raise ParameterError(
            f"max_speed = {format_value(speed)}: expected a finite value > 0 and "
            f"<= {speed_limit!r}, the slider speed limit (m/s)"
        )
    ty = check_period("period", period)
    d = abs(distance)
    sign = 1.0 if distance >= 0.0 else -1.0
    if d == 0.0:
        params = ProfileParams(0.0, speed, 0.0, ty, 0.0, 2.0 * ty, 0.0, False)
        return Profile(params, ())
    if d > 2.0 * speed * ty:
        vm, cruise, reduced = speed, d / speed - 2.0 * ty, False
    else:
        vm, cruise, reduced = d / (2.0 * ty), 0.0, True
    params = ProfileParams(
        distance=distance,
        requested_speed=speed,
        max_speed=vm,
        period=ty,
        cruise_time=cruise,
        accel_time=2.0 * ty,
        duration=4.0 * ty + cruise,
        reduced=reduced,
    )
    return Profile(params, ((0.0, sign * vm), (2.0 * ty + cruise, -sign * vm)))


class PlanarMove:
    """A straight-line 2-D move: one path profile projected on y and z.

    The path profile is planned on the path length ``L = hypot(dy, dz)`` with
    ``max_speed`` along the path, so both axes start and finish together and
    their speeds are ``V_m |dy| / L`` and ``V_m |dz| / L``.
    """

    def __init__(self, path: Profile, direction: tuple[float, float]):
        self.path = path
        self.direction = np.asarray(direction, dtype=float)

    @property
    def params(self) -> ProfileParams:
        return self.path.params

    @property
    def duration(self) -> float:
        return self.path.duration

    @property
    def end_time(self) -> float:
        return self.path.end_time

    @property
    def distance(self) -> np.ndarray:
        """Planned displacement [y, z] (m) after the last pulse."""
        return self.direction * self.path.end_position

    def _project(self, values):
        return np.multiply.outer(np.asarray(values, dtype=float), self.direction)

    def acceleration(self, t) -> np.ndarray:
        """[..., 2] reference accelerations (m/s^2)."""
        return self._project(self.path.acceleration(t))

    def velocity(self, t) -> np.ndarray:
        """[..., 2] reference velocities (m/s): the servo references r_y, r_z."""
        return self._project(self.path.velocity(t))

    def position(self, t) -> np.ndarray:
        """[..., 2] reference displacements from the start (m)."""
        return self._project(self.path.position(t))

    def axis(self, index: int) -> Profile:
        """The 1-D profile of axis ``index`` (0 = y, 1 = z)."""
        c = float(self.direction[index])
        p = self.path.params
        params = ProfileParams(
            distance=c * p.distance,
            requested_speed=abs(c) * p.requested_speed,
            max_speed=abs(c) * p.max_speed,
            period=p.period,
            cruise_time=p.cruise_time if c else 0.0,
            accel_time=p.accel_time,
            duration=p.duration if c else 0.0,
            reduced=p.reduced,
        )
        return Profile(params, tuple((t_i, c * dv) for t_i, dv in self.path.steps if c))

    def stopped_at(self, t_stop: float) -> "PlanarMove":
        """Smooth stop of both axes together (see :meth:`Profile.stopped_at`)."""
        return PlanarMove(self.path.stopped_at(t_stop), tuple(self.direction))


def plan_move(distance_y, distance_z, max_speed, period, *, speed_limit: float | None = None
              ) -> PlanarMove:
    """Plan a straight-line move of ``(distance_y, distance_z)`` (m, signed).

    ``max_speed`` is along the path.  Raises :class:`ParameterError` on
    non-finite distances, both distances zero, bad speed or period.
    """
    dy = check_finite("distance_y", distance_y, "m")
    dz = check_finite("distance_z", distance_z, "m")
    length = math.hypot(dy, dz)
    if length == 0.0:
        raise ParameterError(
            "distance_y = 0.0, distance_z = 0.0: expected a non-zero move on at least one axis (m)"
        )
    path = plan_profile(length, max_speed, period, speed_limit=speed_limit)
    return PlanarMove(path, (dy / length, dz / length))
