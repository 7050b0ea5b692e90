# Scenario 4, world v2 (issue 24): the v4 preset scenario4.yaml with walkers that yield less to the
# robot and a light swing drawn per trial, chosen on training seeds 400-419 with DWA-LiDAR and the
# expert only (docs/sweeps/issue24-worlds/: rule.md, candidates-1.yaml "a1.0"; docs/evaluation.md).
# Paper, Sec. IV: several human agents walking under changing light. Dusk on a promenade:
# brightness swings, long drifting shadows, a warm cast and low-light noise.
# A value written [lo, hi] is drawn per seed (trial) from this preset's own generator (its name).
name: scenario4_v2
description: several people walking both ways and across, under changing light and moving shadows
bounds: [-4.0, 20.0, -5.5, 5.5]
start: {x: 0.0, y: [-0.3, 0.3], yaw: [-0.1, 0.1]}
goal: {x: [13.5, 14.5], y: [-0.6, 0.6]}
timeout_s: 60.0
ground_default: grass
ground:
  - {kind: paving, y_min: -3.5, y_max: 3.5}
lighting:
  brightness: [0.55, 0.8]
  brightness_amplitude: [0.30, 0.50]   # the swing, drawn per trial (v4: 0.35)
  brightness_period_s: [8.0, 14.0]
  gamma: [1.05, 1.3]
  colour_cast: [1.08, 0.96, 0.84]
  noise_std: 5.0
  sun_elevation: 0.45
  sun_azimuth: [1.8, 2.6]
  sky_top: [95, 120, 170]
  sky_horizon: [225, 190, 160]
  shadows: {enabled: true, strength: 0.5, scale_m: 3.0, coverage: 0.45, velocity: [0.7, 0.3]}
obstacles:
  - {kind: bench, x: [5.5, 6.5], y: 3.2}
  - {kind: lamp, x: 9.0, y: -3.2, yaw: 1.57}
  - {kind: lamp, x: 1.0, y: 3.2, yaw: -1.57}
  - {kind: box, x: [11.5, 12.5], y: 3.0, length: 0.6, width: 0.6, height: 0.9, colour: [50, 90, 60]}
decor:
  - {kind: tree, x: -1.0, y: 5.5}
  - {kind: tree, x: 6.0, y: -5.8}
  - {kind: tree, x: 12.0, y: 6.0}
  - {kind: tree, x: 19.0, y: -6.0}
  - {kind: wall, x: 12.0, y: 18.0, length: 26.0, width: 8.0, height: 11.0, colour: [190, 160, 140]}
  - {kind: wall, x: 12.0, y: -18.0, length: 26.0, width: 8.0, height: 9.0, colour: [160, 160, 175]}
  - {kind: wall, x: 42.0, y: 2.0, length: 10.0, width: 24.0, height: 14.0}
people:
  - state: walking
    path: [{x: [15.0, 17.0], y: [-1.6, -0.6]}, {x: -4.0, y: [-1.6, -0.6]}]
    speed: [1.0, 1.3]
    start_delay_s: [0.0, 3.0]
    at_goal: stop
  - state: walking
    path: [{x: [2.5, 3.5], y: [1.2, 2.2]}, {x: 20.0, y: [1.2, 2.2]}]
    speed: [0.5, 0.7]
    start_delay_s: [0.0, 1.0]
    at_goal: stop
  - state: walking
    path: [{x: [8.5, 9.5], y: -5.5}, {x: [8.5, 9.5], y: 5.5}]
    speed: [1.0, 1.3]
    start_delay_s: [3.0, 8.0]
    reverse_probability: 0.5
    at_goal: stop
  - state: walking
    path: [{x: [17.0, 19.0], y: [1.0, 2.5]}, {x: -4.0, y: [0.5, 2.0]}]
    speed: [0.9, 1.2]
    start_delay_s: [2.0, 6.0]
    at_goal: stop
  - state: walking
    path: [{x: [12.5, 13.5], y: 5.5}, {x: [12.5, 13.5], y: -5.5}]
    speed: [0.9, 1.2]
    start_delay_s: [8.0, 14.0]
    reverse_probability: 0.5
    probability: 0.5
    at_goal: stop
crowd:
  a_robot: 1.0                    # how hard walkers keep off the robot, m/s^2 (v4: 3.5)
