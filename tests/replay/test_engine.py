"""The engine's parts on their own: the look-ahead window, the threaded sink and the recording sink."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from vilam_viz.core.sinks import ThreadedSink
from vilam_viz.recording.frame import Frame, LazyImage
from vilam_viz.replay.engine import Lookahead
from vilam_viz.types import Pose2D


def _frames(n: int, with_pose: bool = True) -> list[Frame]:
    img = LazyImage(encoded=b"\xff\xd8\xff not decoded")  # never decoded by the look-ahead
    return [
        Frame(i, i * 100_000_000, img, pose=Pose2D(0.1 * i, 0.0, 0.0) if with_pose else None)
        for i in range(n)
    ]


def test_lookahead_yields_each_frame_with_the_poses_ahead() -> None:
    got = list(Lookahead(iter(_frames(30)), horizon_ns=1_000_000_000))
    assert [a.frame.index for a in got] == list(range(30))
    first = got[0]
    assert list(first.stamps_ns) == [i * 100_000_000 for i in range(11)]  # t .. t + 1 s
    np.testing.assert_allclose(first.poses[:, 0], 0.1 * np.arange(11))
    assert len(got[25].stamps_ns) == 5  # the end of the recording: what is left
    assert all(len(a.stamps_ns) == 0 for a in Lookahead(_frames(3, with_pose=False), 10**9))


def test_lookahead_reads_only_as_far_as_the_horizon() -> None:
    read = []

    def stream():
        for f in _frames(100):
            read.append(f.index)
            yield f

    it = iter(Lookahead(stream(), horizon_ns=500_000_000))
    next(it)
    assert max(read) == 5  # frame 0 needs frames up to 0.5 s later, no more
    next(it)
    assert max(read) == 6


class _Sink:
    def __init__(self, fail_at: int | None = None) -> None:
        self.seen: list[int] = []
        self.threads: set[str] = set()
        self.closed: str | None = None
        self.fail_at = fail_at

    def open(self, info: object) -> None:
        pass

    def write(self, result: object) -> None:
        self.threads.add(threading.current_thread().name)
        if result == self.fail_at:
            raise ValueError("sink broke")
        self.seen.append(result)  # type: ignore[arg-type]

    def close(self, status: str, summary: object) -> None:
        self.threads.add(threading.current_thread().name)
        self.closed = status


def test_threaded_sink_writes_in_order_and_closes_in_its_thread() -> None:
    inner = _Sink()
    s = ThreadedSink(inner)  # type: ignore[arg-type]
    s.open(None)  # type: ignore[arg-type]
    for i in range(50):
        s.write(i)  # type: ignore[arg-type]
    s.close("complete", None)  # type: ignore[arg-type]
    assert inner.seen == list(range(50)) and inner.closed == "complete"
    assert inner.threads == {"replay-sink"}  # Rerun's current time is per thread


def test_threaded_sink_reraises_a_worker_error() -> None:
    inner = _Sink(fail_at=3)
    s = ThreadedSink(inner)  # type: ignore[arg-type]
    s.open(None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="sink broke"):
        for i in range(200):
            s.write(i)  # type: ignore[arg-type]
        s.close("complete", None)  # type: ignore[arg-type]
    assert inner.seen == [0, 1, 2]


def _sim_records(n: int) -> list:
    """`n` closed-loop state records of a real SimEnv, each with the command applied there."""
    from vilam_viz.evaluate.closed_loop import _state_record
    from vilam_viz.sim import SimEnv
    from vilam_viz.types import Twist2D

    env = SimEnv(2, 0, render=True, scan=True)
    frame = env.reset()
    out = []
    for k in range(n):
        cmd = Twist2D(0.5, 0.1 * k)
        out.append(_state_record(k, frame, env.camera, 0, applied=cmd))
        frame, _, _ = env.step(cmd)
    return out


def test_recording_sink_keeps_a_complete_run_and_drops_a_failed_one(tmp_path) -> None:
    """A complete run's frames read back with their applied commands; a failed run writes no
    file and leaves an existing one as it was."""
    from vilam_viz.core.records import RunSummary
    from vilam_viz.core.sinks import RecordingSink
    from vilam_viz.recording import open_recording

    records = _sim_records(4)
    path = tmp_path / "run.bag"
    sink = RecordingSink(path)
    sink.open(None)  # type: ignore[arg-type]  # the recording needs nothing from the run's info
    for r in records:
        sink.write(r)
    summary = RunSummary(
        status="complete", frames=4, duration_s=0.3, wall_s=0.1, summary={}, bookmarks=[]
    )
    sink.close("complete", summary)
    assert summary.paths["recording"] == str(path)
    with open_recording(path) as rec:
        frames = list(rec.frames())
    assert [f.stamp_ns for f in frames] == [r.frame.stamp_ns for r in records]
    got = np.array([(f.command.v, f.command.w) for f in frames])
    np.testing.assert_allclose(got, [(r.applied.v, r.applied.w) for r in records], atol=1e-9)
    assert all(f.ground_truth is not None for f in frames)
    before = path.read_bytes()
    failed = RecordingSink(path)
    failed.open(None)  # type: ignore[arg-type]
    failed.write(records[0])
    failed.close("failed", None)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.bag"]  # no temporary left
