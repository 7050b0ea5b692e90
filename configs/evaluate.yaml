# `vilam-viz evaluate` defaults: the paper's table (4 scenarios × 10 trials × 5 methods, plus two
# rows of ViLAM: toward the people-only target, and with the paper's soc = max) in closed
# loop on the project's SIMULATED scenarios. Every key is an EvaluateConfig field
# (vilam_viz/evaluate/config.py); each run writes the resolved config to OUT/config.yaml.
#   models:     the sample teacher (the project's small VANP pretrained on synthetic scenarios,
#               not VANP's weights) and the sample ViLAM students distilled from it
#   vlm_online: the ground-truth ORACLE's frontier scores (a stand-in for an online VLM such as
#               CoNVOI, not a VLM), queried every query_period_s, answered latency_s later
#   human path: the simulator's expert driver (a stand-in for the human teleoperator)
name: eval
scenarios: [1, 2, 3, 4]
trials: 10                        # seeds first_seed .. first_seed+9: the presets' ten trials
first_seed: 0
workers: 1                        # --workers N: episodes in N processes
control_hz: 10.0                  # one plan per camera frame (the sim renders at 10 Hz); VANP's
                                  # history is sampled at 4 Hz from that stream by the models
time_limit_s: null                # null: the scenario's timeout_s (60 s)
models:
  teacher:
    checkpoint: recordings/models/sample_teacher
  students:
    vilam: {adapters: recordings/models/sample_student}
    vilam_no_history: {adapters: recordings/models/sample_student_no_history, use_history: false}
    # the ablation of the target: the same student distilled toward the people-only oracle-gt-v1
    vilam_people_only: {adapters: recordings/models/sample_student_people_only}
  torch_threads: 1
vlm:
  source: oracle
  oracle: {model: oracle-scene-v1}  # vlm_online's target: the scene-aware oracle (issue 12)
vlm_online:
  query_period_s: 2.0
  latency_s: 2.0
methods:
  run: [dwa_lidar, vlm_online, vanp, vilam_no_history, vilam, vilam_people_only, vilam_paper_soc]
  specs:
    vilam_people_only: {planner: social, map: vilam_people_only}
    vilam_paper_soc: {planner: social_paper, map: vilam}   # ViLAM with the paper's soc = max
  planners:
    social_paper: {}              # layered over configs/planner/social_paper.yaml
    # layered over configs/planner/social.yaml: the closed loop prices speed (1 - v/v_max), chosen
    # in round 4 on training seeds (docs/planner.md); waiting cost nothing before (v1-v3 tables).
    # Open-loop replay keeps social.yaml as it is (no speed term)
    social: {weights: {velocity: 0.3}}
metrics:
  failed_time: duration           # the paper's caption: averages include failed trials
rerun:
  enabled: true
  image_every: 3                  # camera + map at 3.3 Hz, candidates/poses every step
  image_scale: 0.5
  jpeg_quality: 60
  render_blind: false             # dwa_lidar / vlm_online episodes: no camera image (not needed)
figures:
  formats: [png, pdf]
  all_trials: true
