# One hour of levitation with thermal drift (SPEC section 9, Figs. 6.1, 6.9, 6.10).
name: drift_lqg_60min
description: >
  60 min of levitation from a cold start under lqg. The Hall voltages and the coil
  resistance drift (first order, fast in the first 10-20 min, settled by 60 min;
  the sizes are the assumptions of config/sim.yaml). LQG: the estimate of x drifts with the Hall voltages and the levitation point moves.
source: "Fig. 6.9"
duration: 3600.0
period: 1.0e-3
seed: 0
initial: levitating
sim:
  thermal_drive: power
  thermal_initial: 0.0
controller:
  levitation_law: lqg
  vibration_control: true
  servo_law: none
