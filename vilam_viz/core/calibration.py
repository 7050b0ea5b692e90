"""Calibration frames for int8 streams (precision `int8` or `auto`): the first camera frames of
the recording a replay reads, or of the shipped sample recording where a run has none."""

# Which frames: the first CALIBRATION_FRAMES colour images at least CALIBRATION_SPACING_S apart
# (the history rate, 4 Hz: 24 frames span the first 6 s of the recording instead of 1.6 s of a
# 15 Hz camera, so the quantizer's ranges see more than one view), in the recording's order; the
# stream calibrates on the even-indexed ones and checks the odd-indexed ones against float32.
# They are decoded once, when (and only when) a stream quantizes: a torch stack never reads them.

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vilam_viz.config import PROJECT_ROOT

if TYPE_CHECKING:
    from vilam_viz.models.streaming import CalibrationFrames
    from vilam_viz.recording.config import RecordingConfig

CALIBRATION_FRAMES = 24
CALIBRATION_SPACING_S = 0.25
SAMPLE_RECORDING = PROJECT_ROOT / "recordings" / "sample" / "scenario2_seed0.bag"


def first_frames(
    path: Path | Sequence[Path], config: RecordingConfig | None = None
) -> list[np.ndarray]:
    """The RGB images of the first CALIBRATION_FRAMES camera frames of `path` at least
    CALIBRATION_SPACING_S apart (fewer where the recording is shorter)."""
    from vilam_viz.recording import open_recording

    out: list[np.ndarray] = []
    last: int | None = None
    spacing_ns = round(CALIBRATION_SPACING_S * 1e9)
    with open_recording(path, config) as rec:
        for frame in rec.frames():
            if last is not None and frame.stamp_ns - last < spacing_ns:
                continue
            out.append(frame.image.rgb())
            last = frame.stamp_ns
            if len(out) >= CALIBRATION_FRAMES:
                break
    return out


def _label(path: Path | Sequence[Path]) -> str:
    p = Path(path) if isinstance(path, Path | str) else Path(path[0])
    try:
        return str(p.resolve().relative_to(PROJECT_ROOT))
    except ValueError:
        return str(p)


def recording_calibration(
    path: Path | Sequence[Path], config: RecordingConfig | None = None
) -> CalibrationFrames:
    """The calibration frames of the recording at `path` (read on a stream's first use)."""
    from vilam_viz.models.streaming import CalibrationFrames

    return CalibrationFrames(
        source=(
            f"the first {CALIBRATION_FRAMES} frames {CALIBRATION_SPACING_S:g} s apart of "
            f"{_label(path)}"
        ),
        load=lambda: first_frames(path, config),
    )


@functools.cache
def sample_calibration() -> CalibrationFrames:
    """The calibration frames of a run without a recording (a closed-loop evaluation, a stack
    built from Python): those of the shipped sample recording (one object per process, so the
    stacks of a worker decode them once)."""
    return recording_calibration(SAMPLE_RECORDING)
