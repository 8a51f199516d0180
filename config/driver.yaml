# Parameters of the `driver` node (maglev_driver.driver_node); mirrors
# maglev_driver.config.PARAMETERS (a test checks names, types and defaults).
# Load with: driver --ros-args --params-file config/driver.yaml
/**:
  ros__parameters:
    # network: the only socket the driver opens, and the only peer it accepts
    bind_address: "127.0.0.1"       # read-only
    bind_port: 47001                # read-only
    board_address: "127.0.0.1"      # read-only; datagrams from any other address/port are dropped
    board_port: 47002               # read-only
    # link supervision
    period: 1.0e-3                  # s, expected board sampling period
    link_timeout: 0.02              # s without a valid sample: link lost
    late_tolerance: 5.0e-4          # s above the fastest arrival: late (published, counted)
    stale_age: 0.01                 # s above the fastest arrival: stale (dropped)
    receive_spin: 0.2               # read-only: poll the socket from this fraction of a period before a sample is due to as long after
    reorder_window: 64              # older seq within this many: out-of-order; further back: board restart
    # the rig's converter, amplifier and encoder scales: the `scales` section of this
    # plant file (the one place of them; the simulator and the board emulator read it too)
    plant_file: ""                  # read-only; "" = installed share/maglev_model/config/plant.yaml
    # calibration: value = gain * nominal + offset (can be changed while running)
    calibration:
      current_gain: 1.0
      current_offset: 0.0                       # A
      hall_gain: [1.0, 1.0, 1.0, 1.0]
      hall_offset: [0.0, 0.0, 0.0, 0.0]         # V
      slider_position_offset: [0.0, 0.0]        # m
    # command limits
    limits:
      coil_voltage_min: -10.0       # V
      coil_voltage_max: 10.0        # V
      slider_speed_max: 0.45        # m/s
    reenable_on_enable_edge: false  # true: an enable false->true edge also re-enables a tripped board
    reenable_attempts: 20
    diagnostics_period: 1.0         # s, read-only
    log_interval: 1.0               # s
    frame_id: "magnet"
