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
  horizontal_damping_ratio: 0.004
