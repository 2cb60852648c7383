# Parameters of dsn_plant_sim/plant_node (the plant simulator: true state and noise).
# Load with: plant_node --ros-args --params-file <this file>
# Every parameter is read-only: it defines the run and is fixed at start-up.
/**:
  ros__parameters:
    # scenario: the scenario YAML, as a path or as a bare name in scenarios/ ("mixed").
    # Empty = the seed scenario scenarios/paper.yaml. Must exist. Unit: none. Default: "".
    scenario: ""

    # seed: seed of the named random streams (the plant draws `process` and every
    # `measurement/<id>`). -1 = the scenario file's `seed`.
    # Unit: none. Range: -1..2147483647. Default: -1.
    seed: -1

    # horizon: maximum number of steps; at this step the plant ends the mission (incomplete)
    # instead of measuring. 0 = the scenario file's `horizon`.
    # Unit: steps (of T = plant.dt seconds). Range: 0..10000000. Default: 0.
    horizon: 0

    # realtime: release step t at its wall-clock tick, one wall step after the previous one (or
    # when control(t) arrives, if later: counted as late; the plant holds x(t) meanwhile) and
    # publish its timing on `timing`; run on the wall clock (docs/PROTOCOL.md, "Real time";
    # scripts/launch.sh --realtime); false = lock-step. Unit: none. Default: false.
    realtime: false

    # rate: with realtime, the run's speed as a multiple of the scenario's own rate: the wall
    # step period is dt / rate (the seed's dt = 0.01 s: rate 1 = 100 Hz).
    # Unit: none (a ratio). Range: 0.01..1000. Default: 1.0.
    rate: 1.0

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
