#!/usr/bin/env bash
# Run the distributed system: every node as its own OS process on a private ROS_DOMAIN_ID.
#
#   scripts/launch.sh [OPTIONS]
#
# Options [default]:
#   --scenario FILE     the scenario YAML [scenarios/paper.yaml]
#   --seed N            the noise seed, an integer >= 0 [1]
#   --bounds MODE       the trigger's bounds: tight (certified), paper (Algorithm 3 as
#                       published) or oracle (true distance, simulation only) [tight]
#   --out DIR           output directory, created if missing; the files of an earlier run
#                       there are replaced [out/launch]
#   --timeout S         stop the run when the mission has not ended S seconds (wall clock,
#                       start-up included) after the launch [120]
#   --domain-id N       the ROS_DOMAIN_ID, 0..232 [a free one, reserved while the run lasts]
#   --no-record         do not record the run's bag DIR/bag [recorded]
#   --no-auth           do not authenticate the messages (HMAC-SHA256) [authenticated]
#   --crash-at SENSOR:T:L[:hang]
#                       fault injection: that sensor kills itself (or hangs) right after
#                       consensus round L of step T; repeatable [none]
#   --foxglove [PORT]   live view: a Foxglove WebSocket server on TCP port PORT (0: any free
#                       one, see DIR/logs/foxglove.log) serving every topic of the run as
#                       it is (CDR, ros2msg schemas); Foxglove connects to ws://HOST:PORT
#                       [off; PORT 8765 when omitted]
#   --foxglove-host HOST
#                       the address the live view binds to; anything but 127.0.0.1 lets
#                       other machines watch the run, unauthenticated [127.0.0.1]
#   --realtime          real time: the plant releases a step every dt / RATE seconds of
#                       wall clock and the sensors' consensus rounds run against deadlines
#                       (a value that misses its round is not used; docs/PROTOCOL.md) [off:
#                       lock-step, every step waits for every message]
#   --rate RATE         with --realtime: speed as a multiple of the scenario's own rate
#                       (the seed's dt = 0.01 s: RATE 1 = 100 Hz) [1]
#   --loss P            emulated message loss (lock-step or real time): each consensus value
#                       is dropped with probability P, 0 <= P < 1, by the hash of
#                       dsn_core.loss [0]
#   --window K          with --realtime or --loss: the window K (steps) of the robot's bound
#                       for the realised receipt pattern (SPEC 5.6), recorded in the bag so
#                       that replay verify recomputes it [100]
#   --slow SENSOR:SECONDS[:FROM_ROUND]
#                       fault injection: that sensor's consensus values (of the rounds from
#                       FROM_ROUND on; default all) go out SECONDS late (with --realtime its
#                       neighbours miss them); repeatable [none]
#   --hosts N|FILE      spread the run over N emulated hosts (each network's sensors on one,
#                       the robot with the recorder on one, the plant on one; fewer hosts
#                       share, more split networks), or as the YAML FILE places the nodes
#                       (hosts: {HOST: [NODE, ...]}); a host is a network namespace on an
#                       emulated LAN (dsn_system.hosts; needs root); DIR/hosts.json says
#                       which node runs where [off: every node on this host]
#   --discovery MODE    with --hosts: multicast (the LAN forwards multicast; Fast DDS's
#                       simple discovery), peers (the LAN drops multicast; the nodes find
#                       each other through ROS_STATIC_PEERS, every host's address) or server
#                       (the LAN drops multicast; a Fast DDS discovery server runs on the
#                       recorder's host, logs/discovery_server.log, and every node finds the
#                       others through it, ROS_DISCOVERY_SERVER) [multicast]
#   --link-loss HOST:P  with --hosts: drop that share 0 <= P < 1 of the packets on HOST's
#                       link, both ways (tc HTB + a BPF filter); repeatable [none]
#   --key-file FILE     authenticate with the key in FILE (64 hex digits; what every host of
#                       a run across machines must share) instead of a fresh one; copied to
#                       DIR/.auth_key [a fresh per-run key]
#   --only NODES        start only these nodes of the run (comma-separated names as in
#                       nodes.json, e.g. sensor_1,sensor_2): one machine's share of a run
#                       over real machines, each started with the same scenario, seed,
#                       --domain-id and --key-file (docs/DEPLOYMENT.md); where the recorder
#                       is not among them, the script ends when the recorder has left the
#                       ROS graph (dsn_system.follow; exit 0: the run is over, its outcome is
#                       in the recorder machine's summary.json) [every node]
#   --peers ADDRS       the other machines' addresses (comma- or ;-separated) for discovery
#                       without multicast: sets ROS_STATIC_PEERS [unset: multicast]
#   --params FILE       ROS 2 parameter overrides for the nodes: a parameters YAML (node
#                       names such as robot or sensor_3, or /**, mapping to
#                       {ros__parameters: {name: value}}), read after each node's shipped
#                       config/*.yaml; checked first (a node or parameter the run does not
#                       have, one that launch.sh sets from its own options, a value of the
#                       wrong type: one error) and copied to DIR/params.yaml [none]
#   --group node|network|N
#                       the sensors' processes: each sensor node alone (node), the sensors
#                       of each network in one process (network; a node container,
#                       dsn_system.container: each sensor stays its own rclpy node, only the
#                       process is shared) or N per process within a network; per host with
#                       --hosts; a sensor with --crash-at or --slow always runs alone; a
#                       process of several is named sensors_K (DIR/logs/sensors_K.log), and
#                       killing it kills all its sensors [node]
#   --help              print this help and exit (also -h)
#
# Starts the recorder, one sensor_node per sensor used by the scenario's tasks (or per group,
# --group), the robot_node and the plant_node (venv console scripts, each with its package's
# config/*.yaml plus -p overrides), writes DIR/nodes.json (node name -> {pid, host, process})
# once they are up, waits for the mission
# to end, prints a summary, and leaves DIR/summary.json, DIR/trajectory.npz (the simulator's
# format), DIR/cpu.json (CPU seconds per node process, except the recorder, which has exited),
# DIR/logs/<node>.log, DIR/counts/<node>.json (messages each node sent, per topic; merged into
# summary.json as message_counts_sent) and, unless --no-record, DIR/bag/: every topic of the
# run as a rosbag2 bag (MCAP, CDR; finalized at the mission end and on SIGINT/SIGTERM; after a
# SIGKILL of the recorder, `dsn-nav replay repair DIR/bag` rebuilds it), for
# `dsn-nav replay info|analyze|verify|play DIR/bag`.
# Every dsn_nav message is authenticated (HMAC-SHA256 with a fresh per-run key in
# DIR/.auth_key, mode 0600, handed to the nodes as DSN_AUTH_KEY_FILE and kept for `dsn-nav replay verify --key`);
# --no-auth turns that off (docs/RELIABILITY.md, "Bad input and intruders").
#
# Crash faults (docs/RELIABILITY.md): once the run has started, a sensor process that dies is
# the robot's business (it reconfigures the network or stops the mission); a dead robot or
# plant is detected by the recorder, which ends the run with the reason (this script steps in
# only if the recorder has not ended it 3 s later). --crash-at SENSOR:T:L[:hang] injects one:
# that sensor SIGKILLs itself (or hangs, keeping its liveliness) right after publishing
# consensus round L of step T (L = the network's rounds: right after x_hat(T+1)); repeatable.
#
# The live view (--foxglove, dsn_system.foxglove_bridge) is no protocol node: it reads the
# topics only once the run has started, never slows it (best-effort readers), and the run is
# bit for bit the same with or without it; if it dies after the start, the run goes on.
#
# Exit status: 0 the mission completed; 1 it did not (incomplete at the horizon, mission
# stopped with a reason, timeout, a node died); 2 bad arguments; 130/143 interrupted
# (SIGINT/SIGTERM: every child is stopped and the recorder still writes what it has).
set -euo pipefail

# shellcheck source=scripts/env.sh
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "${REPO_ROOT}"

PROG='launch.sh'
SCENARIO='scenarios/paper.yaml'
SEED=1
BOUNDS='tight'
OUT='out/launch'
TIMEOUT=120
DOMAIN_ID=''
RECORD=1
AUTH=1
FOXGLOVE_PORT=''
FOXGLOVE_HOST=''
REALTIME=0
RATE=''    # '' = the nodes' default (dsn_runtime.realtime.DEFAULT_RATE)
LOSS=0
WINDOW=''  # '' = the robot's default (dsn_core.bounds.DEFAULT_WINDOW)
SLOW=()
HOSTS=''
DISCOVERY='multicast'
DS_HOST=''  # --discovery server: the host the discovery server runs on
LINK_LOSS=()
KEY_IN=''
ONLY=''
PEERS=''
PARAMS=''
GROUP='node'
declare -A CRASH_AT=()

log() { printf '[launch] %s\n' "$*"; }
usage_error() {
  printf '%s: error: %s (usage: %s [--scenario FILE] [--seed N] [--bounds tight|paper|oracle] [--out DIR] [--timeout S] [--domain-id N] [--no-record] [--no-auth] [--crash-at SENSOR:T:L[:hang]] [--foxglove [PORT]] [--foxglove-host HOST] [--realtime] [--rate RATE] [--loss P] [--window K] [--slow SENSOR:SECONDS[:FROM_ROUND]] [--hosts N|FILE] [--discovery multicast|peers|server] [--link-loss HOST:P] [--key-file FILE] [--only NODES] [--peers ADDRS] [--params FILE] [--group node|network|N]; --help explains them)\n' \
    "${PROG}" "$1" "${PROG}" >&2
  exit 2
}
need_value() { [[ $# -ge 2 && -n "$2" ]] || usage_error "$1 needs a value"; }

while (($#)); do
  case "$1" in
    --scenario) need_value "$@"; SCENARIO="$2"; shift 2 ;;
    --seed) need_value "$@"; SEED="$2"; shift 2 ;;
    --bounds) need_value "$@"; BOUNDS="$2"; shift 2 ;;
    --out) need_value "$@"; OUT="$2"; shift 2 ;;
    --timeout) need_value "$@"; TIMEOUT="$2"; shift 2 ;;
    --domain-id) need_value "$@"; DOMAIN_ID="$2"; shift 2 ;;
    --no-record) RECORD=0; shift ;;
    --no-auth) AUTH=0; shift ;;
    --realtime) REALTIME=1; shift ;;
    --rate) need_value "$@"; RATE="$2"; shift 2 ;;
    --loss) need_value "$@"; LOSS="$2"; shift 2 ;;
    --window) need_value "$@"; WINDOW="$2"; shift 2 ;;
    --slow)
      need_value "$@"
      [[ "$2" =~ ^([0-9]+):([0-9]*\.?[0-9]+)(:[0-9]+)?$ ]] ||
        usage_error "--slow must be SENSOR:SECONDS[:FROM_ROUND] (integers, a non-negative number), got '$2'"
      SLOW+=("$2"); shift 2 ;;
    --hosts) need_value "$@"; HOSTS="$2"; shift 2 ;;
    --discovery) need_value "$@"; DISCOVERY="$2"; shift 2 ;;
    --link-loss)
      need_value "$@"
      [[ "$2" =~ ^[A-Za-z0-9_]+:[0-9]*\.?[0-9]+$ ]] && awk -v p="${2##*:}" 'BEGIN { exit !(p < 1) }' ||
        usage_error "--link-loss must be HOST:P with 0 <= P < 1, got '$2'"
      LINK_LOSS+=("$2"); shift 2 ;;
    --key-file) need_value "$@"; KEY_IN="$2"; shift 2 ;;
    --only) need_value "$@"; ONLY="$2"; shift 2 ;;
    --peers) need_value "$@"; PEERS="$2"; shift 2 ;;
    --params) need_value "$@"; PARAMS="$2"; shift 2 ;;
    --group) need_value "$@"; GROUP="$2"; shift 2 ;;
    --foxglove)
      FOXGLOVE_PORT=8765
      if [[ $# -ge 2 && "$2" != -* ]]; then FOXGLOVE_PORT="$2"; shift; fi
      shift ;;
    --foxglove-host) need_value "$@"; FOXGLOVE_HOST="$2"; shift 2 ;;
    --crash-at)
      need_value "$@"
      [[ "$2" =~ ^([0-9]+):([0-9]+):([0-9]+)(:hang)?$ && "${BASH_REMATCH[2]}" -ge 1 ]] ||
        usage_error "--crash-at must be SENSOR:T:L or SENSOR:T:L:hang (integers, T >= 1), got '$2'"
      CRASH_AT[${BASH_REMATCH[1]}]="${BASH_REMATCH[2]}:${BASH_REMATCH[3]}${BASH_REMATCH[4]}"
      shift 2 ;;
    -h | --help) awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "${BASH_SOURCE[0]}"; exit 0 ;;
    *) usage_error "unknown argument '$1'" ;;
  esac
done
[[ "${SEED}" =~ ^[0-9]+$ ]] || usage_error "--seed must be a non-negative integer, got '${SEED}'"
case "${BOUNDS}" in tight | paper | oracle) ;; *) usage_error "--bounds must be tight, paper or oracle, got '${BOUNDS}'" ;; esac
[[ "${TIMEOUT}" =~ ^[0-9]+([.][0-9]+)?$ && "${TIMEOUT}" != 0 ]] ||
  usage_error "--timeout must be a positive number of seconds, got '${TIMEOUT}'"
if [[ -n "${DOMAIN_ID}" ]]; then
  [[ "${DOMAIN_ID}" =~ ^[0-9]+$ && "${DOMAIN_ID}" -le 232 ]] ||
    usage_error "--domain-id must be an integer in 0..232, got '${DOMAIN_ID}'"
fi
[[ -f "${SCENARIO}" ]] || usage_error "scenario file '${SCENARIO}' does not exist"
[[ "${GROUP}" =~ ^(node|network|[1-9][0-9]*)$ ]] ||
  usage_error "--group must be node, network or a number of sensors per process >= 1, got '${GROUP}'"
if [[ -n "${PARAMS}" ]]; then
  [[ -f "${PARAMS}" ]] || usage_error "--params: '${PARAMS}' does not exist"
  PARAMS="$(realpath "${PARAMS}")"
fi
if [[ -n "${FOXGLOVE_PORT}" ]]; then
  [[ "${FOXGLOVE_PORT}" =~ ^[0-9]+$ && "${FOXGLOVE_PORT}" -le 65535 ]] ||
    usage_error "--foxglove PORT must be an integer in 0..65535, got '${FOXGLOVE_PORT}'"
elif [[ -n "${FOXGLOVE_HOST}" ]]; then
  usage_error '--foxglove-host needs --foxglove'
fi
if [[ -n "${RATE}" ]]; then
  [[ "${RATE}" =~ ^[0-9]*\.?[0-9]+$ ]] && awk -v r="${RATE}" 'BEGIN { exit !(r >= 0.01 && r <= 1000) }' ||
    usage_error "--rate must be a number in [0.01, 1000], got '${RATE}'"
  ((REALTIME)) || usage_error '--rate needs --realtime'
fi
if ((REALTIME)) && ((${#CRASH_AT[@]})); then
  usage_error '--crash-at cannot be combined with --realtime (the crash recovery is lock-step)'
fi
[[ "${LOSS}" =~ ^[0-9]*\.?[0-9]+$ ]] && awk -v p="${LOSS}" 'BEGIN { exit !(p >= 0 && p < 0.99) }' ||
  usage_error "--loss must be a probability in [0, 0.99), got '${LOSS}'"
if [[ -n "${WINDOW}" ]]; then
  [[ "${WINDOW}" =~ ^[0-9]{1,6}$ ]] && ((10#${WINDOW} >= 1 && 10#${WINDOW} <= 100000)) ||
    usage_error "--window must be an integer in [1, 100000] (steps), got '${WINDOW}'"
  WINDOW=$((10#${WINDOW}))
  if ! ((REALTIME)) && awk -v p="${LOSS}" 'BEGIN { exit !(p == 0) }'; then
    usage_error '--window needs --realtime or --loss (a lossless run has no realised-pattern bound)'
  fi
fi
if [[ -n "${HOSTS}" ]]; then
  [[ "${HOSTS}" =~ ^[0-9]+$ && "${HOSTS}" -ge 1 ]] || [[ -f "${HOSTS}" ]] ||
    usage_error "--hosts must be a number of hosts >= 1 or a placement YAML file, got '${HOSTS}'"
  [[ "$(id -u)" == 0 ]] || usage_error '--hosts needs root (it creates network namespaces)'
  command -v ip >/dev/null || usage_error '--hosts needs the ip command (iproute2)'
  [[ -f "${HOSTS}" ]] && HOSTS="$(realpath "${HOSTS}")"
else
  [[ "${DISCOVERY}" == multicast ]] || usage_error '--discovery needs --hosts'
  ((${#LINK_LOSS[@]} == 0)) || usage_error '--link-loss needs --hosts'
fi
case "${DISCOVERY}" in multicast | peers | server) ;; *) usage_error "--discovery must be multicast, peers or server, got '${DISCOVERY}'" ;; esac
if [[ -n "${ONLY}" ]]; then
  [[ "${ONLY}" =~ ^[a-z_0-9]+(,[a-z_0-9]+)*$ ]] ||
    usage_error "--only must be comma-separated node names (e.g. sensor_1,sensor_2), got '${ONLY}'"
  [[ -z "${HOSTS}" ]] || usage_error '--only cannot be combined with --hosts (it is the per-machine share of a run over real machines)'
fi
if [[ -n "${PEERS}" ]]; then
  [[ "${PEERS}" =~ ^[A-Za-z0-9.:-]+([,;][A-Za-z0-9.:-]+)*$ ]] ||
    usage_error "--peers must be addresses separated by , or ;, got '${PEERS}'"
  [[ -z "${HOSTS}" ]] || usage_error '--peers cannot be combined with --hosts (use --discovery peers)'
fi
if [[ -n "${KEY_IN}" ]]; then
  ((AUTH)) || usage_error '--key-file cannot be combined with --no-auth'
  [[ -r "${KEY_IN}" ]] || usage_error "--key-file: cannot read '${KEY_IN}'"
  [[ "$(tr -d ' \n' <"${KEY_IN}")" =~ ^[0-9a-fA-F]{64}$ ]] ||
    usage_error "--key-file: '${KEY_IN}' must hold a 32-byte key as 64 hex digits"
  KEY_IN="$(realpath "${KEY_IN}")"
fi

if [[ ! -x "${PY}" || ! -f "${VENV}/.dsn_nav_stamp" || ! -x "${VENV}/bin/recorder_node" ]]; then
  log 'venv missing or incomplete: bootstrapping with scripts/setup.sh'
  bash scripts/setup.sh
fi
# The run's clock (--timeout, the wall times) starts once the venv is there: a fresh clone's
# bootstrap (minutes) is not the run's start-up.
T0="$(date +%s.%N)"
# Byte-compile the workspace packages (only what changed; ~0.1 s when up to date). Where
# PYTHONDONTWRITEBYTECODE is set, no process writes its .pyc, so each of the run's processes
# would compile every dsn_nav module again at import (~0.05-0.1 s of CPU each, 15 of them at
# once on 2 cores). Python reads them either way; __pycache__ is ignored by git.
"${PY}" -m compileall -q "${REPO_ROOT}/ros2_ws/src" >/dev/null 2>&1 || true

SCENARIO="$(realpath "${SCENARIO}")"
mkdir -p "${OUT}/logs"
OUT="$(realpath "${OUT}")"
rm -f "${OUT}/summary.json" "${OUT}/trajectory.npz" "${OUT}/nodes.json" "${OUT}"/logs/*.log
# A new bag every run (the writer never overwrites) and fresh per-node sent counts.
rm -rf "${OUT}/bag" "${OUT}/counts"
export DSN_COUNTS_DIR="${OUT}/counts"
# The per-run authentication key: the nodes get the file's path, never the key itself.
KEY_FILE=''
if ((AUTH)); then
  KEY_FILE="${OUT}/.auth_key"
  rm -f "${KEY_FILE}"
  if [[ -n "${KEY_IN}" ]]; then
    (umask 077 && tr -d ' \n' <"${KEY_IN}" >"${KEY_FILE}")
  else
    (umask 077 && head -c 32 /dev/urandom | od -An -v -tx1 | tr -d ' \n' >"${KEY_FILE}")
  fi
  export DSN_AUTH_KEY_FILE="${KEY_FILE}"
else
  unset DSN_AUTH_KEY_FILE
fi

# Validate the scenario, design it once into a pickle cache the nodes load instead of
# designing it again (saves ~0.9 s of imports per process), and list the sensors its tasks use.
export DSN_SCENARIO_CACHE="${OUT}/.scenario_cache"
# The same call writes the run's nodes and their command lines, from its one definition
# (dsn_system.run), into DIR/.nodes: per node its name, then its argv, each field
# NUL-terminated, and an empty field after it. Recorded runs (not --no-record) tell every
# node's start-up gate to wait for the bag's reader too, and the recorder writes DIR/bag.
NODES_ARGS=(--nodes-out "${OUT}/.nodes" --seed "${SEED}" --bounds "${BOUNDS}" --out "${OUT}"
  --wall-clock-origin "${T0}" --prefix "${VENV}")
((RECORD)) || NODES_ARGS+=(--no-record)
for i in "${!CRASH_AT[@]}"; do NODES_ARGS+=(--crash-at "${i}:${CRASH_AT[${i}]}"); done
if ((REALTIME)); then NODES_ARGS+=(--realtime ${RATE:+--rate "${RATE}"}); fi
NODES_ARGS+=(--loss "${LOSS}" ${WINDOW:+--window "${WINDOW}"})
for s in "${SLOW[@]+"${SLOW[@]}"}"; do NODES_ARGS+=(--slow "${s}"); done
[[ -z "${FOXGLOVE_PORT}" ]] || NODES_ARGS+=(--foxglove "${FOXGLOVE_PORT}" --foxglove-host "${FOXGLOVE_HOST}")
[[ -z "${PARAMS}" ]] || NODES_ARGS+=(--params "${PARAMS}")
NODES_ARGS+=(--group "${GROUP}")
# Emulated hosts (--hosts): network namespaces named after a run id unique on this machine;
# removed on every exit (teardown_hosts), after the nodes in them have stopped.
RUN_ID=''
HOST_NAMES=()
rm -f "${OUT}/hosts.json"
teardown_hosts() {
  [[ -n "${RUN_ID}" ]] || return 0
  "${PY}" -m dsn_system.hosts down "${RUN_ID}" || log "could not remove the namespaces dsn-${RUN_ID}*"
  RUN_ID=''
}
if [[ -n "${HOSTS}" ]]; then
  RUN_ID="$$_${RANDOM}"
  NODES_ARGS+=(--hosts "${HOSTS}" --run-id "${RUN_ID}" --discovery "${DISCOVERY}")
  for l in "${LINK_LOSS[@]+"${LINK_LOSS[@]}"}"; do NODES_ARGS+=(--link-loss "${l}"); done
  trap 'teardown_hosts' EXIT
fi
# stdout: the sensor ids and the hosts, or the one-line error; stderr: the scenario's warnings
# (one line each, e.g. an error system unstable at the configured L), shown before the run.
PREPARE_ERR="${OUT}/.prepare.err"
if ! PREPARED="$("${PY}" -m dsn_system.launch prepare "${SCENARIO}" "${DSN_SCENARIO_CACHE}" \
  "${NODES_ARGS[@]}" 2>"${PREPARE_ERR}")"; then
  # one line: the invalid scenario or placement, the live view's busy port (or, had prepare
  # itself failed, the last line of what it printed)
  PREPARED="${PREPARED:-$(tail -n 1 "${PREPARE_ERR}")}"
  rm -f "${PREPARE_ERR}"
  usage_error "${PREPARED}"
fi
while IFS= read -r line; do [[ -z "${line}" ]] || log "${line}"; done <"${PREPARE_ERR}"
rm -f "${PREPARE_ERR}"
SENSORS="$(sed -n 1p <<<"${PREPARED}")"
mapfile -d '' -t FIELDS <"${OUT}/.nodes"
rm -f "${OUT}/.nodes"
# Per process (a field each, then an empty one): its name, host, nodes (comma-separated),
# argv (dsn_system.launch write_nodes; --group puts several sensors in one process).
declare -A ONLY_SET=()
declare -A MEMBERS=()  # process name -> its nodes, comma-separated
proc_fields=()
for f in "${FIELDS[@]}"; do
  if [[ -n "${f}" ]]; then proc_fields+=("${f}"); continue; fi
  MEMBERS[${proc_fields[0]}]="${proc_fields[2]}"
  proc_fields=()
done
# --only: the names must be nodes of this run, and name all of a process's nodes or none.
if [[ -n "${ONLY}" ]]; then
  declare -A ALL_NAMES=()
  for p in "${!MEMBERS[@]}"; do
    IFS=',' read -r -a nodes_of <<<"${MEMBERS[${p}]}"
    for name in "${nodes_of[@]}"; do ALL_NAMES[${name}]=1; done
  done
  IFS=',' read -r -a only_list <<<"${ONLY}"
  for name in "${only_list[@]}"; do
    [[ -n "${ALL_NAMES[${name}]:-}" ]] ||
      usage_error "--only: ${name} is not a node of this run ($(printf '%s\n' "${!ALL_NAMES[@]}" | sort -V | paste -sd' '))"
    ONLY_SET[${name}]=1
  done
  for p in "${!MEMBERS[@]}"; do
    IFS=',' read -r -a nodes_of <<<"${MEMBERS[${p}]}"
    inside=0
    for name in "${nodes_of[@]}"; do [[ -z "${ONLY_SET[${name}]:-}" ]] || inside=$((inside + 1)); done
    ((inside == 0 || inside == ${#nodes_of[@]})) ||
      usage_error "--only: ${MEMBERS[${p}]//,/, } share one process (--group ${GROUP}): name all of them or none"
    ((inside == 0)) || ONLY_SET[${p}]=1
  done
fi
read -r -a HOST_NAMES <<<"$(sed -n 2p <<<"${PREPARED}")"
for i in "${!CRASH_AT[@]}"; do
  [[ " ${SENSORS} " == *" ${i} "* ]] || usage_error "--crash-at: ${i} is not a sensor of the scenario (${SENSORS})"
done
for s in "${SLOW[@]+"${SLOW[@]}"}"; do
  [[ " ${SENSORS} " == *" ${s%%:*} "* ]] || usage_error "--slow: ${s%%:*} is not a sensor of the scenario (${SENSORS})"
done

declare -A PIDS=()
declare -A DEAD=()  # node name -> $SECONDS when it was found dead during the run
ORDER=()
HOLDER_PID=''
STATUS_MSG=''

# Domain: the given one, or one reserved with domain_coordinator for as long as we run.
if [[ -z "${DOMAIN_ID}" ]]; then
  holder_out="${OUT}/logs/.domain"
  "${PY}" "${REPO_ROOT}/scripts/hold_domain.py" >"${holder_out}" &
  HOLDER_PID=$!
  for _ in $(seq 100); do [[ -s "${holder_out}" ]] && break; sleep 0.05; done
  DOMAIN_ID="$(head -n1 "${holder_out}")"
  rm -f "${holder_out}"
  [[ -n "${DOMAIN_ID}" ]] || { log 'could not reserve a ROS domain id'; exit 1; }
fi
export ROS_DOMAIN_ID="${DOMAIN_ID}"
# One BLAS thread per node (an explicit setting wins): the nodes are the run's parallelism, and
# an idle OpenBLAS thread spins on a core another node needs. From ~200-row matrices on (a
# 50-sensor ring's error system) the count also sets the products' last bits: the recorder
# writes it into the bag, and `replay verify` recomputes with it (docs/RELIABILITY.md).
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
# A history limit that a reader of a killed process cannot exhaust (see the comment in the
# file); an explicit setting wins. Fast DDS 2.14 reads FASTRTPS_DEFAULT_PROFILES_FILE.
# Links that can lose packets (--link-loss, or real time across hosts or machines) use the
# profile with 10 ms heartbeats: a reliable reader holds back a writer's later samples until a
# lost one is repaired, which the default 3 s heartbeat makes a stall of seconds
# (config/fastdds_lossy.xml). Real time on one host keeps the default: nothing is lost there,
# and in interleaved pairs the short heartbeats cost on-time steps (docs/PERFORMANCE.md).
PROFILE="${REPO_ROOT}/config/fastdds_profile.xml"
if ((${#LINK_LOSS[@]})) || { ((REALTIME)) && [[ -n "${HOSTS}${ONLY}" ]]; }; then
  PROFILE="${REPO_ROOT}/config/fastdds_lossy.xml"
fi
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-${PROFILE}}"
# UDP loopback only: measured ~8 % more steps/s and less CPU than the default UDP + shared
# memory between these 15 small processes (docs/PERFORMANCE.md); an explicit setting wins.
export FASTDDS_BUILTIN_TRANSPORTS="${FASTDDS_BUILTIN_TRANSPORTS:-UDPv4}"
if ((${#HOST_NAMES[@]})); then
  # The emulated hosts' addresses are the run's own: the caller's peers or server mean nothing
  # there (a ROS_DISCOVERY_SERVER left in the environment would keep every node from finding
  # the others), so discovery is what --discovery says and nothing else.
  unset ROS_STATIC_PEERS ROS_DISCOVERY_SERVER
  # `hosts up --from` prints the discovery environment: ROS_STATIC_PEERS (peers), or
  # ROS_DISCOVERY_SERVER and the server's host DS_HOST (server; dsn_system.launch placed it).
  hosts_env="$("${PY}" -m dsn_system.hosts up --from "${OUT}/hosts.json")" ||
    { log "could not create the emulated hosts (${OUT}/hosts.json)"; exit 1; }
  while IFS='=' read -r name value; do
    case "${name}" in
      ROS_STATIC_PEERS) export ROS_STATIC_PEERS="${value}" ;;
      ROS_DISCOVERY_SERVER) export ROS_DISCOVERY_SERVER="${value}" ;;
      DS_HOST) DS_HOST="${value}" ;;
    esac
  done <<<"${hosts_env}"
fi
if [[ -n "${PEERS}" ]]; then
  ROS_STATIC_PEERS="${PEERS//,/;}"
  export ROS_STATIC_PEERS
fi
# The ROS wheels re-exec every interpreter once to set LD_LIBRARY_PATH; do it once here.
if [[ -z "${_ROS_WHEELS_BOOTSTRAP_COMPLETE:-}" ]]; then
  LD_LIBRARY_PATH="$("${PY}" -c 'import os; print(os.environ.get("LD_LIBRARY_PATH", ""))')"
  export LD_LIBRARY_PATH _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
fi

stop_children() {
  # The recorder first (it writes what it has), then everyone else; SIGKILL stragglers.
  # SIGTERM, not SIGINT: a non-interactive shell starts background jobs with SIGINT ignored,
  # so a node still importing (before rclpy.init installs its handlers) would not stop.
  local name pid deadline
  pid="${PIDS[follow]:-}"
  if [[ -n "${pid}" ]]; then kill -TERM "${pid}" 2>/dev/null || true; wait "${pid}" 2>/dev/null || true; fi
  for name in recorder "${ORDER[@]}"; do
    pid="${PIDS[${name}]:-}"
    if [[ -n "${pid}" ]] && kill -0 "${pid}" 2>/dev/null; then
      kill -TERM "${pid}" 2>/dev/null || true
      kill -CONT "${pid}" 2>/dev/null || true  # a stopped (hung) node handles it now
    fi
    if [[ "${name}" == recorder && -n "${pid}" ]]; then
      deadline=$((SECONDS + 10))
      while kill -0 "${pid}" 2>/dev/null && ((SECONDS < deadline)); do sleep 0.05; done
    fi
  done
  deadline=$((SECONDS + 5))
  for name in "${ORDER[@]}"; do
    pid="${PIDS[${name}]}"
    [[ -n "${DEAD[${name}]:-}" ]] && continue
    while kill -0 "${pid}" 2>/dev/null && ((SECONDS < deadline)); do sleep 0.05; done
    if kill -0 "${pid}" 2>/dev/null; then
      log "node ${name} (pid ${pid}) ignored SIGTERM; killing it"
      kill -KILL "${pid}" 2>/dev/null || true
    fi
    wait "${pid}" 2>/dev/null || true
  done
  if [[ -n "${HOLDER_PID}" ]]; then kill "${HOLDER_PID}" 2>/dev/null || true; wait "${HOLDER_PID}" 2>/dev/null || true; fi
  HOLDER_PID=''
  # The key stays (mode 0600): `dsn-nav replay verify --key DIR/.auth_key` checks the bag's tags.
}

on_signal() {
  local sig="$1" code="$2"
  trap - INT TERM
  log "caught SIG${sig}: stopping every node (the recorder writes what it has)"
  stop_children
  ORDER=()
  if [[ -f "${OUT}/summary.json" ]]; then
    "${PY}" -m dsn_system.launch merge-counts "${OUT}" ||
      log 'could not merge the sent counts into summary.json'
  fi
  exit "${code}"
}
trap 'on_signal INT 130' INT
trap 'on_signal TERM 143' TERM
trap 'stop_children; teardown_hosts' EXIT

declare -A HOST_OF=()
start() {
  # start NAME HOST ARGV... (HOST -: this one; else inside its emulated host's namespace,
  # where `ip netns exec` execs the node: the pid is the node's)
  local name="$1" host="$2"
  shift 2
  if [[ "${host}" == - ]]; then
    "$@" >"${OUT}/logs/${name}.log" 2>&1 &
  else
    ip netns exec "dsn-${RUN_ID}-${host}" "$@" >"${OUT}/logs/${name}.log" 2>&1 &
  fi
  PIDS[${name}]=$!
  HOST_OF[${name}]="${host}"
  ORDER+=("${name}")
}

read -r -a SENSOR_IDS <<<"${SENSORS}"
log "scenario ${SCENARIO} (sensors: ${SENSORS}), seed ${SEED}, bounds ${BOUNDS}"
log "ROS_DOMAIN_ID=${ROS_DOMAIN_ID}; executor ${DSN_EXECUTOR:-events}; output ${OUT}"
[[ -z "${PARAMS}" ]] || log "parameter overrides: ${PARAMS} (checked; the nodes read ${OUT}/params.yaml)"
if ((${#HOST_NAMES[@]})); then
  log "emulated hosts: ${HOST_NAMES[*]} (namespaces dsn-${RUN_ID}-HOST on 10.77.0.0/24; discovery ${DISCOVERY}${ROS_STATIC_PEERS:+, ROS_STATIC_PEERS=${ROS_STATIC_PEERS}}${DS_HOST:+, ROS_DISCOVERY_SERVER=${ROS_DISCOVERY_SERVER} served on ${DS_HOST}}; ${OUT}/hosts.json)"
  for l in "${LINK_LOSS[@]+"${LINK_LOSS[@]}"}"; do log "link loss: ${l%%:*} drops ${l##*:} of its packets"; done
fi
if ((AUTH)); then log "authentication: HMAC-SHA256, per-run key ${KEY_FILE} (mode 0600)"
else log 'authentication: OFF (--no-auth): forged messages cannot be told apart'; fi
if [[ -n "${FOXGLOVE_PORT}" ]]; then
  log "live view: Foxglove WebSocket server on ws://${FOXGLOVE_HOST:-127.0.0.1}:${FOXGLOVE_PORT} (every topic from the start of the run; logs/foxglove.log)"
  [[ "${FOXGLOVE_HOST:-127.0.0.1}" == 127.0.0.1 ]] ||
    log "live view bound to ${FOXGLOVE_HOST}: other machines can watch the run (no authentication)"
fi
n_here=0
for p in "${!MEMBERS[@]}"; do
  [[ "${p}" != foxglove ]] && { [[ -z "${ONLY}" || -n "${ONLY_SET[${p}]:-}" ]]; } && n_here=$((n_here + 1))
done
n_nodes="$((${#SENSOR_IDS[@]} + 3))"
if [[ -n "${ONLY}" ]]; then what="${n_here} (--only) of the run's processes"
elif ((n_here == n_nodes)); then what="${n_nodes} node processes"
else what="${n_here} processes for the ${n_nodes} nodes (--group ${GROUP})"; fi
log "starting ${what}$([[ -z "${FOXGLOVE_PORT}" ]] || echo ' and the live view') (logs in ${OUT}/logs/)"
if [[ -n "${DS_HOST}" ]]; then
  # Server 0 of ROS_DISCOVERY_SERVER (its GUID prefix follows from the id), listening on its
  # host's eth0 only; a process of the run like the nodes (nodes.json, stopped with them).
  start discovery_server "${DS_HOST}" "${VENV}/bin/fast-discovery-server" -i 0 \
    -l "${ROS_DISCOVERY_SERVER%:*}" -p "${ROS_DISCOVERY_SERVER##*:}"
fi
argv=()
for f in "${FIELDS[@]}"; do
  if [[ -n "${f}" ]]; then argv+=("${f}"); continue; fi
  name="${argv[0]}"
  if [[ "${name}" == sensor_* && -n "${CRASH_AT[${name#sensor_}]:-}" ]]; then
    log "fault injection: ${name} crash_at ${CRASH_AT[${name#sensor_}]} (step:round[:hang])"
  fi
  if [[ "${name}" != "${MEMBERS[${name}]}" ]]; then
    IFS=',' read -r -a nodes_of <<<"${MEMBERS[${name}]}"
    if ((${#nodes_of[@]} > 6)); then
      shown="${nodes_of[0]}, ${nodes_of[1]}, ..., ${nodes_of[-1]} (${#nodes_of[@]} nodes)"
    else
      shown="${MEMBERS[${name}]//,/, }"
    fi
    log "process ${name}: ${shown} (--group ${GROUP}; logs/${name}.log)"
  fi
  if [[ -n "${ONLY}" && -z "${ONLY_SET[${name}]:-}" ]]; then argv=(); continue; fi
  start "${argv[0]}" "${argv[1]}" "${argv[@]:3}"
  argv=()
done
rm -f "${OUT}/only.json"
if [[ -n "${ONLY}" ]]; then
  # This machine's share of the run: its sent counts are not all of them (dsn_bag.counts).
  printf '%s\n' "${ORDER[@]}" | "${PY}" -c 'import json, sys; print(json.dumps(sys.stdin.read().split()))' >"${OUT}/only.json"
fi
if [[ -n "${ONLY}" && -z "${ONLY_SET[recorder]:-}" ]]; then
  # No recorder here: the run is over when the recorder (on another machine) leaves the graph.
  "${PY}" -m dsn_system.follow --timeout "${TIMEOUT}" >"${OUT}/logs/follow.log" 2>&1 &
  PIDS[follow]=$!
  log "this machine runs ${ORDER[*]}; the recorder runs elsewhere (logs/follow.log waits for it to leave)"
fi

{
  printf '{'
  sep=''
  for name in "${ORDER[@]}"; do
    host="${HOST_OF[${name}]}"
    [[ "${host}" != - ]] || host='local'
    IFS=',' read -r -a nodes_of <<<"${MEMBERS[${name}]:-${name}}"
    for node in "${nodes_of[@]}"; do
      printf '%s"%s": {"pid": %s, "host": "%s", "process": "%s"}' "${sep}" "${node}" \
        "${PIDS[${name}]}" "${host}" "${name}"
      sep=', '
    done
  done
  printf '}\n'
} >"${OUT}/nodes.json.tmp"
mv "${OUT}/nodes.json.tmp" "${OUT}/nodes.json"
log "processes up (${OUT}/nodes.json); waiting for the mission to end (timeout ${TIMEOUT} s)"

alive() { kill -0 "$1" 2>/dev/null && [[ "$(ps -o stat= -p "$1" 2>/dev/null)" != Z* ]]; }

stop_reason() {
  "${PY}" -m dsn_system.launch stop-reason "${OUT}" 2>/dev/null || echo 'no summary.json'
}

rc=0
STARTED=0
deadline="$(awk -v t0="${T0}" -v to="${TIMEOUT}" 'BEGIN { printf "%.3f", t0 + to }')"
while :; do
  rec_pid="${PIDS[recorder]:-${PIDS[follow]:-}}"
  if ! alive "${rec_pid}"; then
    rec_rc=0
    wait "${rec_pid}" || rec_rc=$?
    if [[ -z "${PIDS[recorder]:-}" ]]; then
      case "${rec_rc}" in
        0) STATUS_MSG="the run is over (the recorder left the ROS graph; its machine's summary.json has the outcome)" ;;
        *) STATUS_MSG="no recorder joined the run (see ${OUT}/logs/follow.log)"; rc=1 ;;
      esac
      break
    fi
    case "${rec_rc}" in
      0) STATUS_MSG='mission complete' ;;
      3) STATUS_MSG='mission incomplete at the horizon'; rc=1 ;;
      5) STATUS_MSG="mission stopped: $(stop_reason)"; rc=1 ;;
      *) STATUS_MSG="the recorder exited with status ${rec_rc} (see ${OUT}/logs/recorder.log)"; rc=1 ;;
    esac
    break
  fi
  if ((!STARTED)) && grep -qs 'start of the run' "${OUT}"/logs/*.log; then STARTED=1; fi
  for name in "${ORDER[@]}"; do
    if [[ "${name}" != recorder && -z "${DEAD[${name}]:-}" ]] && ! alive "${PIDS[${name}]}"; then
      node_rc=0
      wait "${PIDS[${name}]}" || node_rc=$?
      DEAD[${name}]="${SECONDS}"
      # Looked at again now that the node is gone: a sensor that dies at step 1 logged the
      # start before it died, possibly after this pass's first look (a busy machine).
      if ((!STARTED)) && grep -qs 'start of the run' "${OUT}"/logs/*.log; then STARTED=1; fi
      if ((STARTED)) && [[ "${name}" == discovery_server ]]; then
        log "the discovery server died (exit status ${node_rc}; see ${OUT}/logs/discovery_server.log): matched nodes go on, none can be discovered anew"
        continue
      fi
      if ((STARTED)) && [[ "${name}" == foxglove ]]; then
        log "the live view died (exit status ${node_rc}; see ${OUT}/logs/foxglove.log): the run goes on"
        continue
      fi
      if ((STARTED)) && [[ "${name}" == sensor_* || "${name}" == sensors_* ]]; then
        who="node ${name}"
        [[ "${name}" != sensors_* ]] || who="process ${name} (${MEMBERS[${name}]//,/, })"
        log "${who} died (exit status ${node_rc}) during the run: the robot reconfigures"
        continue
      fi
      if ((STARTED)); then
        log "node ${name} died (exit status ${node_rc}) during the run: the recorder ends it"
        continue
      fi
      STATUS_MSG="node ${name} died before the run started (exit status ${node_rc}; see ${OUT}/logs/${name}.log)"
      rc=1
      break 2
    fi
  done
  for name in robot plant; do
    if [[ -n "${DEAD[${name}]:-}" ]] && ((SECONDS - DEAD[${name}] >= 3)); then
      STATUS_MSG="node ${name} died and the recorder did not end the run (see ${OUT}/logs/)"
      rc=1
      break 2
    fi
  done
  now="$(date +%s.%N)"
  if awk -v n="${now}" -v d="${deadline}" 'BEGIN { exit !(n >= d) }'; then
    STATUS_MSG="timeout: the mission did not end within ${TIMEOUT} s"
    rc=1
    break
  fi
  sleep 0.05
done

# CPU seconds (user + system) each node process used, for docs/PERFORMANCE.md.
{
  printf '{'
  sep=''
  tck="$(getconf CLK_TCK)"
  for name in "${ORDER[@]}"; do
    pid="${PIDS[${name}]}"
    if [[ -r "/proc/${pid}/stat" ]]; then
      cpu="$(awk -v tck="${tck}" '{ printf "%.2f", ($14 + $15) / tck }' "/proc/${pid}/stat")"
      printf '%s"%s": %s' "${sep}" "${name}" "${cpu}"
      sep=', '
    fi
  done
  printf '}\n'
} >"${OUT}/cpu.json" 2>/dev/null || true

log 'stopping the nodes'
stop_children
if [[ -n "${RUN_ID}" ]]; then
  # What every host's link carried (bytes, packets, packets the loss filter dropped).
  "${PY}" -m dsn_system.hosts stats "${RUN_ID}" >"${OUT}/links.json" 2>/dev/null || rm -f "${OUT}/links.json"
fi
teardown_hosts
trap - EXIT
WALL="$(awk -v t0="${T0}" -v t1="$(date +%s.%N)" 'BEGIN { printf "%.2f", t1 - t0 }')"

if [[ -f "${OUT}/summary.json" ]]; then
  "${PY}" -m dsn_system.launch summary "${OUT}"
elif ((rc != 0)); then
  # Stopped before the recorder wrote the run (e.g. a timeout during start-up on a busy
  # machine): a summary of the stopped run, so every launch leaves one.
  "${PY}" -m dsn_system.launch stopped "${OUT}" --reason "${STATUS_MSG}" \
    --scenario "${SCENARIO}" --seed "${SEED}" --bounds "${BOUNDS}" ||
    log "no summary.json was written (see ${OUT}/logs/)"
elif [[ -n "${ONLY}" && -z "${ONLY_SET[recorder]:-}" ]]; then
  log "this machine ran ${ORDER[*]}; the run's summary.json is on the recorder's machine"
else
  log "no summary.json was written (see ${OUT}/logs/)"
fi
if ((rc == 0)) && [[ -n "${ONLY}" && -z "${ONLY_SET[recorder]:-}" ]]; then
  log "OK: ${STATUS_MSG} (${WALL} s); wrote ${OUT}/nodes.json, logs/"
elif ((rc == 0)); then
  log "OK: ${STATUS_MSG} (${WALL} s); wrote ${OUT}/summary.json, trajectory.npz, nodes.json"
else
  log "FAILED: ${STATUS_MSG} (${WALL} s)"
fi
exit "${rc}"
