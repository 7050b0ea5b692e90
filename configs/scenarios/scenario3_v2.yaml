# Scenario 3, world v2 (issue 24): the v4 preset scenario3.yaml unchanged but for its name (its own
# generator): on training seeds 400-419 DWA-LiDAR already lands in the paper's window with it
# (docs/sweeps/issue24-worlds/: rule.md, candidates-1.yaml "f1.8"; docs/evaluation.md).
# Paper, Sec. IV: several human agents, sitting and walking, a nested fence pillar (a pillar inside
# a square fence), chairs and tables: a synthetic cafe plaza.
# A value written [lo, hi] is drawn per seed (trial) from this preset's own generator (its name).
name: scenario3_v2
description: cafe plaza with people sitting at tables and walking, a fenced pillar, chairs and tables
bounds: [-4.0, 20.0, -6.0, 6.0]
start: {x: 0.0, y: [-0.3, 0.3], yaw: [-0.1, 0.1]}
goal: {x: [14.5, 15.5], y: [-0.5, 0.5]}
timeout_s: 60.0
ground_default: tiles
ground:
  - {kind: grass, y_min: 7.0, y_max: 40.0}
  - {kind: grass, y_min: -40.0, y_max: -7.0}
lighting:
  brightness: [0.8, 0.95]
  colour_cast: [1.05, 1.0, 0.92]
obstacles:
  - {kind: fence_pillar, x: [7.0, 8.0], y: [-0.4, 0.4], length: 1.8, width: 0.5}  # ring side 1.8 m
  - {kind: table, x: [3.8, 4.2], y: [2.7, 3.0]}
  - {kind: table, x: [10.3, 10.8], y: [-3.1, -2.8]}
  - {kind: table, x: 13.0, y: [2.9, 3.2], length: 1.2, width: 0.8}
  - {kind: chair, x: 4.0, y: 3.75, yaw: -1.5708}
  - {kind: chair, x: 10.5, y: -2.05, yaw: -1.5708, probability: 0.7}
  - {kind: chair, x: 11.35, y: -3.0, yaw: 3.1416}
  - {kind: chair, x: 13.0, y: 3.95, yaw: -1.5708, probability: 0.6}
  - {kind: chair, x: [6.5, 7.5], y: 4.6, yaw: [-0.5, 0.5], probability: 0.5}
  - {kind: box, x: 17.5, y: -3.5, length: 0.9, width: 0.6, height: 1.0, colour: [90, 120, 70]}
decor:
  - {kind: pillar, x: -1.0, y: 6.0, length: 0.6, height: 4.0}
  - {kind: pillar, x: 9.0, y: 6.0, length: 0.6, height: 4.0}
  - {kind: pillar, x: 19.0, y: 6.0, length: 0.6, height: 4.0}
  - {kind: pillar, x: 4.0, y: -6.0, length: 0.6, height: 4.0}
  - {kind: pillar, x: 14.0, y: -6.0, length: 0.6, height: 4.0}
  - {kind: tree, x: 5.0, y: 9.0}
  - {kind: tree, x: 15.0, y: 9.5}
  - {kind: wall, x: 10.0, y: 16.0, length: 30.0, width: 8.0, height: 10.0, colour: [205, 190, 160]}
  - {kind: wall, x: 10.0, y: -16.0, length: 30.0, width: 8.0, height: 10.0, colour: [170, 150, 140]}
  - {kind: wall, x: 40.0, y: 0.0, length: 10.0, width: 26.0, height: 12.0, colour: [180, 180, 190]}
people:
  - {state: sitting, path: [{x: 3.25, y: [2.7, 3.0]}], yaw: 0.0}
  - {state: sitting, path: [{x: 4.75, y: [2.7, 3.0]}], yaw: 3.1416, probability: 0.8}
  - {state: sitting, path: [{x: 9.65, y: [-3.1, -2.8]}], yaw: 0.0}
  - {state: sitting, path: [{x: 13.0, y: 2.2}], yaw: 1.5708, probability: 0.8}
  - {state: standing, path: [{x: [15.5, 16.5], y: [2.0, 2.6]}], yaw: 3.0}
  - state: walking
    path: [{x: [16.0, 18.0], y: [0.8, 1.6]}, {x: -4.0, y: [0.8, 1.8]}]
    speed: [0.9, 1.2]
    start_delay_s: [0.0, 5.0]
    at_goal: stop
  - state: walking
    path: [{x: [9.0, 10.0], y: 6.5}, {x: [9.0, 10.0], y: -6.5}]
    speed: [1.0, 1.3]
    start_delay_s: [4.0, 9.0]
    reverse_probability: 0.5
    at_goal: stop
