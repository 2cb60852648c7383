#!/usr/bin/env bash
# Discovery benchmark: discovery time and discovery traffic of one ROS domain for P idle
# participant processes spread over emulated hosts, with simple discovery (multicast) and with
# a Fast DDS discovery server (docs/DEPLOYMENT.md, "Discovery: how far one domain goes").
# Needs root (network namespaces). Options: scripts/bench_discovery.sh --help.
# Ends with one JSON line: {"runs": [...], "hosts": ..., "cores": ..., "load_start": [...], "load_end": [...]}.
set -euo pipefail

# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "${REPO_ROOT}"
if [[ ! -x "${PY}" || ! -x "${VENV}/bin/fast-discovery-server" ]]; then bash scripts/setup.sh; fi
printf '[bench] load: %s (1/5/15 min) on %s cores\n' "$(cut -d' ' -f1-3 /proc/loadavg)" "$(nproc)"
exec "${PY}" scripts/bench_discovery.py "$@"
