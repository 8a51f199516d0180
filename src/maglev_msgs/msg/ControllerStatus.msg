# Controller state, published by `controller` on `controller_status` (every sample, or decimated).
std_msgs/Header header
uint64 seq                      # seq of the last sample handled
uint8 mode                      # MODE_* below
string mode_name
string levitation_law           # "lqg", "lqi", ...
string servo_law                # "two_dof", "optimal", "integral", "none"
bool move_active
uint32 move_id
float64[2] tracking_error       # m, slider reference minus slider position [y, z]
float64[2] slider_reference     # m, slider position reference [y, z]
float64 gap_reference           # m, present x reference (lift-off/landing ramp)
bool voltage_saturated
bool current_limited
bool integrator_clamped
string[] faults                 # active faults, human readable
uint64 late_estimates           # periods whose sample got no estimate (missed: the rig held the last command)
uint8 MODE_IDLE = 0             # coil off, ball on the support
uint8 MODE_LIFTOFF = 1          # smooth reference from the support to the nominal gap
uint8 MODE_LEVITATE = 2
uint8 MODE_LANDING = 3          # smooth reference down to the support, then IDLE
uint8 MODE_ESTOP = 4            # coil off immediately; needs reset
uint8 MODE_FAULT = 5            # fault seen; landing done or coil off; needs reset
