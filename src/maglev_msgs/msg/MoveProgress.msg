# Progress of one conveyance move, published by `controller` on `move_progress`.
std_msgs/Header header
uint32 move_id
uint8 state                     # STATE_* below
float64 fraction                # 0..1 of the planned duration
float64[2] position_error       # m, reference minus slider position [y, z]
float64[2] residual_swing       # m, ball swing relative to the magnet [y, z] (after DONE: over the settle window)
float64 time_left               # s, to the planned end
string message
uint8 STATE_RUNNING = 0
uint8 STATE_DONE = 1
uint8 STATE_CANCELLED = 2       # stopped smoothly on request
uint8 STATE_ABORTED = 3         # stopped because levitation ended or a fault
