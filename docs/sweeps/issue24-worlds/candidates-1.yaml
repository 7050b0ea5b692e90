# Issue 24, stage 1 (coarse): candidate worlds, each the v4 preset configs/scenarios/scenario<N>.yaml
# with these edits (sweep.py apply_edits: `a.0.b: v` sets, `a+: [...]` appends), named scenario<N>_v2.
# Every candidate of a scenario carries the same "common" edits (knobs the paper names that neither
# DWA-LiDAR nor the expert can see: the curb's height, scenario 4's light swing), so the candidates
# differ in the calibrated knob only. Rule: rule.md.
seeds: {first: 400, trials: 20}
scenarios:
  1:
    # the crossing walker starts when the robot's x reaches [2, 4] m (no delay after it), and
    # yields to the robot with the strength crowd.a_robot (v4: 3.5 m/s^2; a distracted walker less)
    a1.0: {people.0.trigger_x: [2.0, 4.0], people.0.start_delay_s: 0.0, crowd.a_robot: 1.0}
    a1.75: {people.0.trigger_x: [2.0, 4.0], people.0.start_delay_s: 0.0, crowd.a_robot: 1.75}
    a2.5: {people.0.trigger_x: [2.0, 4.0], people.0.start_delay_s: 0.0, crowd.a_robot: 2.5}
  2:
    # the low curb (obstacle 1) runs from the garden fence (y 2.45) into the sidewalk: length L,
    # centre y 2.45 - L/2 (+-0.1 m per trial), height 0.10-0.15 m (always below the 0.35 m scan)
    L2.4: {obstacles.1.length: 2.4, obstacles.1.y: [1.15, 1.35], obstacles.1.height: [0.10, 0.15]}
    L2.0: {obstacles.1.length: 2.0, obstacles.1.y: [1.35, 1.55], obstacles.1.height: [0.10, 0.15]}
    L1.6: {obstacles.1.length: 1.6, obstacles.1.y: [1.55, 1.75], obstacles.1.height: [0.10, 0.15]}
  3:
    # the nested fence pillar's ring (obstacle 0): side length (v4 1.8 m); sequential (rule.md)
    f1.8: {obstacles.0.length: 1.8}
    f2.2: {obstacles.0.length: 2.2}
    f1.4: {obstacles.0.length: 1.4}
  4:
    # every walker yields with crowd.a_robot (v4 3.5); the light swing drawn per trial 0.30-0.50
    a1.0: {crowd.a_robot: 1.0, lighting.brightness_amplitude: [0.30, 0.50]}
    a1.75: {crowd.a_robot: 1.75, lighting.brightness_amplitude: [0.30, 0.50]}
    a2.5: {crowd.a_robot: 2.5, lighting.brightness_amplitude: [0.30, 0.50]}
