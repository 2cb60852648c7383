# Parameters of robot_controller_node/robot_node (Algorithm 1, the task-switching controller).
# Load with: robot_node --ros-args --params-file <this file>
# Every parameter is read-only: it defines the run and is fixed at start-up.
/**:
  ros__parameters:
    # scenario: the scenario YAML, as a path or as a bare name in scenarios/ ("mixed").
    # Empty = the seed scenario scenarios/paper.yaml. Must exist. Unit: none. Default: "".
    scenario: ""

    # bounds: how the trigger bounds h_e, h_c are computed (SPEC section 5):
    #   tight  - exact transition-matrix bounds (ours; certified)
    #   paper  - Algorithm 3 with Theorem 1's parameters (certified, very conservative)
    #   oracle - the true distance to the target: SIMULATION ONLY, never available on a real
    #            robot (the node then also waits for the plant's ground truth each step).
    # Unit: none. One of tight | paper | oracle. Default: tight.
    bounds: tight

    # probe_after: round timeout, the back-up of DDS liveliness for crash faults
    # (docs/RELIABILITY.md): when no step has been decided for this long, the robot halts
    # the network in force and asks every member how far it got. 0 = never. A network
    # whose steps take longer gets more: at least 4x its typical step (the median of the
    # last 16) and 2 ms per consensus value it sends in a step (answer_timeout grows by the
    # same factor).
    # Unit: s. Range: 0..1e6. Default: 2.0.
    probe_after: 2.0

    # answer_timeout: a member that has not answered a halt within this long is taken for
    # dead (the network is re-designed without it); a member that is only slow is left out
    # too. Unit: s. Range: 0.05..1e6. Default: 1.0.
    answer_timeout: 1.0

    # receipts: the sensors' consensus may miss values (real time or emulated loss): every
    # member's estimate carries its receipt masks, the robot subscribes to the estimate
    # topics and its tight bound follows the realised pattern (SPEC 5.6); a step whose
    # earlier masks are not all known has no certificate. Unit: none. Default: false.
    receipts: false

    # realtime: wait for a step's masks at most mask_wait, then decide it without a certificate;
    # run on the wall clock (docs/PROTOCOL.md, "Real time"; scripts/launch.sh --realtime); false
    # = lock-step. Unit: none. Default: false.
    realtime: false

    # rate: with realtime, the run's speed as a multiple of the scenario's own rate: the wall
    # step period is dt / rate (the seed's dt = 0.01 s: rate 1 = 100 Hz).
    # Unit: none (a ratio). Range: 0.01..1000. Default: 1.0.
    rate: 1.0

    # mask_wait: with realtime, how long after the report the robot waits for the members'
    # masks of the previous step, as a share of the wall step period. Unit: none (a fraction).
    # Range: 0..10. Default: 0.7, the sensors' consensus_budget: a member that waits for a slow
    # neighbour until its step deadline sends its masks then, while the report may come much
    # earlier (docs/PROTOCOL.md, "Real time").
    mask_wait: 0.7

    # window: K of the realised-pattern bound (SPEC 5.6): the recursion keeps the products of
    # the last K steps' consensus matrices. Unit: steps. Range: 1..100000. Default: 100.
    # launch.sh sets it from --window, for the robot and the recorder alike: the recorder
    # writes it into the bag, and replay verify recomputes the bound with it.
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
