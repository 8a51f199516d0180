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
