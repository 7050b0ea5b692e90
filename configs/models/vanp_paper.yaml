# VANP as published (Nazeri et al., IROS 2024; github.com/mhnazeri/VANP conf/config_pretext.yaml):
# ResNet-50 at 98x126 (HxW), n = 6 history frames at 4 Hz, d_model 512, 4 heads, FF 1024, 4 layers.
# These equal the config models' defaults; listed here so the preset reads on its own.
model:
  type: vanp
  image_height: 98
  image_width: 126
  obs_len: 6
  history_rate_hz: 4.0
  feature_size: 512
  backbone: {depth: 50, width: 64, zero_init_residual: true}
  history: {nhead: 4, dim_feedforward: 1024, num_layers: 4, dropout: 0.4, n_registers: 4}
  action: {d_model: 128, nhead: 4, dim_feedforward: 1024, num_layers: 4, dropout: 0.4,
           n_registers: 4, pred_len: 20, action_size: 2}
  projector: {hidden_dim: 1024, out_dim: 1024}
  attention: vanp
  # runtime auto: the backbone pass in OpenVINO, else ONNX Runtime, else torch (whichever extra
  # is installed; docs/models.md has the measurements). precision auto: int8 where that runtime
  # runs it (not torch) and the quantized maps are within 0.02 / cosine 0.999 of float32 on
  # calibration frames at load (a replay's first frames; else the sample recording's), else
  # bfloat16 on CPUs with native bf16 (AMX / AVX512-BF16), float32 elsewhere; the run's notes
  # say which ran. Set float32 for bit-exact maps.
  inference: {precision: auto, channels_last: true, runtime: auto}
  seed: 0
student:
  rank: 8
  alpha: 16.0
  dropout: 0.05
  backbone_targets: ["layer4.*"]
  transformer_targets: ["layers.*.self_attn", "layers.*.linear1", "layers.*.linear2"]
  train_map_head: true
pretrain:
  epochs: 200
  batch_size: 128
  lr: 0.0005
  weight_decay: 0.03
  grad_clip: 1.0
  goal_weight: 0.7
  sim_coeff: 25.0
  std_coeff: 0.5
  cov_coeff: 25.0
  sample_rate_hz: 4.0
  goal_future_index: 12
  freeze_backbone: false
  seed: 1372
