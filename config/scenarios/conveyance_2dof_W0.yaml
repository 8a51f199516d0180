# Adjustable gain W of the 2-DOF servo (SPEC section 8, Figs. 5.33-5.36).
name: conveyance_2dof_W0
description: >
  250 mm at 225 mm/s with the 2-DOF integral optimal servo at W = 0 (the source
  uses W = 1000: conveyance_2dof_250mm_225mms). W = 0 is the optimal servo; a
  larger W reaches the target position faster after a disturbance.
source: "Fig. 5.33 (experiment)"
duration: 6.0
period: 1.0e-3
seed: 0
initial: levitating
controller:
  levitation_law: lqg
  vibration_control: true
  servo_law: two_dof
  servo_W: 0.0
moves:
  - {start: 1.0, distance_y: 0.250, distance_z: 0.0, max_speed: 0.225, period: 0.0}
disturbances:
  - {kind: impulse, force: [0.0, 0.15, 0.0], start: 2.0, duration: 0.010}
