"""Recover the readable prefix of a truncated or unindexed ROS 1 bag or MCAP into a new file (and
convert ROS 1 format V1.2 bags to 2.0), through the salvage of the file's format."""

# Each format's salvage lives in its module (formats/ros1.py, formats/mcap.py). The original is
# only ever opened for reading; the output is written under a temporary name and renamed when
# complete.

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import vilam_viz.recording.formats as formats
from vilam_viz.errors import RecordingError
from vilam_viz.recording.formats.base import SalvageResult, SalvageWork, sniff
from vilam_viz.recording.formats.ros1 import Ros1V12Source, convert_ros1_v12


def salvage(path: Path | str, out: Path | str) -> SalvageResult:
    """Copy every readable message of a damaged ROS 1 bag or MCAP at `path` into `out`."""
    src, dst = Path(path), Path(out)
    if not src.is_file():
        raise RecordingError(f"{src}: salvage needs a .bag or .mcap file")
    if dst.exists():  # also refuses writing over the original
        raise RecordingError(f"{dst}: salvage output exists already; choose a new file name")
    head = sniff(src)
    for fmt in formats.REGISTRY:
        work = fmt.salvage(src, dst, head) if fmt.salvage is not None else None
        if work is not None:
            return _atomic(dst, work)
    raise RecordingError(
        f"{src}: salvage works on ROS 1 bags and MCAP files only (unrecognised content)"
    )


def _atomic(dst: Path, work: SalvageWork) -> SalvageResult:
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent))
    try:
        tmp = tmpdir / dst.name
        result = work(tmp)
        os.replace(tmp, dst)
        return result
    finally:
        for p in tmpdir.iterdir():
            p.unlink()
        tmpdir.rmdir()


__all__ = ["Ros1V12Source", "SalvageResult", "convert_ros1_v12", "salvage"]
