# Slider-motor PWM noise and the anti-alias filter (SPEC section 9, Figs. 6.12-6.16).
name: pwm_noise_with_filter
description: >
  LQG levitation while the slider moves back and forth (conveyance 100 mm and
  back), with the analog 4th-order Butterworth G5 (6.8) before the A/D: the aliased noise drops. A carrier jitter spreads the aliased tone (broadband, as measured).
source: "Fig. 6.16"
duration: 6.0
period: 1.0e-3
seed: 0
initial: levitating
sim:
  anti_alias_filter: true
  pwm_frequency_jitter: 200.0
controller:
  levitation_law: lqg
  vibration_control: true
  servo_law: two_dof
moves:
  - {start: 0.5, distance_y: 0.100, distance_z: 0.0, max_speed: 0.150, period: 0.0}
  - {start: 3.0, distance_y: -0.100, distance_z: 0.0, max_speed: 0.150, period: 0.0}
