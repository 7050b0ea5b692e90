"""Batch replay (`replay --each`): two different recordings, one run folder each and a combined
compare table; on a local Ray instance the run folders come back from the workers equal to the
local executor's (timings aside), and a recording that cannot be read is reported while the
other runs. Real recordings, tiny real torch models (stand-ins), real .rrd read back."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conftest import ROOT
from tests.raylocal import LocalRay, local_ray
from tests.replay.fixtures import short_recording, tiny_config
from tests.viz.rrd import entity_paths, verify
from vilam_viz.executors import ExecutorSpec
from vilam_viz.figures.compare import write_compare_tables
from vilam_viz.replay.batch import batch_replay
from vilam_viz.viz import replay_sinks

SAMPLE = ROOT / "recordings" / "sample" / "scenario2_seed0.bag"
TIMING = {"wall_s", "frames_per_s", "fps", "latency_ms", "files"}


@pytest.fixture
def ray_local() -> LocalRay:
    return local_ray()


def _strip(x: object) -> object:
    """A record without what depends on the machine's speed (timings) or the run folder."""
    if isinstance(x, dict):
        return {
            k: _strip(v) for k, v in x.items() if k not in TIMING and not k.startswith("latency")
        }
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def _run_files(d: Path) -> set[str]:
    return {p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_two_recordings_on_ray_equal_the_local_batch(tmp_path: Path, ray_local: LocalRay) -> None:
    recs = [short_recording(tmp_path), SAMPLE]
    cfg = tiny_config(tmp_path, max_frames=12)
    a = batch_replay(
        recs, cfg, tmp_path / "local", make_sinks=replay_sinks, summarise=write_compare_tables
    )
    b = batch_replay(
        recs,
        cfg,
        tmp_path / "ray",
        ExecutorSpec("ray", 2),
        make_sinks=replay_sinks,
        summarise=write_compare_tables,
    )
    assert list(a.runs) == list(b.runs) == ["replay_crossing", "scenario2_seed0"]
    assert not a.failed and not b.failed
    for name in a.runs:
        da, db = tmp_path / "local" / name, tmp_path / "ray" / name
        assert _run_files(da) == _run_files(db)
        for f in ("frames.jsonl",):
            la = [_strip(json.loads(x)) for x in (da / f).read_text().splitlines()]
            lb = [_strip(json.loads(x)) for x in (db / f).read_text().splitlines()]
            assert la == lb and len(la) == 12
        ma = _strip(json.loads((da / "metrics.json").read_text()))
        mb = _strip(json.loads((db / "metrics.json").read_text()))
        assert ma["summary"] == mb["summary"] and ma["status"] == mb["status"] == "complete"
        assert verify(db / "replay.rrd").returncode == 0
        paths = entity_paths(db / "replay.rrd")
        assert "/camera/image" in paths and paths == entity_paths(da / "replay.rrd")
    # the combined table: both runs, byte for byte the same either way
    for f in ("compare.md", "compare.csv"):
        assert (tmp_path / "local" / f).read_bytes() == (tmp_path / "ray" / f).read_bytes()
    md = (tmp_path / "ray" / "compare.md").read_text()
    assert "replay_crossing (12 frames)" in md and "scenario2_seed0 (12 frames)" in md
    assert not list(ray_local.scratch.iterdir())  # the workers' scratch folders are gone
    assert not list((tmp_path / "ray").glob(".*"))  # nothing half-installed


def test_a_bad_recording_is_reported_and_the_others_run(tmp_path: Path) -> None:
    bad = tmp_path / "broken.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    cfg = tiny_config(tmp_path, max_frames=3, rerun={"enabled": False})
    s = batch_replay(
        [bad, short_recording(tmp_path)], cfg, tmp_path / "out", summarise=write_compare_tables
    )
    assert s.failed == ["broken"]
    assert s.runs["broken"]["status"] == "failed" and "broken.bag" in s.runs["broken"]["error"]
    assert s.runs["replay_crossing"]["status"] == "complete"
    batch = json.loads((tmp_path / "out" / "batch.json").read_text())
    assert list(batch["runs"]) == ["broken", "replay_crossing"]
    assert "replay_crossing (3 frames)" in (tmp_path / "out" / "compare.md").read_text()
    assert not (tmp_path / "out" / "broken").exists()


def test_batch_options_are_one_line_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from vilam_viz.cli import main

    rec = short_recording(tmp_path)
    for args, says in (
        ([str(rec), "--executor", "ray"], "go with --each"),
        (["--each", str(rec), str(tmp_path / "nope.bag")], "nope.bag: no such recording"),
        (["--each", str(rec), "--executor", "dask"], "choose one of local, processes, ray"),
    ):
        with pytest.raises(SystemExit) as info:
            main(["replay", *args, "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err
        assert info.value.code == 2 and says in err and "Traceback" not in err, (args, err)
    assert not (tmp_path / "out").exists()
