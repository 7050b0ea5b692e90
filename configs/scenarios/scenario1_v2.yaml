# Scenario 1, world v2 (issue 24): the v4 preset scenario1.yaml with the crossing walker timed to the
# robot and yielding less to it, chosen on training seeds 400-419 with DWA-LiDAR and the expert only
# (docs/sweeps/issue24-worlds/: rule.md, candidates-1.yaml "a1.75"; docs/evaluation.md).
# Paper, Sec. IV: one dynamic human agent crossing the robot's path, plus static obstacles.
# A value written [lo, hi] is drawn per seed (trial) from this preset's own generator (its name).
name: scenario1_v2
description: one walking person crossing the robot's path, with crates and a pillar beside the path
bounds: [-4.0, 20.0, -6.5, 6.5]
start: {x: 0.0, y: [-0.3, 0.3], yaw: [-0.1, 0.1]}
goal: {x: [13.5, 14.5], y: [-0.6, 0.6]}
timeout_s: 60.0
ground_default: grass
ground:
  - {kind: paving, y_min: -3.5, y_max: 3.5}
  - {kind: asphalt, y_min: -15.0, y_max: -8.0}
  - {kind: paving, y_min: -18.0, y_max: -15.0}
obstacles:
  - {kind: box, x: [3.6, 4.4], y: [1.1, 1.6], yaw: [-0.3, 0.3]}
  - {kind: box, x: [9.0, 10.0], y: [-1.7, -1.1], yaw: [-0.3, 0.3], length: 0.6, width: 0.6, height: 0.9}
  - {kind: pillar, x: [6.0, 7.0], y: [2.4, 2.8]}
  - {kind: box, x: [12.0, 13.0], y: [2.0, 2.6], colour: [60, 110, 160], height: 1.0, length: 0.7, width: 0.7}
decor:
  - {kind: tree, x: -2.0, y: 5.0}
  - {kind: tree, x: 4.0, y: 5.5}
  - {kind: tree, x: 10.0, y: 5.0}
  - {kind: tree, x: 16.0, y: 5.5}
  - {kind: tree, x: 23.0, y: 5.0}
  - {kind: lamp, x: 2.0, y: -4.0, yaw: 1.57}
  - {kind: lamp, x: 12.0, y: -4.0, yaw: 1.57}
  - {kind: bench, x: 3.0, y: -4.6}
  - {kind: wall, x: 10.0, y: 24.0, length: 16.0, width: 8.0, height: 10.0}
  - {kind: wall, x: 30.0, y: 22.0, length: 14.0, width: 8.0, height: 14.0, colour: [170, 170, 180]}
  - {kind: wall, x: 48.0, y: 0.0, length: 8.0, width: 20.0, height: 12.0, colour: [200, 175, 140]}
  - {kind: wall, x: 20.0, y: -24.0, length: 24.0, width: 8.0, height: 9.0, colour: [180, 120, 100]}
people:
  - state: walking
    path: [{x: [7.0, 9.5], y: -6.0}, {x: [7.0, 9.5], y: 6.5}]
    speed: [1.0, 1.3]
    start_delay_s: 0.0            # v4: [2.0, 5.5] s from t = 0
    trigger_x: [2.0, 4.0]         # it sets off when the robot's x reaches this (m)
    reverse_probability: 0.5
    at_goal: stop
crowd:
  a_robot: 1.75                   # how hard walkers keep off the robot, m/s^2 (v4: 3.5)
