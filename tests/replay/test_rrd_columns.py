"""The per-frame rows sent as columns (`FrameColumns`) read back the same as one `rr.log` per row:
every entity's rows, static and temporal, on both timelines, for a single run and two variants."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.replay.fixtures import tiny_config
from tests.viz.rrd import contents, verify
from vilam_viz.core.sinks import ResultSink
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.run import replay_recording
from vilam_viz.viz.replay_view import ReplayPart
from vilam_viz.viz.rerun_sink import RerunSink


def _sinks(files: dict[int, Path]) -> Callable[[Path, ReplayConfig], list[ResultSink]]:
    """One Rerun sink per `rows_every` value, each writing its own file, all fed by one replay
    (the models run once, not once per value: the same frames reach every sink)."""

    def make(out_dir: Path, cfg: ReplayConfig) -> list[ResultSink]:
        sinks: list[ResultSink] = []
        for every, path in files.items():
            part = ReplayPart(cfg)
            part.options = dataclasses.replace(part.options, rows_every=every)
            sinks.append(RerunSink(path, part))
        return sinks

    return make


@pytest.mark.parametrize("variants", [[], ["full", "no_history"]], ids=["single", "variants"])
def test_columns_read_back_as_one_log_per_row(
    recording: Path, tmp_path: Path, variants: list[str]
) -> None:
    # 0: `rr.log` per row; 7: several flushes, a partial one at close
    files = {every: tmp_path / f"every{every}.rrd" for every in (0, 1, 7)}
    cfg = tiny_config(tmp_path, run_variants=variants, max_frames=19)
    summary = replay_recording(recording, cfg, tmp_path / "run", make_sinks=_sinks(files))
    assert summary.status == "complete" and summary.frames == 19
    for path in files.values():
        assert verify(path).returncode == 0
    reference = contents(files[0])
    robot = "/runs/full/world/robot" if variants else "/world/robot"
    assert reference[robot][0]["frame"] == list(range(19))
    for every in (1, 7):
        got = contents(files[every])
        assert got.keys() == reference.keys()
        for key, value in reference.items():
            assert got[key] == value, f"rows_every={every}: {key} differs"
