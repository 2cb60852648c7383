# y_i(t) = C_i x(t) + v_i(t): the plant's measurement for one sensor (topic sensor_<i>/measurement).
# Sender: the plant.

std_msgs/Header header   # stamp = t * dt (simulated time); frame_id empty
uint32 step              # t, the step the measurement belongs to (1-based)
uint32 epoch             # the task eta the robot decided for step t (>= 1)
int32 sensor             # the addressed sensor id i
float64[] y              # y_i(t), M_i values in the scenario's units (seed scenario: m)
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
