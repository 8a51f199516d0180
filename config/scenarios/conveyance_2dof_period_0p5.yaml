# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_2dof_period_0p5
description: >
  2-DOF integral optimal servo, trajectory planned with Ty = 0.5 s.
source: "Fig. 5.16 (simulation), Fig. 5.27 (experiment)"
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
  vibration_control: true
  servo_law: two_dof
moves:
  - {start: 1.0, distance_y: 0.250, distance_z: 0.0, max_speed: 0.225, period: 0.5}
expect:
  # The product's prediction (the linear axis and 2-DOF servo with the delay, ./maglev fidelity), checked by ./maglev simulate.
  residual_swing_m.y:
    predicted: 47.87e-6
    rel_tol: 0.10
    abs_tol: 5.0e-6
    thesis_conditions: "the servo suppresses the swing"
    source: "Fig. 5.16"
    quantity: "residual swing y after the move"
    unit: m
