# The robot's crash-fault announcements while it waits for x_hat_s(t) (topic reconfiguration):
# halt (the live members stop and answer with their progress on the report topic), go (the
# survivors redo from step redo with the network re-designed for them), stop (mission over).

uint8 PHASE_HALT = 0
uint8 PHASE_GO = 1
uint8 PHASE_STOP = 2

uint32 step              # t, the step whose estimate the robot waits for
uint32 eta               # the task in force (>= 1)
uint32 gen               # the generation in force (halt) or decided (go)
uint8 phase              # PHASE_HALT, PHASE_GO or PHASE_STOP
uint32 seq               # the recovery, counted from 1 over the run
uint32 redo              # go: the step the survivors go back to; else 0
int32 reporting          # go: the reporting sensor of the survivors; else 0
int32[] members          # halt: the live members; go: the survivors; stop: empty (ascending)
int32[] dead             # every sensor known to be dead so far (ascending; empty for a probe)
int32[] progress_sensors # go/stop: the members asked (ascending) ...
uint32[] progress_steps  # ... and the first step each has not completed
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
