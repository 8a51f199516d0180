# Impulse response with vibration control by the slider (SPEC section 7).
name: impulse_vibration_control
description: >
  As impulse_no_vibration_control, with the slider driven by the LQG controller:
  the horizontal swing is damped (poles -2.58 +- 15.0j: 10 % in about 0.9 s).
source: "Fig. 4.10 (simulation), Fig. 4.12 (experiment)"
duration: 8.0
period: 1.0e-3
seed: 0
initial: levitating
controller:
  levitation_law: lqg
  vibration_control: true
  servo_law: none
disturbances:
  - {kind: impulse, force: [0.10, 0.15, 0.20], start: 1.0, duration: 0.010}
  - {kind: impulse, force: [0.10, 0.15, 0.20], start: 4.5, duration: 0.010}
expect:
  # The product's predictions for this configuration (the linear discrete LQG loop at 1 kHz with the
  # delay, ./maglev fidelity), checked by ./maglev simulate; the thesis' values beside them.
  max_abs_x_m:
    predicted: 0.551e-3
    rel_tol: 0.10
    tolerance_reason: "the linear loop has no sensor noise and no force curvature (x/X = 8 %)"
    thesis: 0.23e-3
    thesis_conditions: "Fig. 4.10: LQR, 10 kHz, 10 ms pulses (SPEC section 7)"
    deviation_reason: "the LQG at 1 kHz with the one-sample delay; the thesis' value is the continuous LQR at 10 kHz: the delay and the observer double the peak"
    source: "Fig. 4.10"
    quantity: "peak |x|"
    unit: m
  ring_down.0.peak_y_m:
    predicted: 1.146e-3
    rel_tol: 0.05
    thesis: 1.1e-3
    source: "Fig. 4.10"
    quantity: "peak |y| after the 1.0 s impulse"
    unit: m
  ring_down.0.peak_z_m:
    predicted: 1.529e-3
    rel_tol: 0.05
    thesis: 1.5e-3
    source: "Fig. 4.10"
    quantity: "peak |z| after the 1.0 s impulse"
    unit: m
  ring_down_time_s.y:
    predicted: 0.969
    rel_tol: 0.05
    thesis: 0.9
    thesis_conditions: "horizontal LQR poles -2.58 +- 15.0j"
    source: "Fig. 4.10"
    quantity: "y swing to 10 %"
    unit: s
  ring_down_time_s.z:
    predicted: 0.969
    rel_tol: 0.05
    thesis: 0.9
    source: "Fig. 4.10"
    quantity: "z swing to 10 %"
    unit: s
