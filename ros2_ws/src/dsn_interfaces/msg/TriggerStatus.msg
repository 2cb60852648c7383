# The robot's event trigger at step t (topic trigger_status): f(t) = min(h_e + g_e, h_c + g_c),
# compared against the target radius R_eta (SPEC section 3). Distances in the units of D_eta x
# (seed scenario: m).

std_msgs/Header header   # stamp = t * dt (simulated time); frame_id empty
uint32 step              # t (1-based)
uint32 eta               # the task evaluated at t
uint32 eta_next          # the task in force after t (eta + 1 after a switch)
uint32 m                 # local step t - t_{eta-1} of task eta (0 on its first step)
float64 f                # min(h_e + g_e, h_c + g_c); may be +inf (no certificate)
float64 radius           # R_eta, the target radius f is compared against (hit: f <= radius)
float64 h_e              # bound on ||D_eta (x - x_hat_s)||; may be +inf
float64 h_c              # bound on ||D_eta (x - r)||; may be +inf
float64 g_e              # ||D_eta x_hat_s - c_eta||
float64 g_c              # ||D_eta r - c_eta||
float64 hbar_e           # bound on max_i ||x_hat_i - x|| (state units); may be +inf
float64 hbar_c           # bound on ||x - r|| (state units); may be +inf
uint32 dwell             # dwell count after t
bool hit                 # f <= R_eta at t
bool mission_complete    # the last task was accomplished at t
float64[] r              # the reference state r(t), n values in state units
uint32 gen               # configuration generation in force (0 without faults)
int32[] members          # ascending members of the network in force; empty = the task's own
uint32 masks_through     # receipts of every step up to this one were known at this decision
                         # (real time / loss; a step is certified only if it is t - 1); 0 when
                         # the run needs no receipts (lossless lock-step)
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
