# What a sensor sends the robot (topic report): the reporting sensor's estimate x_hat_s(t), or,
# during a crash recovery, a halted sensor's progress answer.

uint32 KIND_ESTIMATE = 0
uint32 KIND_PROGRESS = 1

std_msgs/Header header   # stamp = t * dt (simulated time); frame_id empty
uint32 kind              # KIND_ESTIMATE or KIND_PROGRESS
uint32 step              # estimate: t; progress: the first step the sender has not completed
int32 sender             # the sensor id
uint32 epoch             # the task eta the sender has in force
uint32 gen               # estimate: configuration generation (0 without faults); progress: 0
uint32 seq               # progress: the recovery (halt) answered, >= 1; estimate: 0
float64[] x_hat          # estimate: x_hat_s(t), n values in state units; progress: empty
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
