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

    # realtime: run the consensus rounds against wall-clock deadlines: a neighbour value that
    # misses its round is not used, and counted; run on the wall clock (docs/PROTOCOL.md, "Real
    # time"; scripts/launch.sh --realtime); false = lock-step. Unit: none. Default: false.
    realtime: false

    # rate: with realtime, the run's speed as a multiple of the scenario's own rate: the wall
    # step period is dt / rate (the seed's dt = 0.01 s: rate 1 = 100 Hz).
    # Unit: none (a ratio). Range: 0.01..1000. Default: 1.0.
    rate: 1.0

    # consensus_budget: with realtime, the share of the wall step period the L rounds may
    # take, counted from the start of the step; the rounds share it out adaptively (a round
    # may wait about twice its fair share of the time left). Unit: none (a fraction).
    # Range: 0.01..1. Default: 0.7 (0.5 until 2026-12-24: at 100 Hz its early rounds' 2 ms
    # fair share missed values on about 1 % of the steps; docs/PERFORMANCE.md, "Real time").
    consensus_budget: 0.7

    # publish_delay: fault injection for tests: every consensus value of this sensor goes out
    # this much later (a slow sensor; in real time its neighbours miss its values).
    # Unit: s. Range: 0..10. Default: 0.0.
    publish_delay: 0.0

    # publish_delay_from: fault injection: publish_delay applies to the values of the rounds
    # from this one on only (0 = every value; 4 with L = 5: only the last value of a step,
    # which its neighbours need for their round 5). Unit: none. Range: 0..1000. Default: 0.
    publish_delay_from: 0

    # loss_probability: emulated message loss (lock-step, scripts/launch.sh --loss P): each
    # neighbour value is dropped with this probability by the counter-based hash of
    # dsn_core.loss (the sensor still waits for every value, so the run is deterministic);
    # the estimates then carry the receipt masks. Unit: none. Range: 0..0.99. Default: 0.0.
    loss_probability: 0.0

    # loss_seed: seed of the emulated loss; -1 = the run's seed. Unit: none.
    # Range: -1..2^62. Default: -1.
    loss_seed: -1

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
