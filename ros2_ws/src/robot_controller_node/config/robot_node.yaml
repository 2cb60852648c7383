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
