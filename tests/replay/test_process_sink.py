"""ProcessSink: the Rerun sink in a child process, its errors and paths back in the replay."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.replay.fixtures import (
    kill_replay_and_outlive_children,
    tiny_config,
    tiny_config_file,
)
from tests.viz.rrd import contents, verify
from vilam_viz.core.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.core.sinks import HELD_MIN_BYTES, ProcessSink, RecordPacker, RecordUnpacker
from vilam_viz.errors import ReplayError
from vilam_viz.recording import open_recording
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.run import ReplayStart, replay_recording, sink_in_child, usable_cores
from vilam_viz.viz import replay_sinks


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


def _tally_pid(run: Path) -> int:
    return int((run / "frames.txt").read_text(encoding="utf-8").splitlines()[0].split()[1])


def test_auto_logs_in_the_child_from_sink_process_frames_on(
    recording: Path, tmp_path: Path
) -> None:
    auto = {"sink_process": "auto", "sink_process_frames": 5}
    long_run = replay_recording(
        recording,
        tiny_config(tmp_path, max_frames=5, pipeline=auto),
        tmp_path / "long",
        make_sinks=tally_sinks,
    )
    short_run = replay_recording(
        recording,
        tiny_config(tmp_path, max_frames=4, pipeline=auto),
        tmp_path / "short",
        make_sinks=tally_sinks,
    )
    assert long_run.frames == 5 and short_run.frames == 4
    child = _tally_pid(tmp_path / "long") != os.getpid()
    assert child == (usable_cores() >= 2)  # one core: the thread always
    assert _tally_pid(tmp_path / "short") == os.getpid()  # below the frame count: in process
    # the frame count comes from the recording's index when max_frames does not cap it
    cfg = tiny_config(tmp_path, pipeline=auto)
    with open_recording(recording, cfg.recording) as rec:
        frames = sum(1 for _ in rec.frames())
    assert sink_in_child(cfg, tally_sinks, frames) == (usable_cores() >= 2)
    assert not sink_in_child(cfg, tally_sinks, 4)
    assert not sink_in_child(cfg.model_copy(update={"max_frames": 4}), tally_sinks, frames)
    assert not sink_in_child(cfg, lambda o, c: [], frames)  # not picklable: the thread


def test_the_child_starts_before_the_models_and_ends_with_a_failure_before_its_sinks(
    recording: Path, tmp_path: Path
) -> None:
    cfg = tiny_config(tmp_path, max_frames=6, pipeline={"sink_process": True})
    seen: list[list[str]] = []

    def start(_: ReplayStart) -> None:  # after the models loaded, before any sink opened
        seen.append([p.name for p in multiprocessing.active_children() if p.is_alive()])
        raise ReplayError("stopped before the first frame")

    with pytest.raises(ReplayError, match="stopped before the first frame"):
        replay_recording(recording, cfg, tmp_path / "run", make_sinks=tally_sinks, on_start=start)
    assert seen == [["replay-sink"]]  # already running while the models loaded
    assert multiprocessing.active_children() == []  # ended with the run
    assert not (tmp_path / "run").exists() and not (tmp_path / "run.failed").exists()


def test_the_rrd_is_the_same_from_the_child_and_the_thread(recording: Path, tmp_path: Path) -> None:
    files = {}
    for mode in (False, True):
        cfg = tiny_config(tmp_path, max_frames=12, pipeline={"sink_process": mode})
        out = tmp_path / f"process_{mode}"
        summary = replay_recording(recording, cfg, out, make_sinks=replay_sinks)
        assert summary.status == "complete" and summary.paths["rrd"] == str(out / "replay.rrd")
        files[mode] = out / "replay.rrd"
        assert verify(files[mode]).returncode == 0
    thread, child = contents(files[False]), contents(files[True])
    assert thread.keys() == child.keys() and len(thread) > 50
    for key, value in thread.items():
        if key == "timelines":
            assert child[key] == value
            continue
        temporal, static = value
        assert child[key][0] == temporal, f"{key} differs"
        # static rows have no time: the order the reader lists their chunks in is the SDK's
        # batching (another process flushes at other moments), not data
        assert _row_set(child[key][1]) == _row_set(static), f"{key}'s static rows differ"


def _row_set(columns: dict[str, list[object]]) -> list[str]:
    """Rows of `rows()`'s columns as sorted reprs (compared without their order)."""
    n = len(next(iter(columns.values()), []))
    return sorted(repr({k: v[i] for k, v in sorted(columns.items())}) for i in range(n))


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads /proc")
def test_a_killed_replay_takes_its_sink_process_with_it(recording: Path, tmp_path: Path) -> None:
    cfg = tiny_config_file(tmp_path, pipeline={"sink_process": True})
    kill_replay_and_outlive_children(tmp_path / "run", recording, cfg, "sink process")


def test_a_script_without_a_main_guard_replays_once_with_the_child(
    recording: Path, tmp_path: Path
) -> None:
    # spawn would run the parent's script again in the child: a researcher's script without an
    # `if __name__ == "__main__"` guard then replayed twice, the child failing
    script = tmp_path / "replay_once.py"
    cfg = tiny_config_file(tmp_path, max_frames=4, pipeline={"sink_process": True})
    script.write_text(
        "from pathlib import Path\n"
        "from vilam_viz.config import load_config\n"
        "from vilam_viz.replay.config import ReplayConfig\n"
        "from vilam_viz.replay.run import replay_recording\n"
        "from vilam_viz.viz import replay_sinks\n"
        f"cfg = load_config(ReplayConfig, Path({str(cfg)!r}), [])\n"
        f"s = replay_recording(Path({str(recording)!r}), cfg, Path({str(tmp_path / 'run')!r}),"
        " make_sinks=replay_sinks)\n"
        "print('replayed', s.frames, s.paths['rrd'])\n",
        encoding="utf-8",
    )
    res = subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"},
        cwd=Path(__file__).resolve().parents[2],
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.splitlines() == [f"replayed 4 {tmp_path / 'run' / 'replay.rrd'}"]
    assert verify(tmp_path / "run" / "replay.rrd").returncode == 0


def _bits(a: np.ndarray) -> bytes:
    return a.dtype.str.encode() + repr(a.shape).encode() + a.tobytes()


def test_arrays_the_record_before_carried_travel_as_references() -> None:
    rng = np.random.default_rng(0)
    grid = rng.normal(size=(231, 30, 3)).transpose(1, 0, 2)  # a view, neither C nor F order
    grid.setflags(write=False)
    small = np.arange(10.0)  # below HELD_MIN_BYTES: always sent
    packer, unpacker = RecordPacker(), RecordUnpacker()

    def send(record: dict) -> tuple[dict, int]:
        data = packer.dumps(record)
        return unpacker.loads(data), len(data)

    vlm = rng.random((120, 160), dtype=np.float32)
    first, n1 = send({"grid": grid, "again": grid, "map": vlm, "small": small})
    assert n1 > grid.nbytes + vlm.nbytes
    assert _bits(first["grid"]) == _bits(grid) and _bits(first["map"]) == _bits(vlm)
    assert first["again"] is first["grid"] and not first["grid"].flags.writeable
    # the same grid object and a new map of the same values: references, the child's arrays
    second, n2 = send({"grid": grid, "again": grid, "map": vlm.copy(), "small": small + 1})
    assert n2 < n1 - grid.nbytes - vlm.nbytes + 1000
    assert second["grid"] is first["grid"] and second["again"] is first["grid"]
    assert second["map"] is first["map"] and _bits(second["small"]) == _bits(small + 1)
    # two distinct arrays of the same values stay two in the child
    third, _ = send({"a": vlm.copy(), "b": vlm.copy()})
    assert third["a"] is not third["b"] and _bits(third["a"]) == _bits(third["b"]) == _bits(vlm)
    # only the record before's arrays are held: the grid, left out of the third, travels again
    fourth, n4 = send({"grid": grid})
    assert n4 > grid.nbytes and _bits(fourth["grid"]) == _bits(grid)
    assert fourth["grid"] is not first["grid"]


def test_an_array_changed_in_place_travels_again() -> None:
    a = np.zeros(HELD_MIN_BYTES // 8 * 4)
    packer, unpacker = RecordPacker(), RecordUnpacker()
    first = unpacker.loads(packer.dumps([a]))[0]
    a[7] = 2.5
    second = unpacker.loads(packer.dumps([a]))[0]
    assert second[7] == 2.5 and first[7] == 0.0
    a[3] = -0.0  # equal to 0.0, another bit pattern
    third = unpacker.loads(packer.dumps([a]))[0]
    assert np.signbit(third[3]) and _bits(third) == _bits(a)
    # the same bits again, whatever the order they are kept in: the Fortran copy travels anew
    f = np.asfortranarray(np.arange(HELD_MIN_BYTES, dtype=np.float64).reshape(16, -1))
    c = np.ascontiguousarray(f)
    got_c = unpacker.loads(packer.dumps([c]))[0]
    got_f = unpacker.loads(packer.dumps([f]))[0]
    assert got_f is not got_c and got_f.flags.f_contiguous and not got_f.flags.c_contiguous
    assert _bits(got_f) == _bits(f)
