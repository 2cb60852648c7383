# Start-up barrier, second half (topic start): the robot heard ready from every node; step 1 begins.

uint32 nodes             # nodes at the barrier, the robot included
uint8[32] auth_tag       # HMAC-SHA256 of the frame (all zeros when authentication is off)
