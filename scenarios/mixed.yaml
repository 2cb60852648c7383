# A second scenario, different from the seed on purpose: a path graph and a star, a sensor
# (3) shared by both networks and measuring two coordinates (M_3 = 2), L = 3 and L = 7,
# reporting sensors that are not the lowest id, a via-point in the first reference, and an
# explicit alpha. Used by the tests (ROS-free simulator and the distributed system).
name: mixed
description: >-
  Two tasks over two networks that share sensor 3: a 3-sensor path (L = 3) and a 4-sensor
  star centred on sensor 3 (L = 7).
seed: 7
horizon: 2000

plant:
  dt: 0.01
  A: [[1, 0.01, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.01], [0, 0, 0, 1]]
  B: [[0, 0], [0.01, 0], [0, 0], [0, 0.01]]
  x1: [0, 0.05, 0, -0.05]
  position_index: [0, 2]
  velocity_index: [1, 3]

sensors:
  - {id: 1, C: [[1, 0, 0, 0]]}
  - {id: 2, C: [[0, 0, 1, 0]]}
  - {id: 3, C: [[1, 0, 0, 0], [0, 0, 1, 0]]}   # measures both positions
  - {id: 4, C: [[1, 0, 0, 0]]}
  - {id: 5, C: [[0, 0, 1, 0]]}
  - {id: 6, C: [[1, 0, 1, 0]]}                 # a mixed measurement p_x + p_y

controller:
  poles: [0.2, 0.25, 0.2, 0.25]

networks:
  - name: path
    members: [1, 2, 3]
    edges: [[1, 2], [2, 3]]
    reporting: 2
    L: 3
    alpha: auto
    observer_poles: [0.3, 0.2, 0.1, 0.25]
  - name: star
    members: [3, 4, 5, 6]
    edges: [[3, 4], [3, 5], [3, 6]]
    reporting: 6
    L: 7
    alpha: 0.3
    observer_poles: [0.3, 0.2, 0.15, 0.1]

start:
  position: [0, 0]

tasks:
  - network: path
    D: [[1, 0, 0, 0], [0, 0, 1, 0]]
    center: [10, 5]
    radius: 2
    dwell: 3
    reference: {type: spline, samples: 301, via: [[6, -1]], boundary: clamped}
  - network: star
    D: [[1, 0, 0, 0], [0, 0, 1, 0]]
    center: [0, 8]
    radius: 1.5
    dwell: 2
    reference:
      type: spline
      samples: 251
      boundary: clamped

noise:
  process: {distribution: uniform, half_width: 0.002}
  measurement: {distribution: uniform, half_width: 0.005}
  initial_error: {distribution: uniform, half_width: 1.0}

bounds:
  q_w: 0.004
  q_v: 0.00708    # >= 0.005 * sqrt(2) for sensor 3
  q_x: 2.0
  q_r: auto

trigger:
  dwell_mode: consecutive
