# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_2dof_150mm_225mms
description: >
  150 mm at 225 mm/s (V_m reduced to 187.5 mm/s) with the 2-DOF servo.
source: "Fig. 5.23 (experiment)"
duration: 5.0
period: 1.0e-3
seed: 0
initial: levitating
controller:
  levitation_law: lqg
  vibration_control: true
  servo_law: two_dof
moves:
  - {start: 1.0, distance_y: 0.150, distance_z: 0.0, max_speed: 0.225, period: 0.0}
