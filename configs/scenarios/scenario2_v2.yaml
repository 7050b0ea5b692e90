# Scenario 2, world v2 (issue 24): the v4 preset scenario2.yaml with a shorter low curb anchored at
# the garden fence and a drawn curb height, chosen on training seeds 400-419 with DWA-LiDAR and the
# expert only (docs/sweeps/issue24-worlds/: rule.md, candidates-2.yaml "L2.1"; docs/evaluation.md).
# Paper, Sec. IV: one dynamic human agent, a fence and a low curb. A sidewalk between a garden fence
# (left) and the road kerb (right); a low kerb (0.10-0.15 m, below the 0.35 m LiDAR plane) runs
# from the fence into the sidewalk, so the way round is to the right.
# A value written [lo, hi] is drawn per seed (trial) from this preset's own generator (its name).
name: scenario2_v2
description: one walking person on a sidewalk with a garden fence and a low curb across the path
bounds: [-4.0, 20.0, -5.0, 2.6]
start: {x: 0.0, y: [-0.2, 0.6], yaw: [-0.08, 0.08]}
goal: {x: [13.5, 14.5], y: [0.3, 1.3]}
timeout_s: 60.0
ground_default: grass
ground:
  - {kind: paving, y_min: -4.2, y_max: 2.4}
  - {kind: asphalt, y_min: -13.0, y_max: -4.2}
  - {kind: paving, y_min: -17.0, y_max: -13.0}
obstacles:
  - {kind: fence, x: 8.0, y: 2.45, length: 24.0, height: 1.1}
  # the low curb: 2.1 m from the fence (centre y 2.45 - 2.1/2, +-0.1 m); v4: 3.0 m at y 0.8-1.05
  - {kind: curb, x: [5.6, 6.6], y: [1.30, 1.50], yaw: 1.5708, length: 2.1, width: 0.35,
     height: [0.10, 0.15]}
  - {kind: curb, x: 8.0, y: -4.35, length: 30.0, width: 0.3}
  - {kind: lamp, x: -1.5, y: -3.7, yaw: -1.57}
  - {kind: lamp, x: 13.0, y: -3.7, yaw: -1.57}
decor:
  - {kind: box, x: 4.0, y: -6.0, length: 4.2, width: 1.8, height: 0.9, colour: [170, 30, 35]}
  - {kind: box, x: 3.8, y: -6.0, length: 2.2, width: 1.6, height: 1.45, colour: [60, 70, 85]}
  - {kind: box, x: 16.0, y: -6.0, length: 4.4, width: 1.8, height: 0.95, colour: [220, 220, 225]}
  - {kind: box, x: 15.8, y: -6.0, length: 2.3, width: 1.6, height: 1.5, colour: [60, 70, 85]}
  - {kind: tree, x: 1.0, y: 5.0}
  - {kind: tree, x: 8.0, y: 6.0}
  - {kind: tree, x: 15.0, y: 5.0}
  - {kind: wall, x: 8.0, y: 14.0, length: 22.0, width: 8.0, height: 9.0}
  - {kind: wall, x: 34.0, y: 12.0, length: 14.0, width: 10.0, height: 15.0, colour: [170, 170, 180]}
  - {kind: wall, x: 10.0, y: -20.0, length: 30.0, width: 8.0, height: 12.0, colour: [180, 120, 100]}
  - {kind: wall, x: 46.0, y: -8.0, length: 10.0, width: 14.0, height: 11.0, colour: [200, 175, 140]}
people:
  - state: walking
    path: [{x: [15.0, 18.0], y: [-2.4, -1.4]}, {x: -4.0, y: [-2.4, -1.0]}]
    speed: [1.0, 1.3]
    start_delay_s: [0.0, 4.0]
    reverse_probability: 0.3
    at_goal: stop
