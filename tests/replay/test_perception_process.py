"""The perception in a child process (`pipeline.perception_process`): the same records as the
look-ahead thread, its errors in order, and gone with the replay."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from tests.replay.fixtures import kill_replay_and_outlive_children, tiny_config, tiny_config_file
from vilam_viz.core.records import FrameResult
from vilam_viz.errors import RecordingError
from vilam_viz.recording import open_recording
from vilam_viz.replay.run import ReplayStart, perception_in_child, replay_recording, usable_cores


def _lines(run: Path) -> list[dict[str, object]]:
    """frames.jsonl without its latency columns (wall-clock time, not data)."""
    out = []
    for line in (run / "frames.jsonl").read_text(encoding="utf-8").splitlines():
        d = json.loads(line)
        d["metrics"] = {k: v for k, v in d["metrics"].items() if not k.startswith("latency/")}
        out.append(d)
    return out


def _keyframes(run: Path) -> dict[str, object]:
    kept: dict[str, object] = {}
    for f in sorted((run / "keyframes").iterdir()):
        if f.suffix == ".npz":
            with np.load(f) as z:
                kept[f.name] = {k: z[k].tolist() for k in z.files}
        else:
            kept[f.name] = f.read_bytes()
    return kept


def test_the_child_gives_the_threads_records(recording: Path, tmp_path: Path) -> None:
    results: dict[bool, list[FrameResult]] = {}
    children: dict[bool, list[str]] = {}
    for mode in (False, True):
        cfg = tiny_config(tmp_path, max_frames=20, pipeline={"perception_process": mode})
        results[mode] = []

        def start(_: ReplayStart, mode: bool = mode) -> None:  # the models are ready by now
            children[mode] = [p.name for p in multiprocessing.active_children() if p.is_alive()]

        summary = replay_recording(
            recording, cfg, tmp_path / f"p{mode}", on_start=start, on_frame=results[mode].append
        )
        assert summary.status == "complete" and summary.frames == 20
    assert "replay-perception" in children[True] and "replay-perception" not in children[False]
    assert multiprocessing.active_children() == []  # ended with the run
    thread, child = results[False], results[True]
    assert [r.index for r in child] == [r.index for r in thread] == list(range(20))
    for a, b in zip(thread, child, strict=True):
        assert a.step is not None and b.step is not None
        assert a.step.maps.keys() == b.step.maps.keys() and a.step.maps
        for k in a.step.maps:
            assert np.array_equal(a.step.maps[k], b.step.maps[k]), (a.index, k)
        assert {m: (f.chosen, f.command) for m, f in a.methods.items() if f is not None} == {
            m: (f.chosen, f.command) for m, f in b.methods.items() if f is not None
        }
        assert b.frame.image.encoded is not None  # the recorded bytes came along
        assert np.array_equal(b.frame.image.rgb(), a.frame.image.rgb())
    assert _lines(tmp_path / "pTrue") == _lines(tmp_path / "pFalse")
    assert _keyframes(tmp_path / "pTrue") == _keyframes(tmp_path / "pFalse")
    m = {
        mode: json.loads((tmp_path / f"p{mode}" / "metrics.json").read_text(encoding="utf-8"))
        for mode in (False, True)
    }
    for key in ("bookmarks", "methods", "maps", "notes", "keyframes"):
        assert m[True][key] == m[False][key], key
    summaries = [
        {k: v for k, v in m[mode]["summary"].items() if not k.startswith("latency/")}
        for mode in (False, True)
    ]
    assert summaries[0] == summaries[1] and len(summaries[0]) > 20


def test_a_read_failure_keeps_the_frames_the_thread_keeps(tmp_path: Path) -> None:
    """A damaged message at frame 100: the child hands over every frame it observed before the
    failure, then the recording's own error, as the thread does."""
    from tests.recording import mutate as m
    from tests.recording.synth import make_frames
    from vilam_viz.recording import write_frames

    good = write_frames(tmp_path / "good.bag", list(make_frames(120)), chunk_bytes=50_000)
    bad = m.rewrite_bag(good, tmp_path / "mid.bag", m.flip_gt_key_at(100, '"radius"'))
    kept: dict[bool, list[int]] = {}
    errors: dict[bool, str] = {}
    for mode in (False, True):
        cfg = tiny_config(tmp_path, pipeline={"perception_process": mode}, rerun={"enabled": False})
        seen: list[FrameResult] = []
        with pytest.raises(RecordingError, match="damaged keys") as err:
            replay_recording(bad, cfg, tmp_path / f"p{mode}", on_frame=seen.append)
        kept[mode], errors[mode] = [r.index for r in seen], str(err.value)
        assert (tmp_path / f"p{mode}.failed" / "FAILED.txt").is_file()
    assert 0 < len(kept[False]) < 100
    assert kept[True] == kept[False] == list(range(len(kept[False])))
    same = errors[True].replace("pTrue", "pFalse")  # the same message, but for the run folder
    assert same == errors[False] and str(bad) in errors[True]


def test_auto_perceives_in_the_child_for_long_replays_of_its_own_stack(
    recording: Path, tmp_path: Path
) -> None:
    auto = {"perception_process": "auto", "perception_process_frames": 30}
    cfg = tiny_config(tmp_path, pipeline=auto)
    with open_recording(recording, cfg.recording) as rec:
        frames = sum(1 for _ in rec.frames())
    assert frames >= 30
    two = usable_cores() >= 2  # one core: the thread always
    assert perception_in_child(cfg, frames, own_stack=True) == two
    assert not perception_in_child(cfg, frames, own_stack=False)  # a caller's stack: the thread
    assert not perception_in_child(cfg, 29, own_stack=True)
    assert not perception_in_child(cfg, None, own_stack=True)  # no index count: the thread
    assert not perception_in_child(cfg.model_copy(update={"max_frames": 29}), frames, True)
    seq = tiny_config(tmp_path, pipeline={"perception_process": True, "prefetch": False})
    assert not perception_in_child(seq, frames, own_stack=True)  # the sequential path stays
    assert perception_in_child(
        tiny_config(tmp_path, pipeline={"perception_process": True}), 1, True
    )
    names: list[list[str]] = []

    def start(_: ReplayStart) -> None:
        names.append([p.name for p in multiprocessing.active_children() if p.is_alive()])

    replay_recording(recording, cfg, tmp_path / "long", on_start=start, make_sinks=None)
    replay_recording(
        recording,
        cfg.model_copy(update={"max_frames": 29}),
        tmp_path / "short",
        on_start=start,
    )
    assert names == [["replay-perception"] if two else [], []]


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads /proc")
def test_a_killed_replay_takes_its_perception_process_with_it(
    recording: Path, tmp_path: Path
) -> None:
    cfg = tiny_config_file(tmp_path, pipeline={"perception_process": True})
    kill_replay_and_outlive_children(tmp_path / "run", recording, cfg, "perception process")


def test_ctrl_c_ends_the_run_after_the_frame_with_both_children(
    recording: Path, tmp_path: Path
) -> None:
    """A real SIGINT during the frames: the frame being written completes, the run ends as
    'interrupted' with every file whole, and both children end (no queue left locked)."""
    from tests.viz.rrd import verify
    from vilam_viz.viz import replay_sinks

    pipeline = {"perception_process": True, "sink_process": True}
    cfg = tiny_config(tmp_path, pipeline=pipeline)
    seen: list[int] = []

    def frame(r: FrameResult) -> None:
        seen.append(r.index)
        if r.index == 5:
            os.kill(os.getpid(), signal.SIGINT)  # as a terminal's Ctrl-C

    out = tmp_path / "run"
    summary = replay_recording(recording, cfg, out, on_frame=frame, make_sinks=replay_sinks)
    assert summary.status == "interrupted" and seen == list(range(6)) and summary.frames == 6
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["status"] == "interrupted" and metrics["frames"] == 6
    assert len(_lines(out)) == 6 and verify(out / "replay.rrd").returncode == 0
    assert multiprocessing.active_children() == []
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handed back
