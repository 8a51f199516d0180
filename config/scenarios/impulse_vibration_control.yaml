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
  peak_x: 0.23e-3        # m, SPEC section 7 (10 ms pulses, LQR of Table 4.1)
  peak_y: 1.1e-3
  peak_z: 1.5e-3
  swing_to_10_percent: 0.9   # s
