# ViLAM "without image sequence" (the paper's ablation): vilam_small.yaml with the student fed the
# current frame only, in training and at inference (model.use_history = false). Everything else
# equals vilam_small.yaml, so the two differ only in what the history encoder sees.
# `make sample-student` trains recordings/models/sample_student_no_history/ with it.
student:
  rank: 4
  alpha: 8.0
  dropout: 0.05
  backbone_targets: ["layer4.*"]        # the last stage, where the map is read
  transformer_targets: ["layers.*.self_attn", "layers.*.linear1", "layers.*.linear2"]
  train_map_head: true                  # the history-conditioned channel weights (new head)
  attention: motion                     # A_vilam = the history map + the newest frame's locations
                                        # attending to every history frame's locations (MotionHead)
  motion_upscale: 2                     # the motion map on a 2x finer grid than layer4's (8x8 at
                                        # 98x126): chosen on training seeds (docs/distillation.md)
  use_history: false                    # the ablation: the newest frame only (repeated n times)
distill:
  lambda_vlm: 0.8                       # chosen on training seeds with the map grid and data (docs/distillation.md)
  similarity: cosine                    # L_s = 1 - cos (the paper's definition); or ssim
  epochs: 12
  batch_size: 32
  lr: 0.002
  weight_decay: 0.01
  grad_clip: 1.0
  schedule: cosine
  warmup_steps: 10
  val_fraction: 0.25
  cache_frozen: true
  threads: 1                            # on the shared 2-core machine 1 thread beat 2 (benchmarks/distill.py)
  keep_checkpoints: 2
  seed: 0
