model: null
student:
  rank: 4
  alpha: 8.0
  dropout: 0.05
  backbone_targets:
  - layer4.*
  transformer_targets:
  - layers.*.self_attn
  - layers.*.linear1
  - layers.*.linear2
  train_map_head: true
  attention: motion
  use_history: true
  motion_upscale: 2
distill:
  lambda_vlm: 0.8
  similarity: cosine
  ssim_sigma: 1.5
  epochs: 12
  batch_size: 32
  lr: 0.002
  betas:
  - 0.9
  - 0.999
  eps: 1.0e-08
  weight_decay: 0.01
  grad_clip: 1.0
  schedule: cosine
  warmup_steps: 10
  val_fraction: 0.25
  val_recordings:
  - scenario1-trial208
  - scenario2-trial208
  - scenario3-trial208
  - scenario4-trial208
  - scenario1-trial209
  - scenario2-trial209
  - scenario3-trial209
  - scenario4-trial209
  annotation_model: null
  prompt_version: null
  vlm_config: null
  cache_frozen: true
  threads: 1
  keep_checkpoints: 2
  seed: 0
