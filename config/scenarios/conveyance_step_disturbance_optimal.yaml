# Constant force during conveyance (SPEC section 8, Figs. 5.17-5.18).
name: conveyance_step_disturbance_optimal
description: >
  Conveyance of 250 mm at 225 mm/s starting at 1.5 s; a constant 0.05 N force in
  the conveyance direction (+y) from 2.5 s on. Servo: optimal servo (5.32): the swing is damped but a tracking error remains.
  (The source does not print the distance here; 250 mm at 225 mm/s as in Fig. 5.9.)
source: "Fig. 5.17 (optimal servo (5.32))"
duration: 6.0
period: 1.0e-3
seed: 0
initial: levitating
sim:
  # the thesis' simulation drives the linear horizontal model (5.23); the simulator's
  # default restoring force saturates beyond +-3 mm (an assumption, config/sim.yaml)
  horizontal_model: linear
controller:
  levitation_law: lqg
  vibration_control: true
  servo_law: optimal
moves:
  - {start: 1.5, distance_y: 0.250, distance_z: 0.0, max_speed: 0.225, period: 0.0}
disturbances:
  - {kind: step, force: [0.0, 0.05, 0.0], start: 2.5}
