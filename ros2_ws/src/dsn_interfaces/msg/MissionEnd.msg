# The plant's end of the run (topic mission_end).

uint32 step              # the last step run
bool mission_complete    # every task was accomplished
uint32 steps             # rows recorded
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
