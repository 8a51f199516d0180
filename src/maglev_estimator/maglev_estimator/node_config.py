"""Parameters of the ``estimator`` node, declared once (``config/estimator.yaml`` mirrors them).

Kept apart from the node so that tests and tools can read them without the
message packages.
"""
from __future__ import annotations

from maglev_model.param_spec import ParamSpec

from . import health
from .observer import ACCURATE_Q, ACCURATE_R, SOURCE_Q, SOURCE_R, WEIGHT_PROFILES
from .support import SupportConfig

__all__ = ["SPECS"]

_SC = health.SensorConfig()
_NC = health.NisConfig()
_SU = SupportConfig()
SPECS = (
    ParamSpec("loop_period", 1.0e-3, "design period of the filter; samples with another period rebuild it",
              "s", 1.0e-5, 0.1, read_only=True),
    ParamSpec("plant_file", "", "plant parameter file (\"\" = installed share/maglev_model/config/plant.yaml)",
              read_only=True),
    ParamSpec("hall_model", "nonlinear_linearised", "Hall rows of C_p", choices=("nonlinear_linearised", "per_sensor"),
              read_only=True),
    ParamSpec("weights_profile", "source", "Kalman weights: source = kalman.* (Table 4.1), accurate = kalman_accurate.*",
              choices=tuple(WEIGHT_PROFILES), read_only=True),
    ParamSpec("kalman.q_diag", list(SOURCE_Q), "process-noise intensity Q_k on xp (Table 4.1)", "unit^2/s",
              0.0, 1.0e6, read_only=True),
    ParamSpec("kalman.r_diag", list(SOURCE_R), "measurement covariance R_k per sample (4.23)", "unit^2",
              1.0e-15, 1.0, read_only=True),
    ParamSpec("kalman.q_discretisation", "van_loan", "Q_k -> Q_d", choices=("van_loan", "euler"), read_only=True),
    ParamSpec("kalman_accurate.q_diag", list(ACCURATE_Q), "accuracy profile Q_k on xp", "unit^2/s",
              0.0, 1.0e6, read_only=True),
    ParamSpec("kalman_accurate.r_diag", list(ACCURATE_R), "accuracy profile R_k", "unit^2", 1.0e-15, 1.0,
              read_only=True),
    ParamSpec("hall_steady", "plant", "source of H11..H14: plant = hall.H1 of plant_file (what calibrate writes)",
              choices=("plant", "model", "table_3_3", "table_6_2", "table_6_3"), read_only=True),
    ParamSpec("output_model", "linear", "innovation against C_p (linear) or (3.16) at the prior (nonlinear)",
              choices=("linear", "nonlinear"), read_only=True),
    ParamSpec("steady_state", True, "steady-state gain (false: covariance propagated every sample)", read_only=True),
    ParamSpec("compiled", True, "steady-state linear filter's per-sample products as one compiled (numba) call; "
              "false: numpy, the same equations (changes at run time)"),
    ParamSpec("isolate_faulty_sensor", True, "drop a faulty current/Hall channel and go on with the others",
              read_only=True),
    ParamSpec("augmented.enabled", False, "Hall-bias and coil-voltage disturbance states (drift without re-calibration)",
              read_only=True),
    ParamSpec("augmented.q_bias", 1.0e-8, "Hall-bias random-walk intensity", "V^2/s", 1.0e-15, 1.0, read_only=True),
    ParamSpec("augmented.q_voltage", 1.0e-3, "coil-voltage disturbance random-walk intensity", "V^2/s",
              1.0e-15, 1.0e3, read_only=True),
    ParamSpec("nis.alpha", _NC.alpha, "per-sample chi-square exceedance probability", "", 1.0e-12, 0.5,
              read_only=True),
    ParamSpec("nis.window", _NC.window, "NIS decision window", "s", 1.0e-3, 10.0, read_only=True),
    ParamSpec("nis.count", _NC.count, "exceedances in the window that mark the estimate invalid", "", 1, 100000,
              read_only=True),
    ParamSpec("nis.recover", _NC.recover, "exceedance-free time before valid again", "s", 0.0, 100.0,
              read_only=True),
    ParamSpec("sensors.range_tol", _SC.range_tol, "reading within this of an A/D limit (the plant file's "
              "scales) = at the limit", "V|A",
              0.0, 1.0, read_only=True),
    ParamSpec("sensors.zero_tol_hall", _SC.zero_tol_hall, "|h| below this = open circuit", "V", 0.0, 1.0,
              read_only=True),
    ParamSpec("sensors.zero_tol_current", _SC.zero_tol_current, "|i| below this = open circuit", "A", 0.0, 1.0,
              read_only=True),
    ParamSpec("sensors.current_expected_min", _SC.current_expected_min,
              "judge the current channel only while the applied voltage implies more than this", "A", 0.0, 10.0,
              read_only=True),
    ParamSpec("sensors.stuck_tol", _SC.stuck_tol, "change at or below this = no change", "V|A", 0.0, 1.0,
              read_only=True),
    ParamSpec("sensors.stuck_time", _SC.stuck_time, "unchanged this long = stuck (0 disables)", "s", 0.0, 10.0,
              read_only=True),
    ParamSpec("sensors.saturated_time", _SC.saturated_time, "at a limit this long = saturated", "s", 0.0, 10.0,
              read_only=True),
    ParamSpec("sensors.disconnected_time", _SC.disconnected_time, "~0 this long = disconnected", "s", 0.0, 10.0,
              read_only=True),
    ParamSpec("sample_timeout", 0.05, "no raw_sample for this long = FAULT_TIMEOUT on /diagnostics", "s",
              1.0e-3, 10.0),
    ParamSpec("diagnostics_period", 0.5, "period of /diagnostics (decimated)", "s", 0.01, 60.0, read_only=True),
    ParamSpec("support_calibration.enabled", _SU.enabled, "fit each Hall sensor's gain at the support before "
              "each lift-off and read the gap through the fitted model (maglev_estimator.support)", read_only=True),
    ParamSpec("support_calibration.support_x", _SU.support_x, "the support below the nominal point (the "
              "controller's and the simulator's support_x)", "m", 0.0, 20.0e-3, read_only=True),
    ParamSpec("support_calibration.current_fraction", _SU.current_fraction, "a sample is on the support up to "
              "this fraction of the design lift-off current there", "", 0.05, 0.95, read_only=True),
    ParamSpec("support_calibration.off_current", _SU.off_current, "below this the coil counts as off", "A",
              1.0e-6, 1.0, read_only=True),
    ParamSpec("support_calibration.settle_time", _SU.settle_time, "coil off this long before a session starts",
              "s", 1.0e-3, 10.0, read_only=True),
    ParamSpec("support_calibration.min_off_samples", _SU.min_off_samples, "coil-off samples a fit needs", "",
              2, 100000, read_only=True),
    ParamSpec("support_calibration.min_current_fraction", _SU.min_current_fraction, "a fit needs the current to "
              "have reached this fraction of the lift-off current", "", 0.05, 0.95, read_only=True),
    ParamSpec("support_calibration.gain_tolerance", _SU.gain_tolerance, "a sensor whose fitted gain differs from "
              "the model's by more keeps the plant file's H1n", "", 0.01, 0.9, read_only=True),
    ParamSpec("calibration.max_duration", 600.0, "longest averaging window accepted", "s", 0.1, 3600.0),
    ParamSpec("calibration.max_std", 0.02, "refuse to write when a Hall channel's std exceeds this", "V",
              1.0e-6, 1.0),
)
