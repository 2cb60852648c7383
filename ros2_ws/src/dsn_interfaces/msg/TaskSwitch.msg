# The robot's hand-over M_eta = {eta, x_hat_s(t), s_eta} at a task switch (topic task), to every
# sensor of V_eta-1 and V_eta. The only robot-to-sensor traffic of a run without faults.

uint32 step              # t, the step at which task eta-1 was accomplished
uint32 eta               # the new task (>= 2)
int32 reporting          # s_eta, the new network's reporting sensor
int32[] recipients       # ascending sensor ids addressed (V_eta-1 and V_eta)
int32[] members          # ascending survivors of V_eta when some are dead; empty = V_eta itself
float64[] x_hat          # x_hat_s(t) handed over, n values in state units
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
