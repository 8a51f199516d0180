# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_250mm_150mms
description: >
  250 mm at 150 mm/s: T_a = 0.867 s of cruise.
source: "Fig. 5.11 (simulation)"
duration: 5.0
period: 1.0e-3
seed: 0
initial: levitating
controller:
  levitation_law: lqg
  vibration_control: false
  servo_law: none
moves:
  - {start: 1.0, distance_y: 0.250, distance_z: 0.0, max_speed: 0.150, period: 0.0}
