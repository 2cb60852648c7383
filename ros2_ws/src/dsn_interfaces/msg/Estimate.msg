# x_hat_i(t): sensor i's estimate at the start of step t (topic sensor_<i>/estimate).

std_msgs/Header header   # stamp = t * dt (simulated time); frame_id empty
uint32 step              # t (1-based)
int32 sender             # the sensor id i
uint32 epoch             # the task eta the sender has in force
uint32 gen               # configuration generation (0 without faults)
float64[] x_hat          # x_hat_i(t), n values in state units
uint64[] receipts        # masks of the L consensus rounds of step t-1 that gave x_hat_i(t): bit k
                         # of round l's mask = the k-th neighbour's value (ascending id) arrived
                         # in time (docs/PROTOCOL.md, real time); empty in lossless lock-step
uint32 late              # neighbour values that arrived after their round had closed, since
                         # the previous estimate (dropped, never used)
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
