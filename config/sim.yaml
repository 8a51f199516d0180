# Parameters of the sim node (maglev_sim/sim_node.py), ros__parameters form:
#   ros2 run maglev_sim sim --ros-args --params-file config/sim.yaml
# The same names are the fields of maglev_sim.options.SimOptions (offline engine)
# and maglev_sim.node_config.NODE_PARAMS; every value here is the default there
# (test/maglev_sim/test_options.py keeps them equal). SI units. Values marked
# 'assumption' are not given by the source (SPEC.md); change them here.
# support_x is also read by the controller (lift-off/landing reference).
# Floats keep a dot and a signed exponent (YAML 1.1 reads 1e-3 as a string).
/**:
  ros__parameters:

    # --- node ---
    # plant parameter file; '' = the installed share/maglev_model/config/plant.yaml
    # (read-only)
    plant_file: ""
    # lockstep: advance one period when the command answering the last sample has arrived (or
    # after command_timeout), publish /clock; realtime: a timing thread paces the periods on
    # the wall clock (one of: lockstep, realtime) (read-only)
    mode: "lockstep"
    # sampling and control period dt (docs/architecture.md) [s] (range 0.0001 .. 0.1)
    # (read-only)
    period: 0.001
    # seed of the measurement noise; used at start and at every sim/reset (range 0 ..
    # 2147483647)
    seed: 0
    # initial condition at start and at sim/reset: 'support' (ball resting on the support,
    # coil off) or 'levitating' (equilibrium, e = E1 latched) (one of: support, levitating)
    initial: "support"
    # lockstep: wall-clock wait for the command answering a sample; after it the last command
    # is held and a missing command counted [s] (range 0.001 .. 60.0)
    command_timeout: 0.5
    # lockstep: wait at most this long for a raw_sample subscriber and an actuator_command
    # publisher before sample 0 (0 = do not wait) [s] (range 0.0 .. 600.0)
    startup_timeout: 10.0
    # realtime: sleep until this long before each deadline, then spin to it [s] (range 0.0 ..
    # 0.01)
    spin_margin: 0.0002
    # realtime: Python's cyclic garbage collector runs only in the rest of a period whose work
    # is done (false: automatic, at any allocation, also inside the sample -> command chain)
    # (read-only)
    gc_in_slack: true
    # publish ground_truth every n-th sample (range 1 .. 100000)
    truth_decimation: 1
    # lockstep: at most this many periods per wall second (0 = as fast as the graph goes); a
    # recorder of every sample keeps up only so fast [1/s] (range 0.0 .. 1000000.0)
    lockstep_max_rate: 0.0
    # period of /diagnostics in sim time [s] (range 0.01 .. 60.0)
    diagnostics_period: 1.0
    # frame_id of the sample headers (read-only)
    frame_id: "magnet"

    # --- command link (maglev_sim/command_link.py): the board's command watchdog, link faults ---
    # command watchdog, like the board's command time-out (docs/board_protocol.md 5): a held
    # command covers at most this many consecutive periods without a command (controller dead
    # or late, sample lost; in lockstep each command_timeout step); at the next such tick the
    # coil goes to the safe output (0 V: the ball drops onto the support) and the sliders stop,
    # latched until sim/reenable or sim/reset (FLAG_LINK_LOSS, enabled false) [periods] (range
    # 1 .. 1000000); 20 periods at 1 kHz: held 50, a last command only 0.3 V above E1 reaches
    # the pole face (test_sim_faults; the board emulator's 50 ms default is longer)
    command_watchdog_periods: 20
    # fault injection: probability that a raw sample is not published (seeded by seed, its
    # own stream); no one answers it, so the command is held over that period
    # (FLAG_LATE_COMMAND on the next sample), as a board does with a lost packet (range 0.0 ..
    # 1.0; service-settable: ros2 param set /sim sample_loss_fraction 0.05)
    sample_loss_fraction: 0.0
    # fault injection: probability that an arriving command misses its tick: the previous
    # command is held over that period (FLAG_LATE_COMMAND) and the late one is latched one
    # period late, unless a newer one arrived (seeded by seed) (range 0.0 .. 1.0)
    late_command_fraction: 0.0

    # --- integration (SPEC section 3: fixed-step RK4, the thesis' Ts = 0.1 ms) ---
    # internal integration step of the fixed-step RK4 (the thesis' Ts); the control period is
    # split into round(dt/internal_step) equal substeps [s] (range 1.0e-06 .. 0.001)
    internal_step: 0.0001
    # integrate with the compiled (numba) kernel; false runs the same algorithm in plain
    # Python on maglev_model's own derivative and Hall functions (slow, for checking)
    use_numba: true

    # --- mechanics beyond the linear model ---
    # landing support position below the nominal levitation point (x positive down; gap = X1 +
    # support_x); the ball starts resting on it [m] (range 0.0 .. 0.02)
    support_x: 0.0015
    # coefficient of restitution of a landing on the support (0 = the ball stays; assumption)
    # (range 0.0 .. 0.95)
    support_restitution: 0.0
    # horizontal restoring force, maglev_model.MechanicsOptions: 'linear' (2.15) or
    # 'saturating' (linear within +-3 mm, softening beyond; assumption) (one of: linear,
    # saturating)
    horizontal_model: "saturating"
    # length scale of the saturating restoring force (MechanicsOptions; 4.4 % softer at 3 mm;
    # assumption) [m] (range 0.001 .. 1.0)
    saturation_length: 0.01
    # geometric vertical/horizontal coupling (MechanicsOptions; the horizontal stiffness
    # scales with the pull; assumption). Off by default: its size is not in the source, and
    # with it the LQG run without vibration control (Fig. 4.9) loses the ball after the second
    # impulse (2:1 parametric pumping of the swing), which the rig did not (Fig. 4.11)
    magnetic_coupling: false

    # --- actuators ---
    # power stage: 'voltage' applies the coil voltage (the rig, (2.22)); 'current' is an ideal
    # current source holding i = coil_voltage / R (analysis and tests) (one of: voltage,
    # current)
    amplifier_mode: "voltage"
    # amplifier output range [min, max] (assumption: +-15 V linear stage) [V] (range -100.0 ..
    # 100.0)
    coil_voltage_limits: [-15.0, 15.0]
    # amplifier current limit |i| (assumption) [A] (range 0.01 .. 20.0)
    current_limit: 2.0
    # slider speed limit |ys_dot|, |zs_dot| (assumption: SGMJV servo, 6 mm lead) [m/s] (range
    # 0.001 .. 5.0)
    slider_speed_limit: 0.5
    # slider acceleration limit (assumption) [m/s^2] (range 0.01 .. 1000.0)
    slider_accel_limit: 10.0
    # travel of the y slider [min, max] (hard stops; assumption) [m] (range -5.0 .. 5.0)
    slider_travel_y: [-0.3, 0.3]
    # travel of the z slider [min, max] (hard stops; assumption) [m] (range -5.0 .. 5.0)
    slider_travel_z: [-0.3, 0.3]

    # --- sensors: Hall model and white noise (R_k = 5e-6, (4.5)) ---
    # Hall model of the simulated sensors: 'nonlinear' (3.16) or 'per_sensor' (6.1, Table 6.1)
    # (one of: nonlinear, per_sensor)
    hall_model: "nonlinear"
    # steady voltages H11..H14 of the per-sensor model (6.1) (one of: model, table_3_3,
    # table_6_2, table_6_3)
    hall_steady_source: "table_6_3"
    # white measurement noise variance of the current sample (R_k of (4.5)) [A^2] (range 0.0
    # .. 1.0)
    noise_variance_current: 5.0e-06
    # white measurement noise variance of each Hall sample (R_k of (4.5)) [V^2] (range 0.0 ..
    # 1.0)
    noise_variance_hall: 5.0e-06

    # --- sensors: thermal drift (SPEC section 9 gives the shape, not the size: the sizes and time constants are ASSUMPTIONS) ---
    # what drives the first-order thermal states: 'power' (coil loss i^2 R relative to the
    # levitation loss I_eq^2 R) or 'time' (heating from t = 0 as in Fig. 6.1) (one of: power,
    # time)
    thermal_drive: "power"
    # thermal state at reset (0 cold, 1 settled at the levitation loss) (range 0.0 .. 2.0)
    thermal_initial: 0.0
    # settled thermal drift of h1..h4 at the levitation loss (assumption: ~20 K at the pole
    # face, datasheet ~10 mV per 50 K) [V] (range -0.5 .. 0.5)
    hall_drift: [-0.004, -0.003, -0.005, -0.004]
    # time constant of the Hall drift (assumption: fast for 10-20 min, settled by 60 min,
    # Figs. 6.1/6.2) [s] (range 0.001 .. 1000000.0)
    hall_drift_tau: 900.0
    # settled rise of the coil resistance at the levitation loss (assumption: ~17 K copper
    # rise, +6.6 %) [ohm] (range -5.0 .. 5.0)
    resistance_drift: 0.3
    # time constant of the coil resistance drift (assumption) [s] (range 0.001 .. 1000000.0)
    resistance_drift_tau: 900.0

    # --- sensors: slider-motor PWM interference and the anti-alias filter G5 (6.8) ---
    # carrier frequency of the slider motor drives' PWM interference (assumption; above
    # Nyquist, it aliases into the samples) [Hz] (range 1.0 .. 1000000.0)
    pwm_frequency: 12200.0
    # rms sample-to-sample jitter of the PWM carrier frequency (0 = pure tone; > 0 spreads the
    # aliased noise over the band as in Fig. 6.12) [Hz] (range 0.0 .. 100000.0)
    pwm_frequency_jitter: 0.0
    # PWM interference amplitude on each Hall channel at full slider activity (assumption) [V]
    # (range 0.0 .. 10.0)
    pwm_amplitude_hall: 0.01
    # PWM interference amplitude on the current channel at full slider activity (assumption)
    # [A] (range 0.0 .. 10.0)
    pwm_amplitude_current: 0.005
    # slider speed at which the interference of that axis' drive reaches full amplitude (it
    # scales with |speed| below; zero while the slider stands) [m/s] (range 1.0e-06 .. 10.0)
    pwm_full_speed: 0.01
    # analog 4th-order Butterworth low-pass before the A/D, f_c = 5 kHz, G5 of (6.8), on the
    # current and Hall channels (on by default: the rig as rebuilt in Sec. 6.3)
    anti_alias_filter: true

    # --- sensors: A/D converter (DS1104); its range, the amplifier gains and the encoders
    # (2.1) are the rig's scales: the `scales` section of plant_file (driver, board emulator
    # and simulator read the same numbers) ---
    # A/D converter resolution (DS1104) [bit] (range 8 .. 24)
    adc_bits: 16

    # --- sensor fault injection (service-settable: ros2 param set /sim fault_h1 open) ---
    # fault of the current sensor: none, stuck (holds its last value), saturated (reads the
    # A/D limit), open (reads ~0) (one of: none, stuck, saturated, open)
    fault_current: "none"
    # fault of Hall sensor h1 (see fault_current) (one of: none, stuck, saturated, open)
    fault_h1: "none"
    # fault of Hall sensor h2 (see fault_current) (one of: none, stuck, saturated, open)
    fault_h2: "none"
    # fault of Hall sensor h3 (see fault_current) (one of: none, stuck, saturated, open)
    fault_h3: "none"
    # fault of Hall sensor h4 (see fault_current) (one of: none, stuck, saturated, open)
    fault_h4: "none"
