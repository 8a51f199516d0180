# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_period_0p4_open
description: >
  Trajectory planned with the true Ty = 0.4 s, no vibration control: the ball is left at rest after each phase.
source: "Fig. 5.20 (experiment)"
duration: 5.0
period: 1.0e-3
seed: 0
initial: levitating
sim:
  # the thesis' simulation drives the linear horizontal model (5.23); the simulator's
  # default restoring force saturates beyond +-3 mm (an assumption, config/sim.yaml)
  horizontal_model: linear
controller:
  levitation_law: lqg
  vibration_control: false
  servo_law: none
moves:
  - {start: 1.0, distance_y: 0.250, distance_z: 0.0, max_speed: 0.225, period: 0.4}
