#!/usr/bin/env bash
# Benchmark a run over emulated hosts against the same run on one host, in interleaved pairs:
# scripts/launch.sh (one host) and scripts/launch.sh --hosts N, one after the other, PAIRS
# times (the order alternates, so a slow spell of the machine hits both).
#
#   sudo scripts/bench_hosts.sh [--hosts N] [--pairs K] [--discovery multicast|peers|server] [--out DIR]
#
# Per run: steps/s during the mission, start-up (launch to the first step: process start-up,
# discovery and the barrier) and the whole wall time, from each run's summary.json. Prints
# every run, the medians and the ratio hosts / one host per pair, and ends with one JSON line:
#   {"hosts": N, "pairs": K, "one_host": {...medians}, "over_hosts": {...medians},
#    "steps_per_s_ratio": [...per pair], "startup_s_ratio": [...]}
# Needs root (network namespaces). Exit status 2 on bad arguments.
set -euo pipefail

# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "${REPO_ROOT}"

HOSTS=5
PAIRS=3
DISCOVERY=multicast
OUT='out/bench_hosts'
usage_error() {
  printf 'bench_hosts.sh: error: %s (usage: bench_hosts.sh [--hosts N] [--pairs K] [--discovery multicast|peers|server] [--out DIR])\n' "$1" >&2
  exit 2
}
while (($#)); do
  case "$1" in
    --hosts) [[ $# -ge 2 ]] || usage_error '--hosts needs a value'; HOSTS="$2"; shift 2 ;;
    --pairs) [[ $# -ge 2 ]] || usage_error '--pairs needs a value'; PAIRS="$2"; shift 2 ;;
    --discovery) [[ $# -ge 2 ]] || usage_error '--discovery needs a value'; DISCOVERY="$2"; shift 2 ;;
    --out) [[ $# -ge 2 ]] || usage_error '--out needs a value'; OUT="$2"; shift 2 ;;
    -h | --help) awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) usage_error "unknown argument '$1'" ;;
  esac
done
[[ "${HOSTS}" =~ ^[0-9]+$ && "${HOSTS}" -ge 2 ]] || usage_error "--hosts must be an integer >= 2, got '${HOSTS}'"
[[ "${PAIRS}" =~ ^[0-9]+$ && "${PAIRS}" -ge 1 ]] || usage_error "--pairs must be a positive integer, got '${PAIRS}'"
case "${DISCOVERY}" in multicast | peers | server) ;; *) usage_error "--discovery must be multicast, peers or server, got '${DISCOVERY}'" ;; esac
[[ "$(id -u)" == 0 ]] || usage_error 'needs root (emulated hosts are network namespaces)'
if [[ ! -x "${PY}" || ! -x "${VENV}/bin/recorder_node" ]]; then bash scripts/setup.sh; fi
mkdir -p "${OUT}"

run() {  # run KIND INDEX: one launch.sh; prints its summary's path
  local kind="$1" k="$2" dir="${OUT}/${1}_${2}"
  local args=(--out "${dir}" --timeout 300)
  [[ "${kind}" == one_host ]] || args+=(--hosts "${HOSTS}" --discovery "${DISCOVERY}")
  printf '[bench] pair %s: %s\n' "${k}" "${kind}" >&2
  bash scripts/launch.sh "${args[@]}" >"${dir}.log" 2>&1 || { printf '[bench] %s run %s failed (see %s.log)\n' "${kind}" "${k}" "${dir}" >&2; exit 1; }
  echo "${dir}/summary.json"
}

SUMMARIES=()
for k in $(seq "${PAIRS}"); do
  if ((k % 2)); then
    a="$(run one_host "${k}")"; b="$(run over_hosts "${k}")"
  else
    b="$(run over_hosts "${k}")"; a="$(run one_host "${k}")"
  fi
  SUMMARIES+=("${a}" "${b}")
done

"${PY}" - "${HOSTS}" "${PAIRS}" "${SUMMARIES[@]}" <<'EOF'
import json, statistics, sys
hosts, pairs, paths = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3:]
def figures(path):
    s = json.load(open(path))
    assert s['mission_complete'], path
    return {'steps_per_s': s['steps_per_second'], 'wall_s': s['wall_seconds'],
            'startup_s': s['wall_seconds'] - s['mission_wall_seconds']}
runs = [(figures(a), figures(b)) for a, b in zip(paths[::2], paths[1::2])]
for k, (a, b) in enumerate(runs, 1):
    print(f'[bench] pair {k}: one host {a["steps_per_s"]:.1f} steps/s, start-up {a["startup_s"]:.2f} s; '
          f'{hosts} hosts {b["steps_per_s"]:.1f} steps/s, start-up {b["startup_s"]:.2f} s')
med = lambda side, key: round(statistics.median(r[side][key] for r in runs), 3)
out = {'hosts': hosts, 'pairs': pairs,
       'one_host': {k: med(0, k) for k in ('steps_per_s', 'startup_s', 'wall_s')},
       'over_hosts': {k: med(1, k) for k in ('steps_per_s', 'startup_s', 'wall_s')},
       'steps_per_s_ratio': [round(b['steps_per_s'] / a['steps_per_s'], 3) for a, b in runs],
       'startup_s_ratio': [round(b['startup_s'] / a['startup_s'], 3) for a, b in runs]}
print(json.dumps(out))
EOF
