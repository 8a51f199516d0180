# I/O board settings, as the board emulator (maglev_sim.board_emulator) uses them.
# On the real rig these are the board's firmware settings; docs/board_protocol.md
# describes the link. The converter and amplifier values must match the
# driver's `scales.*` parameters in config/driver.yaml (a test checks it).
network:
  address: 127.0.0.1          # the board's UDP endpoint (commands are received here)
  port: 47002
  driver_address: 127.0.0.1   # samples are sent here; commands from any other source are rejected
  driver_port: 47001
timing:
  period: 1.0e-3              # s, sampling period on the board's own clock (architecture.md: 1 kHz)
  command_timeout: 0.05       # s without a valid command -> safe output, tripped until re-enable (issue #7)
  mode: realtime              # realtime: paced by a thread; lockstep: each tick waits for its answer
  lockstep_wait: 0.5          # s (wall clock), lockstep: longest wait for the answer to one sample
safe_output:
  coil_voltage: 0.0           # V, coil output when disabled or tripped (0 V: the ball lands)
converters:                   # signed 16-bit codes: code c means c * full_scale / 32768 volts
  shunt_adc_full_scale: 10.0  # V, current channel input range +-10 V, 16 bit (DS1104): +-10 A
  hall_adc_full_scale: 10.0   # V, Hall channels +-10 V, 16 bit
  dac_full_scale: 10.0        # V, coil and slider speed outputs +-10 V
rig:                          # the rig's analog chain (SPEC section 1, 10; thesis (2.1), (2.2))
  shunt_resistance: 0.1       # ohm
  shunt_amp_gain: 10.0        # V/V, AD524 differential amplifier
  hall_adc_gain: 1.0          # V/V, A/D volts per volt of h: h of (3.16), Table 3.3 (~1.25 V) is the value
                              #   after the x10 AD524 amplifier (x10 of it would exceed +-10 V); as maglev_sim.options
  coil_amp_gain: 1.0          # V/V, drive circuit: coil voltage per DAC volt (assumed unity: the thesis applies e directly)
  encoder_cpr: 2048           # pulse/rev
  screw_lead: 6.0e-3          # m/rev
  speed_rpm_per_volt: 500.0   # rpm/V, servo driver speed input: 20 V per m/s, 0.225 m/s -> 4.5 V
simulation:
  plant_file: ""              # "" = the installed config/plant.yaml
  seed: 0
  initial: support            # support: ball resting on the support; levitating: start at equilibrium
