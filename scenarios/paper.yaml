# The seed scenario (SPEC section 6): the paper's motivating example.
# Units: positions in metres, velocities in m/s, one step = plant.dt seconds.
# Every key is validated by dsn_core.scenario.load_scenario; unknown keys are errors.
name: paper
description: >-
  He, Hashemi, Johansson - navigating a mobile robot through three target areas with three
  switching 4-sensor ring networks. Networks are our documented choice (the paper's figure
  is not available): DSN 1 = sensors 1-4, DSN 2 = 5-8, DSN 3 = 9-12.
seed: 1          # default seed of dsn-nav simulate / launch.sh
horizon: 3000    # maximum number of steps t = 1..horizon; the run ends earlier on success

plant:
  # x(t+1) = A x(t) + B u(t) + w(t), state (p_x, v_x, p_y, v_y), T = 0.01 s
  dt: 0.01
  A: [[1, 0.01, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.01], [0, 0, 0, 1]]
  B: [[0, 0], [0.01, 0], [0, 0], [0, 0.01]]
  x1: [100, -0.1, 20, -0.06]   # true initial state x(1)
  position_index: [0, 2]       # state entries that are positions (spline references)
  velocity_index: [1, 3]       # and their velocities

sensors:   # y_i(t) = C_i x(t) + v_i(t); odd ids measure p_x, even ids p_y
  - {id: 1, C: [[1, 0, 0, 0]]}
  - {id: 2, C: [[0, 0, 1, 0]]}
  - {id: 3, C: [[1, 0, 0, 0]]}
  - {id: 4, C: [[0, 0, 1, 0]]}
  - {id: 5, C: [[1, 0, 0, 0]]}
  - {id: 6, C: [[0, 0, 1, 0]]}
  - {id: 7, C: [[1, 0, 0, 0]]}
  - {id: 8, C: [[0, 0, 1, 0]]}
  - {id: 9, C: [[1, 0, 0, 0]]}
  - {id: 10, C: [[0, 0, 1, 0]]}
  - {id: 11, C: [[1, 0, 0, 0]]}
  - {id: 12, C: [[0, 0, 1, 0]]}

controller:
  poles: [-0.1, -0.1, 0.1, 0.1]   # eig(A + B K), by pole placement

networks:   # rings a-b-c-d-a in id order; L consensus rounds per step; alpha auto =
            # 2 / (lambda_2 + lambda_max) of the Laplacian
  - name: dsn1
    members: [1, 2, 3, 4]
    edges: [[1, 2], [2, 3], [3, 4], [4, 1]]
    reporting: 4        # the only sensor that sends estimates to the robot
    L: 5
    alpha: auto
    observer_poles: [-0.2, -0.1, 0.1, 0.2]   # eig(A - G C) of the stacked network
  - name: dsn2
    members: [5, 6, 7, 8]
    edges: [[5, 6], [6, 7], [7, 8], [8, 5]]
    reporting: 5        # the only sensor that sends estimates to the robot
    L: 5
    alpha: auto
    observer_poles: [-0.2, -0.1, 0.1, 0.2]   # eig(A - G C) of the stacked network
  - name: dsn3
    members: [9, 10, 11, 12]
    edges: [[9, 10], [10, 11], [11, 12], [12, 9]]
    reporting: 9        # the only sensor that sends estimates to the robot
    L: 5
    alpha: auto
    observer_poles: [-0.2, -0.1, 0.1, 0.2]   # eig(A - G C) of the stacked network

start:
  position: [100, 20]    # c_0; task 1's reference starts here at rest

tasks:   # target sets ||D x - center|| <= radius, held for `dwell` steps
  - network: dsn1
    D: [[1, 0, 0, 0], [0, 0, 1, 0]]
    center: [50, 5]
    radius: 5
    dwell: 2
    reference: {type: spline, samples: 501, boundary: clamped}   # from the previous centre
  - network: dsn2
    D: [[1, 0, 0, 0], [0, 0, 1, 0]]
    center: [20, 50]
    radius: 10
    dwell: 2
    reference: {type: spline, samples: 301, boundary: clamped}   # from the previous centre
  - network: dsn3
    D: [[1, 0, 0, 0], [0, 0, 1, 0]]
    center: [80, 60]
    radius: 15
    dwell: 2
    reference: {type: spline, samples: 601, boundary: clamped}   # from the previous centre

noise:   # element-wise distributions on [-half_width, half_width]
  process: {distribution: uniform, half_width: 0.005}
  measurement: {distribution: uniform, half_width: 0.01}
  initial_error: {distribution: uniform, half_width: 5.0}

bounds:   # the norm bounds the certified trigger assumes
  q_w: 0.01    # ||w(t)|| <= q_w  (0.005 * sqrt(4))
  q_v: 0.01    # ||v_i(t)|| <= q_v
  q_x: 10.0    # ||x(1) - x_hat_i(1)|| <= q_x  (5 * sqrt(4))
  q_r: auto    # ||x(1) - r_01(1)||, computed: ||(0, -0.1, 0, -0.06)||

trigger:
  dwell_mode: consecutive   # or cumulative (the literal text of Algorithm 1)
