# Parameters of the controller node (ros__parameters form, loadable with
# --ros-args --params-file). First version: the LQR design weights; the node
# owner adds the remaining parameters. Floats keep a dot so that ROS types
# them as double / double arrays.
/**:
  ros__parameters:
    # Control loop period (s): docs/architecture.md, default 1 kHz.
    loop_period: 0.001
    # Plant parameter file; "" = the installed share/maglev_model/config/plant.yaml.
    plant_file: ""
    lqr:
      # State weight Q_f = diag(...) on [x, x_dot, y, y_dot, z, z_dot, i, ys_dot, zs_dot],
      # (4.22) / Table 4.1 (SPEC section 7).
      q_diag: [50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 50.0, 200.0, 200.0]
      # Input weight R_f = diag(...) on [e, uy, uz], (4.22) / Table 4.1.
      r_diag: [1.0, 200.0, 200.0]
    # --- controller node (maglev_control.controller_node; every entry is a declared parameter,
    # maglev_control/node_config.py; design entries are read-only: the gains are designed at start)
    # Levitation law: gap_integral (LQR with the integral of the estimated gap: holds the levitation
    # point under plant error, docs/control.md) | lqg (LQR gains on the filtered estimate, (4.10),
    # the thesis) | lqi (constant current, (6.2)-(6.7)).
    levitation_law: gap_integral
    # Horizontal vibration control through the slider (false: slider commands 0, Fig. 4.9).
    vibration_control: true
    # The state feedback as one compiled (numba) call (false: numpy, the same law); at run time too.
    compiled: true
    lqi:
      # Weight of the current-error integral w, Q_e(10,10) of (6.7): integral pole about -0.84 rad/s.
      q_integral: 50.0
      # |w| clamp (A s), anti-windup; w = 0.5 A s is 3.3 V of coil voltage.
      integral_limit: 0.5
    gap_integral:
      # Weight of w = -int x dt (1/(m s)^2) in the LQR of [x; w; c_k-1]: integral pole about -12 rad/s.
      # Its clamp is derived: the integral alone may ask for at most limits.current of coil current.
      q_integral: 1.0e+8
      # Pre-charge level (fraction of the model's lift-off current) and the blend of the current
      # feed-forward from it to the equilibrium at the start of the lift-off ramp: a ball up to 30 %
      # lighter than the model's (or a stronger magnet) stays on the support during the pre-charge.
      precharge_level: 0.7
      blend_time: 0.3        # s
    # Supervision from the estimate (no gap sensor): lift-off confirmation (gap_integral waits for
    # it), failed lift-off, ball resting on the support, ball at the pole face.
    supervision:
      liftoff_tolerance: 0.3e-3   # m, |x_hat - x_ref| that counts as lifted off
      liftoff_confirm: 0.2        # s within the tolerance -> levitate
      liftoff_timeout: 2.0        # s after the ramp without confirmation -> lift-off failed: landing, fault
      resting_margin: 0.5e-3      # m, x_hat above support_x - margin counts as on the support
      resting_time: 0.3           # s on the support while levitating -> landing, fault
      pole_margin: 1.0e-3         # m, x_hat below -(X1 - margin) counts as at the pole face
      pole_time: 0.02             # s at the pole face -> coil cut, fault
    limits:
      coil_voltage: [-15.0, 15.0]   # V, command range (the simulated amplifier's +-15 V)
      current: 2.0                  # A, coil current limit
      slider_speed: 0.5             # m/s, slider command clamp (+-10 V analog range, (2.2))
    # Equilibrium current/voltage feed-forward along the lift-off/landing reference (2.21), (2.22).
    feedforward: true
    # Landing support below the nominal point (m); the simulator uses the same default.
    support_x: 1.5e-3
    liftoff:
      hold: 0.3              # s, pre-charge at the support under a current loop only
      precharge_level: 0.95  # fraction of the lift-off current (pull < weight: the ball stays)
      precharge_ramp: 0.15   # s, minimum-jerk current ramp within the pre-charge
      precharge_gain: 20.0   # V/A, current-loop gain of the pre-charge
      duration: 1.0          # s, minimum-jerk ramp support -> nominal gap
    landing:
      duration: 1.0          # s, minimum-jerk ramp nominal gap -> support
      overtravel: 0.3e-3     # m, reference beyond the support at the end (the ball is pressed on it)
      off_delay: 0.1         # s at the end of the ramp before the coil is cut
    reset_off_time: 0.5      # s of coil off before reset leaves estop/fault
    fault:
      invalid_count: 5       # consecutive invalid estimates (sensor fault) -> controlled landing
      innovation_time: 1.0   # s of a sustained innovation-only fault -> controlled landing
    watchdog:
      periods: 20            # no state_estimate for 20 periods -> controlled landing
      cut_periods: 200       # ... for 200 periods -> coil off
    misses:                  # persistent misses (periods whose sample got no estimate: held)
      window: 0.1            # s
      fraction: 0.5          # half the periods of the window missed -> controlled landing
    diagnostics_period: 0.5  # s, /diagnostics: mode, law, fault reasons (failed lift-off, resting ball, ...)
    status_decimation: 10    # controller_status every 10th estimate (and on every mode change)
    # Conveyance (maglev_control.conveyor.ConveyorConfig), wired to controller/move.
    conveyor:
      speed_limit: 0.5
      travel_y_min: -0.3
      travel_y_max: 0.3
      travel_z_min: -0.3
      travel_z_max: 0.3
      settle_time: 2.5
      swing_window_start: 0.5
      swing_window_end: 2.5
      servo_mode: 2dof
      servo_q: [50.0, 50.0, 200.0]
      servo_r: 200.0
      servo_w: 1000.0
      ff_time_constant: 0.0
      abort_swing: 0.01
      # servo integral w = int (r - ys') dt taken from the encoder travel error (true),
      # free of the random walk of the velocity estimate; false: the source's sum of the estimate
      integrate_encoder_travel: true
      # 2-DOF bracket w + F1 (x_r - x_r0) - w0 referenced to rest (x_r0 = 0) rather than to the
      # first estimate, whose noise would stay in the bracket as a position offset
      bracket_from_rest: true
