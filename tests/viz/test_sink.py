"""RrdSink: atomic finalisation, deterministic timelines, embedded blueprint, interrupted runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from tests.viz.rrd import rows, timelines, verify
from vilam_viz.viz import RrdSink, RunContents, build_blueprint, log_scalar


def _log(sink: RrdSink, n: int, *, interrupt_at: int | None = None) -> None:
    for i in range(n):
        if i == interrupt_at:
            raise KeyboardInterrupt
        sink.set_time(i, 1_700_000_000_000_000_000 + i * 100_000_000)
        log_scalar(sink.rec, sink.paths.plot_v("human"), 0.1 * i)


def test_complete_run_is_renamed_and_verifies(tmp_path: Path) -> None:
    out = tmp_path / "runs" / "a" / "replay.rrd"
    with RrdSink(out, blueprint=build_blueprint(RunContents())) as sink:
        _log(sink, 12)
        assert sink.tmp_path.exists() and not out.exists()  # written under a temporary name
    assert out.exists() and not sink.tmp_path.exists() and sink.status == "complete"
    assert verify(out).returncode == 0
    reader = RrdReader(str(out))
    (entry,) = reader.recordings()
    assert (entry.application_id, entry.recording_id) == ("vilam-viz", "replay")
    assert len(reader.blueprints()) == 1  # embedded
    assert timelines(out) == {"frame", "ros_time"}  # no wall-clock log_time
    r = rows(out, "/plots/v/human")
    assert r["frame"] == list(range(12))
    assert r["ros_time"][3] == 1_700_000_000_300_000_000
    np.testing.assert_allclose([v[0] for v in r["Scalars:scalars"]], 0.1 * np.arange(12))


def test_keyboard_interrupt_leaves_a_valid_file_with_what_was_logged(tmp_path: Path) -> None:
    out = tmp_path / "replay.rrd"
    with pytest.raises(KeyboardInterrupt), RrdSink(out) as sink:
        _log(sink, 100, interrupt_at=7)
    assert sink.status == "interrupted"
    assert verify(out).returncode == 0
    assert rows(out, "/plots/v/human")["frame"] == list(range(7))
    marks = rows(out, "/bookmarks")
    assert marks["frame"] == [6] and "interrupted after frame 6" in marks["TextLog:text"][0][0]


def test_other_errors_keep_the_previous_file(tmp_path: Path) -> None:
    out = tmp_path / "replay.rrd"
    with RrdSink(out) as sink:
        _log(sink, 3)
    before = out.read_bytes()
    with pytest.raises(RuntimeError), RrdSink(out) as sink:
        _log(sink, 2)
        raise RuntimeError("bug in frame 2")
    assert out.read_bytes() == before
    partial = tmp_path / "replay.incomplete.rrd"
    assert partial.exists() and verify(partial).returncode == 0
    assert rows(partial, "/plots/v/human")["frame"] == [0, 1]


def test_same_recording_id_and_prefix_for_ablations(tmp_path: Path) -> None:
    files = []
    for variant in ("full", "no_history"):
        f = tmp_path / f"{variant}.rrd"
        with RrdSink(f, recording_id="abl", prefix=f"/runs/{variant}") as sink:
            _log(sink, 4)
        files.append(f)
    for f in files:
        (entry,) = RrdReader(str(f)).recordings()
        assert entry.recording_id == "abl"
    assert rows(files[1], "/runs/no_history/plots/v/human")["frame"] == [0, 1, 2, 3]


def test_changed_detects_held_values_and_sink_state(tmp_path: Path) -> None:
    sink = RrdSink(tmp_path / "x.rrd")
    with pytest.raises(RuntimeError, match="not open"):
        _ = sink.rec
    a = np.zeros((4, 4), np.float32)
    assert sink.changed("vlm", a, False)
    assert not sink.changed("vlm", a.copy(), False)
    assert sink.changed("vlm", a, True)  # became stale
    assert sink.changed("vlm", a + 1, True)
    assert sink.changed("other", a + 1, True)
    with sink:
        sink.rec.log("/x", rr.Scalars(1.0))
    assert (tmp_path / "x.rrd").exists()
