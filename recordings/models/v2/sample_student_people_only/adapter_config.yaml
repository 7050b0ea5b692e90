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
  attention: motion
  motion_upscale: 2
  inference:
    precision: float32
    channels_last: false
    runtime: auto
  use_history: true
  seed: 0
base_fingerprint: 6d62898e89ad2a9a2d5a422e6586bdeb93d397932e8587237c461ce33e7394c0
