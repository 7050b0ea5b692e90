"""ProcessSink: the Rerun sink in a child process, its errors and paths back in the replay."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.replay.fixtures import tiny_config
from vilam_viz.core.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.core.sinks import ProcessSink
from vilam_viz.errors import ReplayError
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.run import replay_recording


class _Tally:
    """Writes one line per frame to `frames.txt` and fails at frame `fail_at` (if set)."""

    def __init__(self, out: Path, fail_at: int | None) -> None:
        self.out, self.fail_at, self.n = out, fail_at, 0

    def open(self, info: RunInfo) -> None:
        (self.out / "frames.txt").write_text(f"pid {os.getpid()}\n", encoding="utf-8")

    def write(self, result: FrameResult) -> None:
        if result.index == self.fail_at:
            raise ReplayError(f"tally: frame {result.index} refused")
        with (self.out / "frames.txt").open("a", encoding="utf-8") as fh:
            fh.write(f"{result.index}\n")

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        if summary is not None:
            summary.paths["tally"] = str(self.out / "frames.txt")


def tally_sinks(out: Path, cfg: ReplayConfig) -> list[_Tally]:
    return [_Tally(out, None)]


def failing_sinks(out: Path, cfg: ReplayConfig) -> list[_Tally]:
    return [_Tally(out, 3)]


def test_the_child_writes_every_frame_and_its_paths_come_back(
    recording: Path, tmp_path: Path
) -> None:
    assert ProcessSink.usable(tally_sinks) and not ProcessSink.usable(lambda o, c: [])
    cfg = tiny_config(tmp_path, max_frames=6, pipeline={"sink_process": True})
    summary = replay_recording(recording, cfg, tmp_path / "run", make_sinks=tally_sinks)
    tally = Path(summary.paths["tally"])
    assert tally == tmp_path / "run" / "frames.txt"  # moved in with the run folder
    lines = tally.read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("pid ") and lines[0] != f"pid {os.getpid()}"  # another process
    assert lines[1:] == [str(i) for i in range(6)]


def test_an_error_in_the_child_fails_the_replay(recording: Path, tmp_path: Path) -> None:
    cfg = tiny_config(tmp_path, max_frames=30, pipeline={"sink_process": True})
    with pytest.raises(ReplayError, match="frame 3 refused"):
        replay_recording(recording, cfg, tmp_path / "run", make_sinks=failing_sinks)
    assert not (tmp_path / "run").exists()
    assert (tmp_path / "run.failed").is_dir()
