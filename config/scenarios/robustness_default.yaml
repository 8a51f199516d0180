# The rig's whole cycle for the robustness study (./maglev robustness, docs/robustness.md).
name: robustness_default
description: >
  Lift-off from the support, the thesis impulses (0.10/0.15/0.20 N for 10 ms, twice,
  3.5 s apart), a 250 mm move at 225 mm/s and landing, with the controller's default
  law and options (config/controller.yaml), so that a plant error is judged on what
  the rig runs. The move's settle window (0.5-2.5 s after its planned end at
  12.41 s) ends before the landing request.
source: "project (the cycle of ./maglev demo; impulses SPEC section 7, move SPEC section 8)"
duration: 17.5
period: 1.0e-3
seed: 0
initial: support
mode_requests:
  - {time: 0.2, request: levitate}
  - {time: 15.0, request: land}
disturbances:
  - {kind: impulse, force: [0.10, 0.15, 0.20], start: 3.5, duration: 0.010}
  - {kind: impulse, force: [0.10, 0.15, 0.20], start: 7.0, duration: 0.010}
moves:
  - {start: 10.5, distance_y: 0.250, distance_z: 0.0, max_speed: 0.225, period: 0.0}
