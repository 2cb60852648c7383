"""Reserve a free ROS_DOMAIN_ID for the calling shell script and hold it while it runs.

Prints the id on the first line, then keeps the reservation (domain_coordinator's socket) until
its parent process (the script that started it in the background) has exited. Used by
scripts/launch.sh and scripts/bench_ros.sh.
"""

from __future__ import annotations

import os
import time

import domain_coordinator

parent = os.getppid()
with domain_coordinator.domain_id() as d:
    print(d, flush=True)
    while os.getppid() == parent:
        time.sleep(0.5)
