# The plant's timing of step t of a real-time run (topic timing; not published in lock-step).
# Times in seconds after the release of step 1 (monotonic clock of the plant's host).

uint32 step              # t (1-based)
float64 scheduled        # the tick of step t: one wall step dt / rate after the previous tick,
                         # or after the previous release if that step was late
float64 control_in       # when control(t) arrived
float64 release          # when y(t) went out: max(scheduled, control_in); the plant holds x(t)
                         # until control(t) is in (it never applies another control)
bool control_late        # control(t) arrived after its tick (counted; the step is late)
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
