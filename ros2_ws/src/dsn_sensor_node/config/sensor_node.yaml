# Parameters of dsn_sensor_node/sensor_node (one process per sensor).
# Load with: sensor_node --ros-args --params-file <this file> -p sensor_id:=3
# Every parameter is read-only: it defines the run and is fixed at start-up.
/**:
  ros__parameters:
    # sensor_id: id of this sensor in the scenario file (`sensors[].id`); must be a sensor of
    # the scenario. Unit: none. Range: 0..1000000. Default: 1.
    sensor_id: 1

    # scenario: the scenario YAML, as a path or as a bare name in the repository's
    # scenarios/ directory ("mixed" = scenarios/mixed.yaml). Empty = the seed scenario
    # scenarios/paper.yaml. Must exist. Unit: none. Default: "".
    scenario: ""

    # seed: seed of the named random streams (this sensor draws its initial estimate from
    # the stream `initial/<sensor_id>`). -1 = the scenario file's `seed`.
    # Unit: none. Range: -1..2147483647. Default: -1.
    seed: -1

    # crash_at: fault injection for tests (docs/RELIABILITY.md): "T:L" makes this process
    # SIGKILL itself right after it publishes consensus round L of step T (L = the network's
    # number of rounds: right after x_hat(T+1)), a deterministic point for a crash;
    # "T:L:hang" makes it hang there instead (a busy loop that keeps its DDS liveliness:
    # only the robot's round timeout finds it). Empty = never. Unit: none. Default: "".
    crash_at: ""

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
