# x_bar_{i,l}(t): the value sensor i exchanges in consensus round l + 1 of step t
# (topic sensor_<i>/consensus, read by its graph neighbours).

uint32 step              # t (1-based)
uint32 round             # l = 0..L-1 (the value before round l + 1)
int32 sender             # the sensor id i
uint32 epoch             # the task eta the sender has in force
uint32 gen               # configuration generation: crash reconfigurations applied (0 without faults)
float64[] x              # x_bar_{i,l}(t), n values in state units (seed: m, m/s, m, m/s)
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
