#!/usr/bin/env bash
# Benchmark the distributed system on the seed scenario (or --scenario FILE):
#   1. in-process: every node in one process (one Context, one EventsExecutor) -> steps/s,
#      the best of 3 runs (all three are printed)
#   2. multi-process: scripts/launch.sh (one OS process per node; --group network|N: the
#      sensors grouped, as launch.sh --group) -> steps/s during the mission, and the wall time
#      including process start-up and discovery
#   3. one-way latency between two node processes (ping-pong, the contract's QoS)
#   4. floor ratio = achieved multi-process step time / ((L + 3) sequential hops x latency)
# Ends with one JSON line:
#   {"inprocess_steps_per_s": ..., "multiprocess_steps_per_s": ..., "multiprocess_wall_s": ...,
#    "latency_us": ..., "floor_ratio": ...}
# Targets (checked here, never by timed test assertions): in-process >= 1000 steps/s;
# multi-process >= 150 steps/s and <= 15 s wall.
set -euo pipefail

# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "${REPO_ROOT}"

SCENARIO='scenarios/paper.yaml'
OUT='out/bench_ros'
GROUP='node'
while (($#)); do
  case "$1" in
    --scenario) SCENARIO="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --group) GROUP="${2:-}"; shift 2 || shift ;;
    *) printf 'bench_ros.sh: error: unknown argument %s (usage: bench_ros.sh [--scenario FILE] [--out DIR] [--group node|network|N])\n' "$1" >&2; exit 2 ;;
  esac
done
[[ "${GROUP}" =~ ^(node|network|[1-9][0-9]*)$ ]] ||
  { printf 'bench_ros.sh: error: --group must be node, network or a number >= 1, got %s\n' "'${GROUP}'" >&2; exit 2; }
log() { printf '[bench] %s\n' "$*"; }
if [[ ! -x "${PY}" || ! -x "${VENV}/bin/recorder_node" ]]; then bash scripts/setup.sh; fi
mkdir -p "${OUT}"

HOLDER=''
cleanup() { if [[ -n "${HOLDER}" ]]; then kill "${HOLDER}" 2>/dev/null || true; wait "${HOLDER}" 2>/dev/null || true; fi; }
trap cleanup EXIT
# A private domain for the in-process and latency parts (launch.sh reserves its own).
"${PY}" scripts/hold_domain.py >"${OUT}/.domain" &
HOLDER=$!
for _ in $(seq 100); do [[ -s "${OUT}/.domain" ]] && break; sleep 0.05; done
ROS_DOMAIN_ID="$(head -n1 "${OUT}/.domain")"
export ROS_DOMAIN_ID

log "load: $(cut -d' ' -f1-3 /proc/loadavg) (1/5/15 min) on $(nproc) cores"
# Best of INPROC_RUNS: on this shared VM noise only ever slows a run down (the same code
# scatters by up to 1.5x within minutes), as bench_core.sh takes the best of 3 too. Start it
# on an idle machine: after a minute or two of load this VM runs ~25 % slower (measured:
# docs/PERFORMANCE.md), so back-to-back benchmarks read low.
INPROC_RUNS=3
log "in-process runs of ${SCENARIO} (executor ${DSN_EXECUTOR:-events}), best of ${INPROC_RUNS}"
INPROC_ALL=()
for _ in $(seq "${INPROC_RUNS}"); do
  run="$("${PY}" scripts/bench_ros.py inprocess "${SCENARIO}" | tail -n1)"
  log "  ${run}"
  INPROC_ALL+=("${run}")
done
INPROC="$("${PY}" -c 'import json, sys
runs = [json.loads(a) for a in sys.argv[1:]]
best = max(runs, key=lambda r: r["steps_per_s"])
best["all_steps_per_s"] = [round(r["steps_per_s"], 1) for r in runs]
print(json.dumps(best))' "${INPROC_ALL[@]}")"

# --no-record: the benchmark measures the protocol; recording the bag (launch.sh's default)
# adds one more delivery of every message (see README, Recording and replay).
log "multi-process run: scripts/launch.sh --scenario ${SCENARIO} --out ${OUT}/launch --no-record --group ${GROUP}"
t0="$(date +%s.%N)"
bash scripts/launch.sh --scenario "${SCENARIO}" --out "${OUT}/launch" --timeout 300 --no-record \
  --group "${GROUP}" |
  sed 's/^/[bench]   /'
t1="$(date +%s.%N)"
LAUNCH_TOTAL="$(awk -v a="${t0}" -v b="${t1}" 'BEGIN { printf "%.2f", b - a }')"

log 'one-way latency between two processes (and within one process, for reference)'
LAT_MP="$("${PY}" scripts/bench_ros.py latency | tail -n1)"
LAT_IP="$("${PY}" scripts/bench_ros.py latency --inprocess | tail -n1)"
log "  between processes: ${LAT_MP}"
log "  within a process:  ${LAT_IP}"

"${PY}" - "${INPROC}" "${OUT}/launch/summary.json" "${LAT_MP}" "${LAT_IP}" "${SCENARIO}" \
  "${LAUNCH_TOTAL}" <<'PYEOF'
import json
import sys

from dsn_core.scenario import load_scenario

inproc = json.loads(sys.argv[1])
summ = json.load(open(sys.argv[2], encoding='utf-8'))
lat_mp = json.loads(sys.argv[3])
lat_ip = json.loads(sys.argv[4])
sc = load_scenario(sys.argv[5])
launch_total = float(sys.argv[6])
steps = summ['steps']
mp_sps = steps / summ['mission_wall_seconds']
# Mean hops per step over the run: L of the task in force + 3 (report, control, measurement).
bounds = summ['switch_times']
hops = 0.0
prev = 0
for k, t in enumerate(bounds):
    hops += (t - prev) * (sc.task(k + 1).network.L + 3)
    prev = t
hops += (steps - prev) * (sc.task(len(bounds) if bounds else 1).network.L + 3)
hops_per_step = hops / steps
lat = lat_mp['one_way_us']
floor_step_us = hops_per_step * lat
ratio = (1e6 / mp_sps) / floor_step_us
print(f'[bench] in-process: {inproc["steps_per_s"]:.0f} steps/s, the best of '
      f'{inproc["all_steps_per_s"]} ({inproc["steps"]} steps, target >= 1000)')
print(f'[bench] multi-process: {mp_sps:.0f} steps/s during the mission (target >= 150), '
      f'{summ["wall_seconds"]:.2f} s wall from launch to recorded run incl. start-up and '
      f'discovery (target <= 15), {launch_total:.2f} s for launch.sh incl. shutdown')
print(f'[bench] latency one-way: {lat:.0f} us between processes, '
      f'{lat_ip["one_way_us"]:.0f} us within a process')
print(f'[bench] floor: {hops_per_step:.2f} sequential hops/step x {lat:.0f} us = '
      f'{floor_step_us:.0f} us/step; achieved {1e6 / mp_sps:.0f} us/step; ratio {ratio:.2f}')
print(json.dumps({'inprocess_steps_per_s': round(inproc['steps_per_s'], 1),
                  'multiprocess_steps_per_s': round(mp_sps, 1),
                  'multiprocess_wall_s': round(summ['wall_seconds'], 2),
                  'latency_us': round(lat, 1), 'floor_ratio': round(ratio, 2)}))
PYEOF
