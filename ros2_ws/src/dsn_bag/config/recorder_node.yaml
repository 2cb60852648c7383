# Parameters of dsn_bag/recorder_node (the collector writing summary.json and
# trajectory.npz in the simulator's format).
# Load with: recorder_node --ros-args --params-file <this file> -p out_dir:=out/launch
# Every parameter is read-only: it defines the run and is fixed at start-up.
/**:
  ros__parameters:
    # scenario: the scenario YAML, as a path or as a bare name in scenarios/ ("mixed").
    # Empty = the seed scenario scenarios/paper.yaml. Must exist. Unit: none. Default: "".
    scenario: ""

    # seed: the run's seed, written to summary.json (-1 = the scenario file's `seed`).
    # Unit: none. Range: -1..2147483647. Default: -1.
    seed: -1

    # bounds: the robot's bound mode, written to summary.json. One of tight | paper | oracle.
    # Unit: none. Default: tight.
    bounds: tight

    # out_dir: directory for summary.json and trajectory.npz (created if missing). Empty =
    # do not write files (in-process use). Unit: none. Default: "".
    out_dir: ""

    # wall_clock_origin: UNIX time the run was started (by scripts/launch.sh), so that
    # summary.json's wall_seconds includes process start-up and discovery. 0 = the time this
    # node was created. Unit: seconds since the epoch. Range: 0..1e12. Default: 0.0.
    wall_clock_origin: 0.0

    # bag_dir: record every topic of the run (raw CDR) into a new rosbag2 bag (MCAP storage)
    # in this directory, which must not exist yet; finalized at the mission end, on SIGINT and
    # on SIGTERM. Empty = do not record. scripts/launch.sh sets DIR/bag unless --no-record.
    # Unit: none. Default: "".
    bag_dir: ""

    # stall_timeout: end the run (summary.json stop_reason "stalled: ...", exit status 5) when
    # no step has been decided for this long after the start (nor, when recording, any
    # consensus value, measurement or estimate taken by the bag: a recorder behind the run is
    # not a stalled run): the backstop for a node that hangs without losing its DDS
    # liveliness (a dead or stopped process is found through its liveliness within ~0.5 s).
    # 0 = never. Unit: s. Range: 0..1e6. Default: 10.0.
    stall_timeout: 10.0

    # receipts: the sensors' estimates carry receipt masks (real time, emulated loss):
    # collect the realised pattern (receipts.npz) and its counts for summary.json.
    # Unit: none. Default: false.
    receipts: false

    # realtime: collect the plant's step timing into summary.json's realtime entry (deadline
    # misses, latency, achieved rate); the run is on the wall clock (docs/PROTOCOL.md, "Real
    # time"; scripts/launch.sh --realtime); false = lock-step. Unit: none. Default: false.
    realtime: false

    # rate: with realtime, the run's speed as a multiple of the scenario's own rate: the wall
    # step period is dt / rate (the seed's dt = 0.01 s: rate 1 = 100 Hz).
    # Unit: none (a ratio). Range: 0.01..1000. Default: 1.0.
    rate: 1.0

    # window: with receipts, the robot's window K of the realised-pattern bound (SPEC 5.6;
    # scripts/launch.sh --window sets both): the summary reports it and the bag records it,
    # so that replay verify recomputes the bound with it. Unit: steps. Range: 1..100000.
    # Default: 100.
    window: 100

    # recorded: the collector records every topic of the run into a bag (scripts/launch.sh
    # sets it unless --no-record), i.e. one more reader on each topic this node publishes;
    # the start-up gate then waits for that reader too (matched counts must be exact).
    # Unit: none. Default: false.
    recorded: false

    # auth_key_file: file holding the run's HMAC-SHA256 key (mode 0600, at least 16 bytes):
    # every dsn_nav frame this node publishes is sealed with it and every frame it receives
    # must verify. Empty = the file named by $DSN_AUTH_KEY_FILE if set, else no
    # authentication. scripts/launch.sh creates a fresh key per run (--no-auth: none).
    # The key itself never goes on a command line. Unit: none. Default: "".
    auth_key_file: ""
