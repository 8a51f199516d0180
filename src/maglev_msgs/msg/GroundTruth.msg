# The simulator's true state at a sample tick (same seq as the RawSample).
std_msgs/Header header
uint64 seq
float64[11] state               # [x, x_dot, y, y_dot, z, z_dot, i (absolute A), ys, ys_dot, zs, zs_dot]
float64[3] disturbance_force    # N, external force on the ball [x, y, z] at this tick
float64[4] hall_drift           # V, thermal drift currently added to h1..h4
float64 resistance              # ohm, present coil resistance
bool pole_contact               # ball stuck to the pole face (fault)
bool on_support                 # ball resting on the landing support
