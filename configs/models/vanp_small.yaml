# A CPU-sized VANP for the embedded default: ResNet-18 layout at a quarter of the width
# (16-32-64-128 channels), 128-d history Transformer with 2 layers; same input size, history
# length and rate, loss form and optimiser as the paper preset. VICReg coefficients are
# VICReg's own (25/25/1), not VANP's 25/0.5/25: with VANP's, the pretext loss fell by collapsing
# the embeddings to a constant on the simulator's recordings (variance term 1.96 of at most 2
# after 3 epochs). The sample teacher in recordings/models/sample_teacher/ is this preset
# trained by `make sample-teacher`.
model:
  type: vanp
  image_height: 98
  image_width: 126
  obs_len: 6
  history_rate_hz: 4.0
  feature_size: 128
  backbone: {depth: 18, width: 16, zero_init_residual: true}
  history: {nhead: 4, dim_feedforward: 256, num_layers: 2, dropout: 0.1, n_registers: 4}
  action: {d_model: 64, nhead: 4, dim_feedforward: 128, num_layers: 2, dropout: 0.1,
           n_registers: 4, pred_len: 20, action_size: 2}
  projector: {hidden_dim: 256, out_dim: 256}
  attention: vanp
  inference: {precision: float32, channels_last: false}
  seed: 0
student:
  rank: 4
  alpha: 8.0
  dropout: 0.05
  backbone_targets: ["layer4.*"]
  transformer_targets: ["layers.*.self_attn", "layers.*.linear1", "layers.*.linear2"]
  train_map_head: true
pretrain:
  epochs: 6
  batch_size: 32
  lr: 0.001
  weight_decay: 0.03
  grad_clip: 1.0
  goal_weight: 0.7
  sim_coeff: 25.0
  std_coeff: 25.0
  cov_coeff: 1.0
  sample_rate_hz: 4.0
  goal_future_index: 12
  freeze_backbone: false
  seed: 1372
