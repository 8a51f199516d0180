# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_period_0p5_open
description: >
  Trajectory planned with Ty = 0.5 s on the 0.4 s plant, no vibration control.
source: "Fig. 5.13 (simulation), Fig. 5.21 (experiment)"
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
  - {start: 1.0, distance_y: 0.250, distance_z: 0.0, max_speed: 0.225, period: 0.5}
expect:
  # The product's prediction (the linear axis with the delay, ./maglev fidelity), checked by ./maglev simulate.
  residual_swing_m.y:
    predicted: 0.5719e-3
    rel_tol: 0.05
    thesis_conditions: "swings after the move"
    source: "Fig. 5.13"
    quantity: "residual swing y after the move"
    unit: m
