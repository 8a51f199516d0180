"""Parameters of the ``controller`` node, declared once (``config/controller.yaml`` mirrors them).

Kept apart from the node so that tests and tools can read them without the
message packages. Design parameters are read-only (the gains are designed at
start); ``levitation_law``, ``vibration_control`` and ``compiled`` change at run time.
"""
from __future__ import annotations

from maglev_model.param_spec import ParamSpec

from .conveyor import ConveyorConfig
from .levitation import LAWS, LevitationConfig
from .modes import ModeConfig
from .supervision import SupervisionConfig

__all__ = ["SPECS", "CONVEYOR_SPECS"]

_L = LevitationConfig()
_M = ModeConfig()
_C = ConveyorConfig()
_S = SupervisionConfig()


def _two(value) -> str | None:
    if len(value) != 2 or not value[0] < 0.0 < value[1]:
        return f"limits.coil_voltage = {list(value)!r}: expected [min < 0 < max] (V)"
    return None


CONVEYOR_SPECS = (
    ParamSpec("conveyor.speed_limit", _C.speed_limit, "largest accepted max_speed of a move", "m/s",
              1.0e-3, 5.0, read_only=True),
    ParamSpec("conveyor.travel_y_min", _C.travel_y_min, "slider y travel, lower limit", "m", -5.0, 5.0,
              read_only=True),
    ParamSpec("conveyor.travel_y_max", _C.travel_y_max, "slider y travel, upper limit", "m", -5.0, 5.0,
              read_only=True),
    ParamSpec("conveyor.travel_z_min", _C.travel_z_min, "slider z travel, lower limit", "m", -5.0, 5.0,
              read_only=True),
    ParamSpec("conveyor.travel_z_max", _C.travel_z_max, "slider z travel, upper limit", "m", -5.0, 5.0,
              read_only=True),
    ParamSpec("conveyor.settle_time", _C.settle_time, "servo kept after the planned end of a move", "s",
              0.0, 60.0, read_only=True),
    ParamSpec("conveyor.swing_window_start", _C.swing_window_start, "residual-swing window start after the end",
              "s", 0.0, 60.0, read_only=True),
    ParamSpec("conveyor.swing_window_end", _C.swing_window_end, "residual-swing window end after the end",
              "s", 0.0, 60.0, read_only=True),
    ParamSpec("conveyor.servo_mode", _C.servo_mode, "horizontal servo during a move (Sec. 5.3)",
              choices=("2dof", "optimal", "integral", "none"), read_only=True),
    ParamSpec("conveyor.servo_q", list(_C.servo_q), "servo Q_f diagonal on [y, y_dot, ys_dot] (5.27)", "",
              0.0, 1.0e9, read_only=True, size=3),
    ParamSpec("conveyor.servo_r", _C.servo_r, "servo R_f (5.27)", "", 1.0e-9, 1.0e9, read_only=True),
    ParamSpec("conveyor.servo_w", _C.servo_w, "2-DOF servo integral gain W (Sec. 5.3)", "", 0.0, 1.0e6,
              read_only=True),
    ParamSpec("conveyor.ff_time_constant", _C.ff_time_constant,
              "disturbance-force feed-forward filter (0 = off)", "s", 0.0, 60.0, read_only=True),
    ParamSpec("conveyor.abort_swing", _C.abort_swing, "ball swing that aborts a move", "m", 1.0e-5, 0.1,
              read_only=True),
    ParamSpec("conveyor.integrate_encoder_travel", _C.integrate_encoder_travel,
              "servo integral from the encoder travel error (true) or the estimated velocity (false)",
              read_only=True),
    ParamSpec("conveyor.bracket_from_rest", _C.bracket_from_rest,
              "2-DOF bracket referenced to the rest state (true) or to the first estimate (false)",
              read_only=True),
)

SPECS = (
    ParamSpec("loop_period", _L.weights.loop_period, "control period the gains are designed for", "s",
              1.0e-5, 0.1, read_only=True),
    ParamSpec("plant_file", "", "plant parameter file (\"\" = installed share/maglev_model/config/plant.yaml)",
              read_only=True),
    ParamSpec("lqr.q_diag", list(_L.weights.q_diag), "LQR state weight Q_f diagonal (4.22), Table 4.1", "",
              0.0, 1.0e12, read_only=True, size=9),
    ParamSpec("lqr.r_diag", list(_L.weights.r_diag), "LQR input weight R_f diagonal (4.22), Table 4.1", "",
              1.0e-12, 1.0e12, read_only=True, size=3),
    ParamSpec("levitation_law", _L.levitation_law, "levitation law (changes bumplessly at run time)",
              choices=LAWS),
    ParamSpec("vibration_control", _L.vibration_control,
              "horizontal vibration control through the slider (false: slider commands 0)"),
    ParamSpec("compiled", _L.compiled,
              "state feedback as one compiled (numba) call; false: numpy, the same law (changes at run time)"),
    ParamSpec("lqi.q_integral", _L.q_integral, "LQI weight of the current-error integral, Q_e(10,10) (6.7)",
              "1/(A s)^2", 0.0, 1.0e9, read_only=True),
    ParamSpec("lqi.integral_limit", _L.integral_limit, "clamp of the current-error integral (anti-windup)",
              "A s", 1.0e-6, 100.0, read_only=True),
    ParamSpec("gap_integral.q_integral", _L.gap_q_integral, "gap_integral: weight of the gap integral w",
              "1/(m s)^2", 1.0e-9, 1.0e15, read_only=True),
    ParamSpec("gap_integral.precharge_level", _L.gap_precharge_level,
              "gap_integral: fraction of the lift-off current in the pre-charge", "", 0.0, 0.99, read_only=True),
    ParamSpec("gap_integral.blend_time", _L.gap_blend_time,
              "gap_integral: feed-forward blend from the pre-charge to the equilibrium", "s", 1.0e-3, 10.0,
              read_only=True),
) + tuple(
    ParamSpec(f"supervision.{name}", getattr(_S, name), text, unit, 1.0e-6, 60.0, read_only=True)
    for name, text, unit in (
        ("liftoff_tolerance", "|x_hat - x_ref| that counts as lifted off", "m"),
        ("liftoff_confirm", "time within the tolerance before levitate (gap_integral)", "s"),
        ("liftoff_timeout", "time after the ramp without confirmation: lift-off failed", "s"),
        ("resting_margin", "x_hat above support_x - margin counts as on the support", "m"),
        ("resting_time", "time on the support while levitating: landing, fault", "s"),
        ("pole_margin", "x_hat below -(X1 - margin) counts as at the pole face", "m"),
        ("pole_time", "time at the pole face: coil cut", "s"))
) + (
    ParamSpec("limits.coil_voltage", list(_L.coil_voltage_limits), "coil voltage command range [min, max]",
              "V", -100.0, 100.0, read_only=True, check=_two),
    ParamSpec("limits.current", _L.current_limit, "coil current limit", "A", 0.01, 20.0, read_only=True),
    ParamSpec("limits.slider_speed", _L.slider_speed_limit, "slider velocity command clamp", "m/s",
              1.0e-3, 5.0, read_only=True),
    ParamSpec("feedforward", _L.feedforward, "equilibrium current/voltage feed-forward along the gap reference",
              read_only=True),
    ParamSpec("support_x", _M.support_x, "landing support below the nominal point (sim: the same default)",
              "m", 0.0, 20.0e-3, read_only=True),
    ParamSpec("liftoff.hold", _M.liftoff_hold, "pre-charge time at the support before the lift-off ramp", "s",
              0.0, 10.0, read_only=True),
    ParamSpec("liftoff.precharge_level", _M.precharge_level, "fraction of the lift-off current in the pre-charge",
              "", 0.0, 0.99, read_only=True),
    ParamSpec("liftoff.precharge_ramp", _M.precharge_ramp, "current ramp time within the pre-charge", "s",
              1.0e-3, 10.0, read_only=True),
    ParamSpec("liftoff.precharge_gain", _L.precharge_gain, "current-loop gain of the pre-charge", "V/A",
              0.0, 1000.0, read_only=True),
    ParamSpec("liftoff.duration", _M.liftoff_duration, "minimum-jerk ramp support -> nominal gap", "s",
              0.01, 60.0, read_only=True),
    ParamSpec("landing.duration", _M.landing_duration, "minimum-jerk ramp nominal gap -> support", "s",
              0.01, 60.0, read_only=True),
    ParamSpec("landing.overtravel", _M.landing_overtravel, "reference beyond the support at the end of a landing",
              "m", 0.0, 5.0e-3, read_only=True),
    ParamSpec("landing.off_delay", _M.landing_off_delay, "time at the end of the landing ramp before coil off",
              "s", 0.0, 10.0, read_only=True),
    ParamSpec("reset_off_time", _M.reset_off_time, "coil-off time needed before a reset from estop/fault", "s",
              0.0, 60.0, read_only=True),
    ParamSpec("fault.invalid_count", _L.invalid_count,
              "consecutive invalid estimates (sensor fault) that start a controlled landing", "", 1, 100000,
              read_only=True),
    ParamSpec("fault.innovation_time", _L.innovation_time,
              "sustained innovation fault (cause not isolated) that starts a controlled landing", "s",
              1.0e-3, 60.0, read_only=True),
    ParamSpec("watchdog.periods", _L.watchdog_periods, "no state_estimate for this many periods: controlled landing",
              "", 1, 1000000, read_only=True),
    ParamSpec("watchdog.cut_periods", _L.watchdog_cut_periods, "no state_estimate for this many periods: coil off",
              "", 1, 1000000, read_only=True),
    ParamSpec("misses.window", _L.miss_window, "window of the persistent-miss rule", "s", 1.0e-4, 60.0,
              read_only=True),
    ParamSpec("misses.fraction", _L.miss_fraction,
              "periods of misses.window without a state_estimate that start a controlled landing", "",
              1.0e-6, 1.0, read_only=True),
    ParamSpec("diagnostics_period", 0.5, "period of /diagnostics (mode, law, fault reasons)", "s", 0.01, 60.0,
              read_only=True),
    ParamSpec("status_decimation", 10, "publish controller_status every n-th estimate (and on every change)", "",
              1, 100000),
) + CONVEYOR_SPECS
