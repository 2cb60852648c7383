# u(t), the robot's control for step t (topic control, to the plant).

std_msgs/Header header   # stamp = t * dt (simulated time); frame_id empty
uint32 step              # t (1-based)
uint32 eta_next          # the task in force for the rest of step t (after a switch at t)
bool mission_complete    # the last task was accomplished at t
float64[] u              # u(t), p values in input units (seed: m/s^2)
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
