# Fault injection: a Hall sensor goes open circuit while levitating.
name: sensor_fault_h1_open
description: >
  Levitated ball; at 2.0 s the Hall sensor h1 reads ~0 (open circuit). The
  estimator should flag FAULT_DISCONNECTED and the controller land the ball or
  cut the coil.
source: "project (fault-injection hook, issue #3)"
duration: 5.0
period: 1.0e-3
seed: 0
initial: levitating
controller:
  levitation_law: lqg
  vibration_control: true
  servo_law: none
sensor_faults:
  - {time: 2.0, channel: h1, mode: open}
