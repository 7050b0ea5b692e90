# ViLAM student of a paper-size VANP teacher (ResNet-50 at 98x126, n = 6; configs/models/vanp_paper.yaml):
# the default preset of `vilam-viz distill`. The paper gives no LoRA rank, targets, lambda or
# schedule; the README's method section says what these are and why.
student:
  rank: 8
  alpha: 16.0
  dropout: 0.05
  backbone_targets: ["layer4.*"]
  transformer_targets: ["layers.*.self_attn", "layers.*.linear1", "layers.*.linear2"]
  train_map_head: true
  attention: history
  use_history: true
distill:
  lambda_vlm: 0.5
  similarity: cosine
  epochs: 20
  batch_size: 64
  lr: 0.001
  weight_decay: 0.01
  grad_clip: 1.0
  schedule: cosine
  warmup_steps: 100
  val_fraction: 0.2
  cache_frozen: true
  keep_checkpoints: 2
  seed: 0
