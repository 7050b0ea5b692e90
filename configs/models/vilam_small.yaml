# ViLAM student of the CPU-sized sample teacher (configs/models/vanp_small.yaml), distilled by
# `vilam-viz distill`. The paper gives no LoRA rank, targets, lambda or schedule: these are the
# choices the README's method section explains. `make sample-student` trains
# recordings/models/sample_student/ with this preset on generated scenarios and oracle targets.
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
  use_history: true                     # n = 6 past frames at 4 Hz (the teacher's)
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
