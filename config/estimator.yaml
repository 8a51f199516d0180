# Parameters of the estimator node (ros__parameters form, loadable with
# --ros-args --params-file). First version: the Kalman design weights; the
# node owner adds the remaining parameters. Floats keep a dot so that ROS
# types them as double / double arrays.
/**:
  ros__parameters:
    # Estimator period (s): docs/architecture.md, default 1 kHz.
    loop_period: 0.001
    # Plant parameter file; "" = the installed share/maglev_model/config/plant.yaml.
    plant_file: ""
    # Hall rows of C_p: nonlinear_linearised ((3.23) at I_eq) | per_sensor ((6.1), Table 6.1).
    hall_model: nonlinear_linearised
    kalman:
      # Process-noise intensity Q_k = diag(...) on [x, x_dot, y, y_dot, z, z_dot, i, ys_dot, zs_dot],
      # noise entering every state (G = I); Table 4.1 (q_x = 1e-3, q_v = 1, q_i = 100, Sec. 4.3).
      q_diag: [1.0e-3, 1.0, 1.0e-3, 1.0, 1.0e-3, 1.0, 100.0, 100.0, 100.0]
      # Measurement-noise covariance R_k = 5e-6 I7 on [i, h1, h2, h3, h4, ys_dot, zs_dot],
      # Table 4.1 / (4.23) (the source prints 5 then 7 ones; C_p has 7 rows).
      r_diag: [5.0e-6, 5.0e-6, 5.0e-6, 5.0e-6, 5.0e-6, 5.0e-6, 5.0e-6]
      # Discretisation of Q_k for the discrete filter: van_loan (exact) | euler (Q_k dt).
      # R_k is used as the per-sample covariance (it is the measured sample covariance, Sec. 4.3).
      q_discretisation: van_loan
    # --- estimator node (maglev_estimator.estimator_node; every entry is a declared parameter) ---
    # Weights in use: source = kalman.* above (Table 4.1) | accurate = kalman_accurate.* below.
    weights_profile: source
    kalman_accurate:
      # Accuracy profile (docs/estimator.md): the ball as a mass under small force noise
      # instead of a position random walk (q_x = 1e-9 only keeps the DARE regular),
      # q_v = 3e-4 vertical, 1e-3 horizontal; q_i = 10 keeps the current mostly measured
      # (peak input sensitivity 1.19, as with Table 4.1's q_i = 100); slider q_s = 1e-4.
      # Predicted 1-sigma at 1 kHz: 14.5 um x, 15.6 um y/z (source: 30.7 / 33.0 um).
      q_diag: [1.0e-9, 3.0e-4, 1.0e-9, 1.0e-3, 1.0e-9, 1.0e-3, 10.0, 1.0e-4, 1.0e-4]
      r_diag: [5.0e-6, 5.0e-6, 5.0e-6, 5.0e-6, 5.0e-6, 5.0e-6, 5.0e-6]
    # Steady voltages H11..H14: plant = hall.H1 of plant_file (what estimator/calibrate writes)
    # | model ((3.21), the simulator's (3.16) sensors) | table_3_3 | table_6_2 | table_6_3.
    hall_steady: plant
    # Innovation against C_p (linear, the source) or the non-linear Hall model (3.16)
    # evaluated at the prior (nonlinear: same gain, better at mm excursions).
    output_model: linear
    # Steady-state gain (true) or covariance propagated every sample (false).
    steady_state: true
    # The steady-state linear filter's per-sample products as one compiled (numba) call
    # (false: numpy, the same equations); at run time too.
    compiled: true
    # After a raw-sensor fault, drop that channel (precomputed reduced gain) and go on.
    isolate_faulty_sensor: true
    augmented:
      # Hall-bias (4) and coil-voltage disturbance (1) random-walk states: a slow Hall drift
      # is estimated instead of read as a displacement (docs/estimator.md: observability).
      enabled: false
      q_bias: 1.0e-8      # V^2/s, Hall-bias random walk (bias modes tau ~ 90 s)
      q_voltage: 1.0e-3   # V^2/s, coil-voltage disturbance (resistance drift -dR i)
    nis:
      # NIS_k against chi2.isf(alpha, 7); invalid after >= count exceedances in the window.
      # False-alarm bound over 10 min at 1 kHz: 600000 * binom.sf(9, 40, 1e-3) = 5e-16.
      alpha: 1.0e-3
      window: 0.04        # s
      count: 10
      recover: 0.1        # s without exceedance before valid again
    sensors:
      # the A/D ranges (+-10 V of h, +-10 A) are the rig's scales: plant_file's `scales`
      range_tol: 1.0e-3              # V or A: at the limit
      zero_tol_hall: 0.01            # V: open circuit (a powered Hall reads >= ~50 mV)
      zero_tol_current: 0.01         # A: open circuit
      current_expected_min: 0.2      # A: judge the current channel only while driven
      stuck_tol: 0.0                 # V or A: "no change"
      stuck_time: 0.01               # s (0 disables: noise-free simulation)
      saturated_time: 0.003          # s
      disconnected_time: 0.005       # s
    sample_timeout: 0.05             # s without raw_sample -> FAULT_TIMEOUT on /diagnostics
    diagnostics_period: 0.5          # s
    support_calibration:
      # Each Hall sensor's gain (a_n i + b_n) fitted while the ball rests on the support
      # (coil off, then the lift-off's pre-charge); the gap is then read through the fitted
      # model, so that an error of a, b (and a common one of p, s) does not move the held gap
      # (maglev_estimator/support.py, docs/robustness.md). Before the first fit, and for a
      # run that starts levitating: h - H1 of hall_steady, as without it.
      enabled: true
      support_x: 1.5e-3              # m, = the controller's and the simulator's support_x
      current_fraction: 0.75         # of the design lift-off current at the support: the session's end
      off_current: 0.02              # A: the coil counts as off
      settle_time: 0.05              # s coil off before a session (the ball falls 1.5 mm in 17 ms)
      min_off_samples: 20
      min_current_fraction: 0.4      # of the lift-off current, reached before a fit
      gain_tolerance: 0.25           # beyond it a sensor keeps H1n (a faulty or misplaced sensor)
    calibration:
      max_duration: 600.0            # s
      max_std: 0.02                  # V, refuse to write when the ball is not steady
