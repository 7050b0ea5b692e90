"""Hand-made frames and a loopback chat-completions server for the VLM stage's tests."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.groundtruth import GroundTruth, PersonGT
from vilam_viz.recording.frame import Frame, LazyImage
from vilam_viz.vlm.loopback import ChatServer


def make_frames(
    n: int, dt_s: float = 0.1, size: tuple[int, int] = (160, 120), recording_id: str = "rec-a"
) -> list[Frame]:
    """`n` frames `dt_s` apart with a small camera, a textured image and ground truth."""
    w, h = size
    cam = CameraModel.from_config(CameraConfig()).scaled(w, h)
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        t = 1_000_000_000 + round(i * dt_s * 1e9)
        rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        gt = GroundTruth(
            stamp_ns=t,
            scenario="test",
            robot=(0.0, 0.0, 0.0),
            robot_twist=(0.0, 0.0),
            goal=None,
            people=[PersonGT(0, 3.0, 2.0 - 0.05 * i, 0.0, -0.5, 0.3)],
        )
        frames.append(
            Frame(
                index=i,
                stamp_ns=t,
                image=LazyImage.from_rgb(rgb),
                camera=cam,
                ground_truth=gt,
                recording_id=recording_id,
            )
        )
    return frames


@pytest.fixture
def frames() -> Callable[..., list[Frame]]:
    """`make_frames` as a fixture (test modules cannot import conftest in importlib mode)."""
    return make_frames


@pytest.fixture
def chat_server() -> Iterator[ChatServer]:
    with ChatServer() as srv:
        yield srv
