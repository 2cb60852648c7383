# x_hat_i(t): sensor i's estimate at the start of step t (topic sensor_<i>/estimate).

std_msgs/Header header   # stamp = t * dt (simulated time); frame_id empty
uint32 step              # t (1-based)
int32 sender             # the sensor id i
uint32 epoch             # the task eta the sender has in force
uint32 gen               # configuration generation (0 without faults)
float64[] x_hat          # x_hat_i(t), n values in state units
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
