# I/O board settings, as the board emulator (maglev_sim.board_emulator) uses them.
# On the real rig these are the board's firmware settings; docs/board_protocol.md
# describes the link. The converter, amplifier and encoder scales are the `scales`
# section of the plant file (simulation.plant_file), which the driver reads too.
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
simulation:
  plant_file: ""              # "" = the installed config/plant.yaml (the simulated rig and its scales)
  seed: 0
  initial: support            # support: ball resting on the support; levitating: start at equilibrium
