#!/usr/bin/env bash
# Benchmark the ROS-free core (vectorised Monte Carlo vs reference loop) on the seed scenario.
# Prints its numbers and ends with one JSON line. Extra arguments go to scripts/bench_core.py.
# Targets (2-core machine): vectorised 100 runs <= 0.2 s, and >= 100x the reference loop
# (issue 13 part 3; docs/PERFORMANCE.md says how far the engine is from them).
set -euo pipefail
# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "${REPO_ROOT}"
bash scripts/setup.sh
echo '+ python scripts/bench_core.py' "$@"
exec "${PY}" scripts/bench_core.py "$@"
