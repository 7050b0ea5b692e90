"""A tiny pretraining run for the torchrun test, trained through ddp_distill.py's
`pretrain=OUT` spec (gloo, CPU, the same launch as the distillation runs: a launch's processes
cost seconds of imports each). Smooth synthetic views along seeded trajectories, made here on
every rank. `main(OUT, K)` stops every rank after epoch K's checkpoint (`Stopped`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from vilam_viz.models.configuration_vanp import (
    ActionEncoderConfig,
    BackboneConfig,
    HistoryEncoderConfig,
    PretrainConfig,
    ProjectorConfig,
    VanpConfig,
    VanpPreset,
)
from vilam_viz.train.datasets import RecordingFrames
from vilam_viz.train.pretrain import pretrain

H, W = 56, 72


class Stopped(Exception):
    """A run stopped on every rank after an epoch's checkpoint, as a kill would leave it."""


def recording(n: int, seed: int) -> RecordingFrames:
    rng = np.random.default_rng(seed)
    x, y, yaw = rng.uniform(-2, 2, 3)
    poses = []
    for i in range(n):
        poses.append((x, y, yaw))
        v, om = 0.8, 0.6 * math.sin(0.1 * i + seed)
        x, y, yaw = x + v * math.cos(yaw) * 0.25, y + v * math.sin(yaw) * 0.25, yaw + om * 0.25
    cols = np.linspace(0.5, -0.5, W)[None, :]
    rows = np.linspace(0.0, 1.0, H)[:, None]
    images = []
    for px, py, pyaw in poses:
        r = 0.5 + 0.5 * np.sin(4 * (pyaw + cols) + 0.7 * px) * np.ones_like(rows)
        g = 0.5 + 0.5 * np.cos(3 * (pyaw + cols) - 0.9 * py + 4 * rows)
        b = np.broadcast_to(rows * (0.6 + 0.4 * np.sin(px + py)), (H, W))
        images.append((np.stack([r, g, b], axis=-1) * 255).astype(np.uint8))
    return RecordingFrames(
        recording_id=f"synthetic-{seed}",
        source=f"synthetic-{seed}",
        images=torch.from_numpy(np.stack(images)),
        poses=np.asarray(poses),
        stamps_ns=np.arange(n, dtype=np.int64) * 250_000_000,
    )


def preset() -> VanpPreset:
    model = VanpConfig(
        image_height=H,
        image_width=W,
        backbone=BackboneConfig(depth=18, width=8),
        feature_size=32,
        history=HistoryEncoderConfig(nhead=2, dim_feedforward=64, num_layers=1, dropout=0.0),
        action=ActionEncoderConfig(d_model=16, nhead=2, dim_feedforward=32, num_layers=1),
        projector=ProjectorConfig(hidden_dim=32, out_dim=32),
    )
    train = PretrainConfig.model_validate(
        {"epochs": 2, "batch_size": 8, "lr": 2e-3, "augment": {"enabled": True}}
    )
    return VanpPreset(model=model, pretrain=train)


def main(out: Path, stop_after: int | None) -> None:
    """Pretrain into `out`; `stop_after` = k: every rank stops after epoch k's checkpoint
    (raises `Stopped`)."""

    def stop(epoch: int, _means: dict[str, float]) -> None:
        if epoch == stop_after:
            raise Stopped(epoch)

    # 41 frames: 16 windows of obs_len 6 + pred_len 20 each, 32 samples, 4 steps of 8 an epoch
    recs = [recording(41, s) for s in (1, 2)]
    pretrain(preset(), recs, out, progress=False, on_epoch=stop)
