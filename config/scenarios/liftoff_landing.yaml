# Lift-off from the landing support and landing back (the rig's normal cycle).
name: liftoff_landing
description: >
  The ball rests on the support (x = support_x, 6.5 mm gap); the controller lifts it
  to the nominal gap, holds it, and lands it again.
source: "project (the source starts levitated)"
duration: 6.0
period: 1.0e-3
seed: 0
initial: support
controller:
  levitation_law: lqg
  vibration_control: true
  servo_law: none
mode_requests:
  - {time: 0.2, request: levitate}
  - {time: 4.0, request: land}
