# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_2dof_250mm_150mms
description: >
  250 mm at 150 mm/s with the 2-DOF servo.
source: "Fig. 5.24 (experiment)"
duration: 5.0
period: 1.0e-3
seed: 0
initial: levitating
controller:
  levitation_law: lqg
  vibration_control: true
  servo_law: two_dof
moves:
  - {start: 1.0, distance_y: 0.250, distance_z: 0.0, max_speed: 0.150, period: 0.0}
