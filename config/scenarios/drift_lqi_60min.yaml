# One hour of levitation with thermal drift (SPEC section 9, Figs. 6.1, 6.9, 6.10).
name: drift_lqi_60min
description: >
  60 min of levitation from a cold start under lqi. The Hall voltages and the coil
  resistance drift (first order, fast in the first 10-20 min, settled by 60 min;
  the sizes are the assumptions of config/sim.yaml). LQI constant-current control (6.2)-(6.7): the estimate drifts but the levitation point is kept.
source: "Fig. 6.10"
duration: 3600.0
period: 1.0e-3
seed: 0
initial: levitating
sim:
  thermal_drive: power
  thermal_initial: 0.0
controller:
  levitation_law: lqi
  vibration_control: true
  servo_law: none
