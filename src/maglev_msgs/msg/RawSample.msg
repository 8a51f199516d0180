# One raw sample of the rig's sensors, as the board (or the simulator) took it.
# Published by `sim` or `driver` on `raw_sample`. SI units; thesis frame (SPEC §2):
# x down from the nominal levitation point, y/z horizontal, slider axes ys/zs.
std_msgs/Header header          # stamp: sample time t_k; frame_id: "magnet"
uint64 seq                      # sample index k (monotonic from 0 after reset)
float64 period                  # s, sampling period dt of this stream
float64 current                 # A, coil current i (absolute, from the shunt)
float64[4] hall                 # V, Hall voltages h1..h4 (absolute)
float64[2] slider_position      # m, [ys, zs] from the encoders
float64[2] slider_velocity      # m/s, [ys_dot, zs_dot] from encoder count differences (2.1)
float64 coil_voltage            # V, coil voltage applied over [t_k, t_k+dt) (absolute)
float64[2] slider_command       # m/s, slider velocity commands applied over [t_k, t_k+dt)
bool enabled                    # the power stage is enabled (false: safe output)
uint32 flags                    # board/sim status bits, see below
uint32 FLAG_SATURATED_ADC = 1   # an ADC channel is at its range limit
uint32 FLAG_POLE_CONTACT = 2    # (sim only) the ball touches the pole face
uint32 FLAG_ON_SUPPORT = 4      # (sim only) the ball rests on the landing support
uint32 FLAG_LINK_LOSS = 8       # (driver) the board reported a command time-out
uint32 FLAG_LATE_COMMAND = 16   # no command answered the previous sample in time
