# The plant's true state x(t) (topic ground_truth; simulation only, never used by an estimator).

std_msgs/Header header   # stamp = t * dt (simulated time); frame_id empty
uint32 step              # t (1-based)
float64[] x              # x(t), n values in state units
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
