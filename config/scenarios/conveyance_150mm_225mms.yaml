# Conveyance move (SPEC section 8): triangular acceleration pulses of 2 Ty.
name: conveyance_150mm_225mms
description: >
  150 mm at 225 mm/s: shorter than 2 V_m Ty, so T_a = 0 and V_m becomes 187.5 mm/s.
source: "Fig. 5.10 (simulation)"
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
  - {start: 1.0, distance_y: 0.150, distance_z: 0.0, max_speed: 0.225, period: 0.0}
expect:
  # The product's prediction (the linear axis with the delay, ./maglev fidelity), checked by ./maglev simulate.
  moves.0.max_speed:
    predicted: 0.18740
    rel_tol: 0.001
    thesis: 0.1875
    thesis_conditions: "y_ref / (2 Ty), Ty = 0.4 s (the product's Ty is the model's 0.40022 s)"
    source: "Fig. 5.10"
    quantity: "effective V_m"
    unit: m/s
  moves.0.cruise_time:
    predicted: 0.0
    rel_tol: 0.0
    abs_tol: 1.0e-9
    tolerance_reason: "T_a = 0 exactly (150 mm < 2 V_m Ty): 1 ns of rounding"
    source: "Fig. 5.10"
    quantity: "cruise time T_a"
    unit: s
  residual_swing_m.y:
    predicted: 8.7e-9
    rel_tol: 0.05
    abs_tol: 2.0e-6
    tolerance_reason: "the matched trajectory leaves ~0 swing"
    thesis_conditions: "no swing after the move"
    source: "Fig. 5.10"
    quantity: "residual swing y after the move"
    unit: m
