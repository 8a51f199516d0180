# Impulse response without vibration control (SPEC section 7): the slider stays,
# the horizontal swing rings with zeta = 0.004.
name: impulse_no_vibration_control
description: >
  Levitated ball (LQG), impulse forces 0.10 N (x), 0.15 N (y), 0.20 N (z) at 1.0 s
  and 4.5 s as 10 ms rectangular pulses (the source does not give the duration;
  SPEC section 7). Slider stopped: the horizontal swing rings.
source: "Fig. 4.9 (simulation), Fig. 4.11 (experiment)"
duration: 8.0
period: 1.0e-3
seed: 0
initial: levitating
controller:
  levitation_law: lqg
  vibration_control: false
  servo_law: none
disturbances:
  - {kind: impulse, force: [0.10, 0.15, 0.20], start: 1.0, duration: 0.010}
  - {kind: impulse, force: [0.10, 0.15, 0.20], start: 4.5, duration: 0.010}
expect:
  # The product's predictions (the linear discrete LQG loop at 1 kHz, slider commands 0;
  # ./maglev fidelity), checked by ./maglev simulate. The thesis prints no number here; the
  # damping ratio (zeta = 0.004) is a row of ./maglev fidelity (free swing of this run).
  max_abs_x_m:
    predicted: 0.551e-3
    rel_tol: 0.10
    tolerance_reason: "the linear loop has no sensor noise and no force curvature (x/X = 8 %)"
    source: "Fig. 4.9"
    quantity: "peak |x|"
    unit: m
  ring_down.0.peak_y_m:
    predicted: 1.489e-3
    rel_tol: 0.05
    source: "Fig. 4.9"
    quantity: "peak |y| after the 1.0 s impulse"
    unit: m
  ring_down.0.peak_z_m:
    predicted: 1.985e-3
    rel_tol: 0.05
    source: "Fig. 4.9"
    quantity: "peak |z| after the 1.0 s impulse"
    unit: m
