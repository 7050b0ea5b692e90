"""Train stage: datasets from recordings and annotations, VANP pretext training and ViLAM
distillation, with run folders, checkpoints and resume (see docs/architecture.md)."""
