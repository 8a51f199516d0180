# Mixed-sign Hall drift, 20 mV in 10 min, without the augmented observer (issue 19).
name: drift_hall_20mv_10min_plain
description: >
  10 min of levitation while the four Hall voltages drift by +20/-20/+20/-20 mV
  (first order from t = 0, time constant 200 s: 95 % by the end), the coil
  resistance held; the plain Kalman filter (Table 4.1): the drift is read as a displacement, so the estimate is biased.
  steady_estimation_error_m is the estimate's mean error over the last minute.
source: "project (drift sizes beyond the source's, SPEC section 9 gives the shape)"
duration: 600.0
period: 1.0e-3
seed: 0
initial: levitating
sim:
  thermal_drive: time
  thermal_initial: 0.0
  hall_drift: [20.0e-3, -20.0e-3, 20.0e-3, -20.0e-3]
  hall_drift_tau: 200.0
  resistance_drift: 0.0
estimator:
  augmented.enabled: false
