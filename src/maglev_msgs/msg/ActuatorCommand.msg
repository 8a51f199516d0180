# Command answering one raw sample. Published by `controller` on `actuator_command`.
# It is latched at the next sample tick and held for one period (docs/architecture.md).
std_msgs/Header header          # stamp: stamp of the sample it answers
uint64 seq                      # seq of the RawSample this command answers
float64 coil_voltage            # V, absolute coil voltage E1 + e
float64[2] slider_velocity      # m/s, [uy, uz] slider velocity commands
bool enable                     # false: power stage to its safe output
