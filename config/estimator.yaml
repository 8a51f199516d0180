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
