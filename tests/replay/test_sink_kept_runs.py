"""The Rerun sink's drawn candidates kept per shared grid between records: a grid's arrays kept
only while nothing can change them, so every record is drawn from its own values."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from tests.replay.fixtures import tiny_config
from tests.viz.rrd import contents, verify
from vilam_viz.core.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.run import replay_recording
from vilam_viz.viz import replay_sink

GRID = ("trajectories", "pixels", "pixels_valid")


class _Keep:
    """Keeps what a replay hands its sinks, to feed them again."""

    def __init__(self) -> None:
        self.info: RunInfo | None = None
        self.records: list[FrameResult] = []
        self.end: tuple[RunStatus, RunSummary | None] | None = None

    def open(self, info: RunInfo) -> None:
        self.info = info

    def write(self, result: FrameResult) -> None:
        self.records.append(result)

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        self.end = (status, summary)


def _in_buffers(records: list[FrameResult]) -> list[tuple[FrameResult, dict[str, np.ndarray]]]:
    """Each record with its plans' grid arrays replaced by one writeable buffer per field and
    shape for the whole run (as a planner that reuses its buffers), and the values to copy in."""
    buffers: dict[tuple[str, tuple[int, ...], str], np.ndarray] = {}
    out = []
    for r in records:
        assert r.step is not None
        plan = next(iter(r.step.plans.values()))
        values = {f: np.asarray(getattr(plan, f)) for f in GRID}
        bufs = {
            f: buffers.setdefault((f, v.shape, v.dtype.str), np.empty_like(v))
            for f, v in values.items()
        }
        plans = {k: dataclasses.replace(p, **bufs) for k, p in r.step.plans.items()}
        step = dataclasses.replace(r.step, plans=plans)
        out.append((dataclasses.replace(r, step=step), values))
    return out


def test_a_planner_reusing_writeable_buffers_is_drawn_from_each_records_values(
    recording: Path, tmp_path: Path
) -> None:
    kept = _Keep()
    cfg: ReplayConfig = tiny_config(tmp_path, max_frames=20)
    replay_recording(recording, cfg, tmp_path / "run", make_sinks=lambda out, c: [kept])
    assert kept.info is not None and kept.end is not None and len(kept.records) == 20
    # the case that tells: a record whose grid values changed but some chosen candidate did not
    told = 0
    for a, b in zip(kept.records, kept.records[1:], strict=False):
        assert a.step is not None and b.step is not None
        pa_, pb = next(iter(a.step.plans.values())), next(iter(b.step.plans.values()))
        if not np.array_equal(pa_.pixels, pb.pixels, equal_nan=True):
            told += sum(
                int(a.step.plans[m].chosen) == int(b.step.plans[m].chosen) for m in a.step.plans
            )
    assert told > 0
    files = {}
    for name in ("as_made", "buffers"):
        sink = replay_sink(tmp_path / f"{name}.rrd", cfg)
        sink.open(kept.info)
        if name == "as_made":
            for r in kept.records:
                sink.write(r)
        else:
            for r, values in _in_buffers(kept.records):
                for f, v in values.items():
                    buf = getattr(next(iter(r.step.plans.values())), f)  # type: ignore[union-attr]
                    buf[...] = v  # changed in place, the same object every record
                sink.write(r)
        sink.close(*kept.end)
        files[name] = tmp_path / f"{name}.rrd"
        assert verify(files[name]).returncode == 0
    made, reused = contents(files["as_made"]), contents(files["buffers"])
    assert made.keys() == reused.keys()
    drawn = [k for k in made if "/plan/" in k]
    assert len(drawn) > 8
    for key in drawn:
        assert reused[key] == made[key], f"{key} differs"
