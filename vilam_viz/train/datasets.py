"""Pretext samples from recordings: n past frames, 20 future xy positions, the goal frame."""

# Frames are taken at VANP's 4 Hz (the first camera frame at or after each 0.25 s instant) and each
# kept image is decoded and resized once per recording (optionally cached on disk as safetensors),
# as VANP's parser does before training. A sample's positions are in the newest frame's robot frame:
# `(p - p_now) · R(yaw_now)` (VANP's dataloader).

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from vilam_viz.config import atomic_target
from vilam_viz.errors import RecordingError, TrainError
from vilam_viz.geometry import to_robot_frames
from vilam_viz.models.configuration_vanp import AugmentConfig
from vilam_viz.models.preprocess import resize_rgb
from vilam_viz.recording.config import RecordingConfig
from vilam_viz.recording.frame import Frame

log = logging.getLogger(__name__)

CACHE_FORMAT = "vilam-viz/pretext-frames"


@dataclass
class RecordingFrames:
    """One recording's frames at the sample rate: resized images, odometry poses, stamps."""

    recording_id: str
    source: str
    images: torch.Tensor  # (N, H, W, 3) uint8 at the model's input size
    poses: np.ndarray  # (N, 3) float64 x, y, yaw in the odometry frame
    stamps_ns: np.ndarray  # (N,) int64

    def __len__(self) -> int:
        return int(self.images.shape[0])


def frames_at_rate(
    frames: Iterable[Frame],
    rate_hz: float,
    image_size: tuple[int, int],
    *,
    source: str = "",
    on_frame: Callable[[], None] | None = None,
) -> RecordingFrames:
    """Keep the first frame with a pose at or after each 1/rate instant; decode only those."""
    period = 1e9 / rate_hz
    images: list[np.ndarray] = []
    poses: list[tuple[float, float, float]] = []
    stamps: list[int] = []
    rec_id = ""
    t0: int | None = None
    next_slot = 0
    no_pose = 0
    for frame in frames:
        if on_frame is not None:
            on_frame()
        rec_id = rec_id or frame.recording_id
        if frame.pose is None:
            no_pose += 1
            continue
        if t0 is None:
            t0 = frame.stamp_ns
        slot = math.floor((frame.stamp_ns - t0) / period + 1e-9)
        if slot < next_slot:
            continue
        try:
            rgb = frame.image.rgb()
        except ValueError as err:
            log.warning("%s: frame %d skipped (%s)", source, frame.index, err)
            continue
        images.append(resize_rgb(rgb, image_size))
        poses.append((frame.pose.x, frame.pose.y, frame.pose.yaw))
        stamps.append(frame.stamp_ns)
        next_slot = slot + 1
    if no_pose:
        log.info("%s: %d frames without odometry skipped", source, no_pose)
    h, w = image_size
    return RecordingFrames(
        recording_id=rec_id or source,
        source=source,
        images=torch.from_numpy(np.stack(images))
        if images
        else torch.zeros((0, h, w, 3), dtype=torch.uint8),
        poses=np.asarray(poses, dtype=np.float64).reshape(-1, 3),
        stamps_ns=np.asarray(stamps, dtype=np.int64),
    )


def _cache_path(
    cache_dir: Path, recording_id: str, image_size: tuple[int, int], rate_hz: float
) -> Path:
    return cache_dir / f"{recording_id}-{image_size[0]}x{image_size[1]}-{rate_hz:g}hz.safetensors"


def load_recording_frames(
    path: Path,
    rate_hz: float,
    image_size: tuple[int, int],
    *,
    cache_dir: Path | None = None,
    on_frame: Callable[[], None] | None = None,
    recording: RecordingConfig | None = None,
) -> RecordingFrames:
    """Open a recording (any supported format) and take its frames at `rate_hz`, decoding once.

    With `cache_dir`, the resized frames are stored there and reused on the next run.
    `recording` is the one recording config (topics, clocks); pretraining uses pixels and
    odometry only, so an unknown camera is not refused here.
    """
    from safetensors.torch import load_file, save_file

    from vilam_viz.recording import open_recording

    rcfg = (recording or RecordingConfig()).model_copy(update={"require_camera": False})
    with open_recording(path, rcfg) as rec:
        rec_id = rec.info.recording_id
        cached = _cache_path(cache_dir, rec_id, image_size, rate_hz) if cache_dir else None
        if cached is not None and cached.is_file():
            try:
                t = load_file(str(cached))
                return RecordingFrames(
                    rec_id,
                    str(path),
                    t["images"],
                    t["poses"].double().numpy(),
                    t["stamps_ns"].numpy(),
                )
            except Exception as err:  # a damaged cache is rebuilt, never trusted
                log.warning("%s: frame cache unreadable (%s); decoding again", cached, err)
        frames = frames_at_rate(
            rec.frames(), rate_hz, image_size, source=str(path), on_frame=on_frame
        )
    if len(frames) == 0:
        raise RecordingError(f"{path}: no camera frames with odometry; pretraining needs both")
    if cached is not None:
        with atomic_target(cached) as tmp:
            save_file(
                {
                    "images": frames.images.contiguous(),
                    "poses": torch.from_numpy(frames.poses),
                    "stamps_ns": torch.from_numpy(frames.stamps_ns),
                },
                str(tmp),
                metadata={"format": CACHE_FORMAT, "source": str(path)},
            )
    return frames


@dataclass
class PretextBatch:
    """A batch for VANP's pretext task, images as float [0, 1]."""

    past: torch.Tensor  # (B, n, 3, H, W)
    goal: torch.Tensor  # (B, 3, H, W)
    actions: torch.Tensor  # (B, T, 2) future positions in the robot frame, m


class PretextSamples:
    """Every valid (recording, newest frame) window over in-memory frames, gathered in batches."""

    def __init__(
        self,
        recordings: Sequence[RecordingFrames],
        *,
        obs_len: int,
        pred_len: int,
        goal_future_index: int,
        rate_hz: float,
        min_future_motion_m: float = 0.0,
    ) -> None:
        if goal_future_index >= pred_len:
            raise TrainError(
                f"goal_future_index {goal_future_index} must be below pred_len {pred_len}"
            )
        self.recordings = list(recordings)
        self.obs_len, self.pred_len, self.goal_future_index = obs_len, pred_len, goal_future_index
        rec_idx: list[np.ndarray] = []
        now_idx: list[np.ndarray] = []
        actions: list[np.ndarray] = []
        max_gap = 1.5e9 / rate_hz
        for r, rec in enumerate(self.recordings):
            n = len(rec)
            span = obs_len + pred_len  # frames a window covers
            if n < span:
                continue
            start = np.arange(0, n - span + 1)  # first past frame of each window
            gaps = np.diff(rec.stamps_ns) > max_gap  # (N-1,) a camera or odometry gap
            gap_cum = np.concatenate([[0], np.cumsum(gaps)])
            ok = gap_cum[start + span - 1] - gap_cum[start] == 0  # no gap inside the window
            now = start + obs_len - 1
            future = now[:, None] + np.arange(1, pred_len + 1)  # (S, T)
            xy = to_robot_frames(rec.poses[future, :2], rec.poses[now])  # (S, T, 2)
            path = np.linalg.norm(
                np.diff(np.concatenate([np.zeros_like(xy[:, :1]), xy], 1), axis=1), axis=-1
            ).sum(1)
            ok &= path >= min_future_motion_m
            rec_idx.append(np.full(int(ok.sum()), r))
            now_idx.append(now[ok])
            actions.append(xy[ok].astype(np.float32))
        self.rec_index = np.concatenate(rec_idx) if rec_idx else np.zeros(0, dtype=np.int64)
        self.now_index = np.concatenate(now_idx) if now_idx else np.zeros(0, dtype=np.int64)
        self.actions = (
            torch.from_numpy(np.concatenate(actions)) if actions else torch.zeros((0, pred_len, 2))
        )

    def __len__(self) -> int:
        return len(self.now_index)

    def batch(self, indices: np.ndarray) -> PretextBatch:
        """Gather samples `indices` (vectorised per recording)."""
        past: list[torch.Tensor] = []
        goal: list[torch.Tensor] = []
        offsets = torch.arange(-(self.obs_len - 1), 1)
        for k in indices:
            rec = self.recordings[int(self.rec_index[k])]
            now = int(self.now_index[k])
            past.append(rec.images[now + offsets])  # (n, H, W, 3)
            goal.append(rec.images[now + 1 + self.goal_future_index])
        p = torch.stack(past).permute(0, 1, 4, 2, 3).float().div_(255.0)  # (B, n, 3, H, W)
        g = torch.stack(goal).permute(0, 3, 1, 2).float().div_(255.0)  # (B, 3, H, W)
        return PretextBatch(p, g, self.actions[torch.as_tensor(indices)])


def augment(images: torch.Tensor, cfg: AugmentConfig, generator: torch.Generator) -> torch.Tensor:
    """Per-image brightness, contrast, grey and translation jitter on (M, 3, H, W) in [0, 1].

    A light, vectorised version of VANP's per-frame augmentation (which also solarises,
    blurs and flips images without flipping the actions).
    """
    m = images.shape[0]

    def uniform(lo: float, hi: float) -> torch.Tensor:
        return torch.rand(m, 1, 1, 1, generator=generator) * (hi - lo) + lo

    out = images * uniform(1 - cfg.brightness, 1 + cfg.brightness)
    mean = out.mean(dim=(1, 2, 3), keepdim=True)
    out = (out - mean) * uniform(1 - cfg.contrast, 1 + cfg.contrast) + mean
    grey = (torch.rand(m, 1, 1, 1, generator=generator) < cfg.grayscale_p).float()
    luma = (out * torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)).sum(1, keepdim=True)
    out = grey * luma.expand_as(out) + (1 - grey) * out
    if cfg.max_shift > 0:
        shift = (torch.rand(m, 2, generator=generator) * 2 - 1) * cfg.max_shift * 2  # grid units
        theta = torch.zeros(m, 2, 3)
        theta[:, 0, 0] = 1.0
        theta[:, 1, 1] = 1.0
        theta[:, :, 2] = shift
        grid = F.affine_grid(theta, list(out.shape), align_corners=False)
        out = F.grid_sample(out, grid, padding_mode="border", align_corners=False)
    return out.clamp_(0.0, 1.0)
