synthetic: true
seed: 0
format: ros1
duration_s: 15.0
recording: scenario2_seed0.bag
scenario:
  name: scenario2
  description: one walking person on a sidewalk with a garden fence and a low curb
    across the path
  bounds:
  - -4.0
  - 20.0
  - -5.0
  - 2.6
  start:
    x: 0.0
    y:
    - -0.2
    - 0.6
    yaw:
    - -0.08
    - 0.08
  goal:
    x:
    - 13.5
    - 14.5
    y:
    - 0.3
    - 1.3
  goal_tolerance: 0.5
  timeout_s: 60.0
  freeze_s: 12.0
  freeze_progress_m: 0.3
  ground_default: grass
  ground:
  - kind: paving
    y_min: -4.2
    y_max: 2.4
  - kind: asphalt
    y_min: -13.0
    y_max: -4.2
  - kind: paving
    y_min: -17.0
    y_max: -13.0
  obstacles:
  - kind: fence
    x: 8.0
    y: 2.45
    yaw: 0.0
    length: 24.0
    width: null
    height: 1.1
    colour: null
    probability: 1.0
  - kind: curb
    x:
    - 5.6
    - 6.6
    y:
    - 0.8
    - 1.05
    yaw: 1.5708
    length: 3.0
    width: 0.35
    height: null
    colour: null
    probability: 1.0
  - kind: curb
    x: 8.0
    y: -4.35
    yaw: 0.0
    length: 30.0
    width: 0.3
    height: null
    colour: null
    probability: 1.0
  - kind: lamp
    x: -1.5
    y: -3.7
    yaw: -1.57
    length: null
    width: null
    height: null
    colour: null
    probability: 1.0
  - kind: lamp
    x: 13.0
    y: -3.7
    yaw: -1.57
    length: null
    width: null
    height: null
    colour: null
    probability: 1.0
  decor:
  - kind: box
    x: 4.0
    y: -6.0
    yaw: 0.0
    length: 4.2
    width: 1.8
    height: 0.9
    colour:
    - 170
    - 30
    - 35
    probability: 1.0
  - kind: box
    x: 3.8
    y: -6.0
    yaw: 0.0
    length: 2.2
    width: 1.6
    height: 1.45
    colour:
    - 60
    - 70
    - 85
    probability: 1.0
  - kind: box
    x: 16.0
    y: -6.0
    yaw: 0.0
    length: 4.4
    width: 1.8
    height: 0.95
    colour:
    - 220
    - 220
    - 225
    probability: 1.0
  - kind: box
    x: 15.8
    y: -6.0
    yaw: 0.0
    length: 2.3
    width: 1.6
    height: 1.5
    colour:
    - 60
    - 70
    - 85
    probability: 1.0
  - kind: tree
    x: 1.0
    y: 5.0
    yaw: 0.0
    length: null
    width: null
    height: null
    colour: null
    probability: 1.0
  - kind: tree
    x: 8.0
    y: 6.0
    yaw: 0.0
    length: null
    width: null
    height: null
    colour: null
    probability: 1.0
  - kind: tree
    x: 15.0
    y: 5.0
    yaw: 0.0
    length: null
    width: null
    height: null
    colour: null
    probability: 1.0
  - kind: wall
    x: 8.0
    y: 14.0
    yaw: 0.0
    length: 22.0
    width: 8.0
    height: 9.0
    colour: null
    probability: 1.0
  - kind: wall
    x: 34.0
    y: 12.0
    yaw: 0.0
    length: 14.0
    width: 10.0
    height: 15.0
    colour:
    - 170
    - 170
    - 180
    probability: 1.0
  - kind: wall
    x: 10.0
    y: -20.0
    yaw: 0.0
    length: 30.0
    width: 8.0
    height: 12.0
    colour:
    - 180
    - 120
    - 100
    probability: 1.0
  - kind: wall
    x: 46.0
    y: -8.0
    yaw: 0.0
    length: 10.0
    width: 14.0
    height: 11.0
    colour:
    - 200
    - 175
    - 140
    probability: 1.0
  people:
  - state: walking
    path:
    - x:
      - 15.0
      - 18.0
      y:
      - -2.4
      - -1.4
    - x: -4.0
      y:
      - -2.4
      - -1.0
    speed:
    - 1.0
    - 1.3
    start_delay_s:
    - 0.0
    - 4.0
    at_goal: stop
    yaw: 0.0
    height:
    - 1.6
    - 1.85
    probability: 1.0
    reverse_probability: 0.3
    chair: true
  crowd:
    tau: 0.5
    radius: 0.25
    a_person: 2.1
    b_person: 0.3
    a_obstacle: 4.0
    b_obstacle: 0.2
    a_robot: 3.5
    b_robot: 0.45
    robot_radius: 0.55
    anisotropy: 0.35
    keep_right: 0.6
    max_speed_factor: 1.3
    stuck_s: 1.0
    detour_s: 2.5
    waypoint_tolerance: 0.4
  lighting:
    brightness: 1.0
    gamma: 1.0
    colour_cast:
    - 1.0
    - 1.0
    - 1.0
    noise_std: 0.0
    brightness_amplitude: 0.0
    brightness_period_s: 12.0
    sun_azimuth: 2.2
    sun_elevation: 0.8
    ambient: 0.55
    shadows:
      enabled: false
      strength: 0.45
      scale_m: 3.0
      coverage: 0.45
      velocity:
      - 0.6
      - 0.25
    sky_top:
    - 120
    - 165
    - 215
    sky_horizon:
    - 205
    - 220
    - 232
  camera:
    width: 640
    height: 480
    fx: 615.0
    fy: 615.0
    cx: 320.0
    cy: 240.0
    x: 0.35
    y: 0.0
    z: 0.6
    pitch: 0.15
    yaw: 0.0
  robot:
    v_max: 1.0
    v_min: 0.0
    w_max: 2.0
    a_max: 3.0
    alpha_max: 6.0
    length: 0.99
    width: 0.67
  lidar:
    height: 0.35
    angle_min: -2.35619449
    angle_max: 2.35619449
    beams: 541
    range_min: 0.1
    range_max: 20.0
    noise_std: 0.01
  rates:
    camera_hz: 10.0
    odom_hz: 30.0
    jpeg_quality: 60
  render:
    texture_m_per_px: 0.025
    fog_start_m: 14.0
    fog_end_m: 60.0
    max_distance_m: 45.0
    antialias: true
  expert:
    v_pref: 0.8
    horizon_s: 3.0
    dt: 0.2
    n_v: 7
    n_w: 15
    replan_s: 0.2
    w_max: 1.2
    grid_m: 0.1
    clearance: 0.12
    person_clearance: 0.35
    personal_space: 0.9
    front_space: 1.4
    w_goal: 1.0
    w_heading: 0.6
    w_people: 4.0
    w_right: 1.5
    w_clear: 0.6
    w_smooth: 0.6
    slow_radius: 1.5
