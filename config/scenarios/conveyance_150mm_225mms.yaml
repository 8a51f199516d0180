# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_150mm_225mms
description: >
  150 mm at 225 mm/s: shorter than 2 V_m Ty, so T_a = 0 and V_m becomes 187.5 mm/s.
source: "Fig. 5.10 (simulation)"
duration: 5.0
period: 1.0e-3
seed: 0
initial: levitating
controller:
  levitation_law: lqg
  vibration_control: false
  servo_law: none
moves:
  - {start: 1.0, distance_y: 0.150, distance_z: 0.0, max_speed: 0.225, period: 0.0}
expect:
  effective_max_speed: 0.1875   # m/s, y_ref / (2 Ty)
  cruise_time: 0.0
