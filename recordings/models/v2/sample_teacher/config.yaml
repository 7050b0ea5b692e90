model:
  type: vanp
  image_height: 98
  image_width: 126
  mean:
  - 0.485
  - 0.456
  - 0.406
  std:
  - 0.229
  - 0.224
  - 0.225
  obs_len: 6
  history_rate_hz: 4.0
  feature_size: 128
  backbone:
    depth: 18
    width: 16
    zero_init_residual: true
  history:
    nhead: 4
    dim_feedforward: 256
    num_layers: 2
    dropout: 0.1
    n_registers: 4
  action:
    d_model: 64
    nhead: 4
    dim_feedforward: 128
    num_layers: 2
    dropout: 0.1
    n_registers: 4
    pred_len: 20
    action_size: 2
  projector:
    hidden_dim: 256
    out_dim: 256
  attention: vanp
  motion_upscale: 1
  inference:
    precision: float32
    channels_last: false
    runtime: auto
  use_history: true
  seed: 0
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
  attention: null
  use_history: null
  motion_upscale: null
pretrain:
  epochs: 5
  batch_size: 32
  lr: 0.001
  betas:
  - 0.9
  - 0.999
  eps: 1.0e-08
  weight_decay: 0.03
  grad_clip: 1.0
  goal_weight: 0.7
  sim_coeff: 25.0
  std_coeff: 25.0
  cov_coeff: 1.0
  sample_rate_hz: 4.0
  goal_future_index: 12
  min_future_motion_m: 0.0
  freeze_backbone: false
  augment:
    enabled: true
    brightness: 0.4
    contrast: 0.4
    grayscale_p: 0.2
    max_shift: 0.08
  keep_checkpoints: 2
  seed: 1372
