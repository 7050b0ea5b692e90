# `vilam-viz replay` defaults. Every key is a ReplayConfig field (vilam_viz/replay/config.py);
# Each run writes the whole resolved config (planners included) to RUN_DIR/config.yaml.
name: replay
models:
  teacher:
    # VANP .pth or project checkpoint; null = RANDOM weights. The default is the project's small
    # teacher pretrained on SYNTHETIC scenarios (make sample-teacher), not VANP's own weights.
    checkpoint: recordings/models/sample_teacher
    preset: configs/models/vanp_small.yaml
    map: default                  # the model's `attention` (VANP: channel mean of layer4)
  students:                       # name = map key = method name; adapters: null = an UNTRAINED
    #                               stand-in (the teacher's weights). Defaults: the sample students
    #                               distilled toward the ground-truth ORACLE (make sample-student)
    vilam: {adapters: recordings/models/sample_student}
    vilam_no_history: {adapters: recordings/models/sample_student_no_history, use_history: false}
    # the ablation of the target: the same student distilled toward the people-only oracle-gt-v1
    # (computed only when a method or variant uses it: --variants full,no_history,people_only)
    vilam_people_only: {adapters: recordings/models/sample_student_people_only}
  torch_threads: 1
vlm:
  source: auto                    # cache (annotations) > oracle (synthetic ground truth) > none
  annotations: null
  every_s: 0.25                   # oracle: one frame scored per period, held in between
  max_age_s: 0.5                  # a held annotation older than this is drawn and flagged stale
  oracle: {model: oracle-scene-v1}  # the scene-aware oracle (people, curbs, obstacles, dead ends);
  #                                   oracle-gt-v1 = people only (the ablation)
methods:
  run: [dwa_lidar, vlm_online, vanp, vilam]
  specs:
    vilam_people_only: {planner: social, map: vilam_people_only}
variants:                         # --variants full,no_history,people_only (the ablation rows of
  full: {}                        # `vilam-viz compare` and `export`)
  no_history: {vilam: vilam_no_history}
  people_only: {vilam: vilam_people_only}
goal:
  source: auto                    # the recording's goal topic, else where the human was 5 s later
  future_s: 5.0
rerun:
  image: recorded                 # log the recording's own JPEG bytes (no re-encoding)
  panels: [[teacher, vanp], [vlm, vlm_online], [vilam, vilam]]
  max_candidates: 48
  candidate_points: 10
  world_candidates_method: vilam
  world_max_candidates: 24
export:
  keyframe_every_s: 0.5
pipeline:                         # how the offline replay overlaps its stages (docs/replay.md)
  prefetch: true                  # decode, goal, models, VLM target ahead in a thread; false = sequential
  batch_frames: 8                 # frames per batched backbone pass; 1 = bit-exact to sequential
  sink_process: auto              # the Rerun sink in a child process: true, false, auto (long replays)
  sink_process_frames: 300        # auto: the child from this many frames on
  perception_process: auto        # decode, models, VLM target in a child process: true, false, auto
  perception_process_frames: 300  # auto: the child from this many frames on
