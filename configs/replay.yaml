# `vilam-viz replay` defaults. Every key is a ReplayConfig field (vilam_viz/replay/config.py);
# Each run writes the whole resolved config (planners included) to RUN_DIR/config.yaml.
name: replay
models:
  teacher:
    checkpoint: null              # VANP .pth or project checkpoint; null = RANDOM weights (a stand-in)
    preset: configs/models/vanp_small.yaml
    map: default                  # the model's `attention` (VANP: channel mean of layer4)
  students:                       # name = map key = method name
    vilam: {adapters: null}       # no adapters: an UNTRAINED stand-in (the teacher's weights)
    vilam_no_history: {adapters: null, use_history: false}
  torch_threads: 1
vlm:
  source: auto                    # cache (annotations) > oracle (synthetic ground truth) > none
  annotations: null
  every_s: 0.25                   # oracle: one frame scored per period, held in between
  max_age_s: 0.5                  # a held annotation older than this is drawn and flagged stale
methods:
  run: [dwa_lidar, vlm_online, vanp, vilam]
variants:                         # --variants full,no_history
  full: {}
  no_history: {vilam: vilam_no_history}
goal:
  source: auto                    # the recording's goal topic, else where the human was 5 s later
  future_s: 5.0
rerun:
  image: recorded                 # log the recording's own JPEG bytes (no re-encoding)
  panels: [[teacher, vanp], [vlm, vlm_online], [vilam, vilam]]
  max_candidates: 63
  candidate_points: 10
  world_candidates_method: vilam
  world_max_candidates: 24
export:
  keyframe_every_s: 0.5
