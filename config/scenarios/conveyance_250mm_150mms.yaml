# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_250mm_150mms
description: >
  250 mm at 150 mm/s: T_a = 0.867 s of cruise.
source: "Fig. 5.11 (simulation)"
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
  - {start: 1.0, distance_y: 0.250, distance_z: 0.0, max_speed: 0.150, period: 0.0}
expect:
  # The product's prediction (the linear axis with the delay, ./maglev fidelity), checked by ./maglev simulate.
  residual_swing_m.y:
    predicted: 0.135e-6
    rel_tol: 0.05
    abs_tol: 2.0e-6
    tolerance_reason: "the matched trajectory leaves ~0 swing"
    thesis_conditions: "no swing after the move"
    source: "Fig. 5.11"
    quantity: "residual swing y after the move"
    unit: m
