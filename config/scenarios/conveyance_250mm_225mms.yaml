# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_250mm_225mms
description: >
  250 mm at 225 mm/s, trajectory generation alone: T_a = y_ref/V_m - 2 Ty = 0.311 s of cruise; the ball is left at rest after each phase.
source: "Fig. 5.9 (simulation)"
duration: 5.0
period: 1.0e-3
seed: 0
initial: levitating
controller:
  levitation_law: lqg
  vibration_control: false
  servo_law: none
moves:
  - {start: 1.0, distance_y: 0.250, distance_z: 0.0, max_speed: 0.225, period: 0.0}
