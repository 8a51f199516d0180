# Observer output answering one raw sample (same seq). Published by `estimator`.
# The state is the filtered (a posteriori) estimate x_k|k, as deviations from
# the equilibrium, in the thesis frame (SPEC §2).
std_msgs/Header header          # stamp: stamp of the sample
uint64 seq                      # seq of the RawSample
float64[9] state                # [x m, x_dot m/s, y m, y_dot m/s, z m, z_dot m/s, i A, ys_dot m/s, zs_dot m/s]
float64[9] state_std            # 1-sigma of each state from the filter covariance (same units)
float64 current                 # A, absolute measured coil current (for LQI)
float64[2] slider_position      # m, [ys, zs] passed through from the sample
float64[4] hall_bias            # V, estimated Hall offsets (augmented observer; else 0)
float64 resistance_drift        # ohm, estimated coil resistance change (augmented; else 0)
float64 nis                     # normalised innovation squared of this sample
float64 nis_threshold           # chi-square threshold in use
bool valid                      # false: estimate must not be used for control
uint8 fault                     # FAULT_* below (first detected)
string fault_detail             # human-readable cause, "" when none
uint8 FAULT_NONE = 0
uint8 FAULT_INNOVATION = 1      # sustained NIS excess, cause not isolated
uint8 FAULT_STUCK = 2           # a sensor stopped changing
uint8 FAULT_SATURATED = 3       # a sensor at its range limit
uint8 FAULT_DISCONNECTED = 4    # a sensor reads its open-circuit value (~0)
uint8 FAULT_TIMEOUT = 5         # samples stopped arriving
uint8 FAULT_SAFE_OUTPUT = 6     # the rig's command watchdog tripped (FLAG_LINK_LOSS): coil not driven
