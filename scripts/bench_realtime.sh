#!/usr/bin/env bash
# Real-time benchmark: the highest rate (a multiple of the scenario's own, the seed's 100 Hz
# = 1) at which >= 99 % of the steps meet every deadline, multi-process, recorded
# (scripts/launch.sh --realtime --rate R). Options: scripts/bench_realtime.sh --help.
# Ends with one JSON line: {"max_rate": ..., "target": 0.99, "runs": [...], ...}.
set -euo pipefail

# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "${REPO_ROOT}"
if [[ ! -x "${PY}" || ! -x "${VENV}/bin/recorder_node" ]]; then bash scripts/setup.sh; fi
printf '[bench] load: %s (1/5/15 min) on %s cores\n' "$(cut -d' ' -f1-3 /proc/loadavg)" "$(nproc)"
exec "${PY}" scripts/bench_realtime.py "$@"
