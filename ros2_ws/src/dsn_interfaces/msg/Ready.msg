# Start-up barrier, first half (topic ready): node `sender` has matched every endpoint it needs.

int32 sender             # a sensor id, -2 (the plant) or -3 (the recorder)
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
