"""The overlapped replay (prefetch thread, batched backbone) gives the sequential path's records."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vilam_viz.config import load_config
from vilam_viz.core.records import FrameResult
from vilam_viz.replay.config import DEMO_PRESET, PROJECT_ROOT, ReplayConfig
from vilam_viz.replay.run import replay_recording

SAMPLE = PROJECT_ROOT / "recordings" / "sample" / "scenario2_seed0.bag"
FRAMES = 40  # five batches of eight, as tests/expectations replays 40 frames


def _replay(tmp: Path, *sets: str) -> list[FrameResult]:
    """The demo's two variants on the sample recording with the sample models, first 40 frames."""
    cfg = load_config(ReplayConfig, None, [f"max_frames={FRAMES}", *sets], preset=DEMO_PRESET)
    out: list[FrameResult] = []
    replay_recording(SAMPLE, cfg, tmp / "run", on_frame=out.append)
    return out


def _columns(r: FrameResult) -> dict[str, float | None]:
    return {k: v for k, v in r.columns.items() if not k.startswith("latency/")}


@pytest.fixture(scope="module")
def sequential(tmp_path_factory: pytest.TempPathFactory) -> list[FrameResult]:
    if not SAMPLE.exists():
        pytest.skip("the sample recording is not in this checkout")
    return _replay(tmp_path_factory.mktemp("seq"), "pipeline.prefetch=false")


def test_prefetch_without_batching_is_bit_identical(
    sequential: list[FrameResult], tmp_path: Path
) -> None:
    got = _replay(tmp_path, "pipeline.prefetch=true", "pipeline.batch_frames=1")
    assert [r.index for r in got] == [r.index for r in sequential] == list(range(FRAMES))
    for a, b in zip(sequential, got, strict=True):
        assert _columns(a) == _columns(b), a.index
        assert a.step is not None and b.step is not None
        assert a.step.maps.keys() == b.step.maps.keys()
        for k in a.step.maps:
            assert np.array_equal(a.step.maps[k], b.step.maps[k]), (a.index, k)
        for m, mf in a.methods.items():
            other = b.methods[m]
            assert (mf is None) == (other is None)
            if mf is not None and other is not None:
                assert (mf.chosen, mf.command) == (other.chosen, other.command), (a.index, m)
                assert (mf.rollout is None) == (other.rollout is None)
                if mf.rollout is not None and other.rollout is not None:
                    assert np.array_equal(mf.rollout, other.rollout)
        assert np.array_equal(a.human_future, b.human_future)
        assert np.array_equal(a.goal, b.goal) and a.goal_source == b.goal_source


def test_batched_backbone_equals_the_sequential_path_to_float_rounding(
    sequential: list[FrameResult], tmp_path: Path
) -> None:
    """The default (batches of 8): same choices and commands, maps and metrics to ~1e-6."""
    got = _replay(tmp_path, "pipeline.prefetch=true", "pipeline.batch_frames=8")
    assert [r.index for r in got] == [r.index for r in sequential]
    for a, b in zip(sequential, got, strict=True):
        assert a.step is not None and b.step is not None
        for k in a.step.maps:
            np.testing.assert_allclose(b.step.maps[k], a.step.maps[k], rtol=0, atol=1e-5)
        for m, mf in a.methods.items():
            other = b.methods[m]
            assert (mf is None) == (other is None)
            if mf is not None and other is not None:
                assert (mf.chosen, mf.command) == (other.chosen, other.command), (a.index, m)
        ca, cb = _columns(a), _columns(b)
        assert ca.keys() == cb.keys()
        for k, v in ca.items():
            w = cb[k]
            assert (v is None) == (w is None), (a.index, k)
            if v is not None and w is not None:
                assert math.isclose(v, w, rel_tol=1e-5, abs_tol=1e-5), (a.index, k, v, w)


def test_step_many_equals_step_frame_by_frame() -> None:
    """One batched backbone pass over 12 frames, then the heads per frame: `step`'s maps and
    history, also across a recording that goes back in time (its cache is reset)."""
    if not SAMPLE.exists():
        pytest.skip("the sample recording is not in this checkout")
    from vilam_viz.models.factory import build_attention
    from vilam_viz.recording import open_recording

    cfg = load_config(ReplayConfig, None, [], preset=DEMO_PRESET)
    with open_recording(SAMPLE, cfg.recording) as rec:
        frames = [f for _, f in zip(range(12), rec.frames(), strict=False)]
    rgbs = [f.image.rgb() for f in frames]
    stamps = [f.stamp_ns for f in frames]
    stamps = stamps[:8] + [t - stamps[8] + stamps[0] for t in stamps[8:]]  # back in time at 8
    one, _, _ = build_attention(cfg.models, ["vilam", "vilam_no_history"], include_teacher=True)
    many, _, _ = build_attention(cfg.models, ["vilam", "vilam_no_history"], include_teacher=True)
    seq = [one.step(r, t, "rec") for r, t in zip(rgbs, stamps, strict=True)]
    bat = many.step_many(rgbs[:5], stamps[:5], "rec") + many.step_many(rgbs[5:], stamps[5:], "rec")
    assert len(bat) == len(seq) == 12
    for a, b in zip(seq, bat, strict=True):
        assert a.keys() == b.keys()
        for n in a:
            assert a[n].history_stamps_ns == b[n].history_stamps_ns
            for field in ("map", "vanp_map", "history_map"):
                x, y = getattr(a[n], field), getattr(b[n], field)
                np.testing.assert_allclose(y, x, rtol=0, atol=1e-5)
    assert seq[8]["teacher"].history_stamps_ns == (stamps[8],) * len(
        seq[8]["teacher"].history_stamps_ns
    )


def test_a_read_failure_keeps_the_frames_the_sequential_path_keeps(tmp_path: Path) -> None:
    """A damaged message at frame 100: the pipeline hands over every frame observed before the
    failure (none left in a half-filled batch), as many as the sequential path replays."""
    from tests.recording import mutate as m
    from tests.recording.synth import make_frames
    from tests.replay.fixtures import tiny_config
    from vilam_viz.errors import RecordingError
    from vilam_viz.recording import write_frames

    good = write_frames(tmp_path / "good.bag", list(make_frames(120)), chunk_bytes=50_000)
    bad = m.rewrite_bag(good, tmp_path / "mid.bag", m.flip_gt_key_at(100, '"radius"'))
    kept: dict[str, list] = {}
    for name, pipeline in (("seq", {"prefetch": False}), ("pipe", {"batch_frames": 8})):
        cfg = tiny_config(tmp_path, pipeline=pipeline, rerun={"enabled": False})
        kept[name] = []
        with pytest.raises(RecordingError, match="damaged keys"):
            replay_recording(bad, cfg, tmp_path / name, on_frame=kept[name].append)
        kept[name] = [r.index for r in kept[name]]
    assert 0 < len(kept["seq"]) < 100
    assert kept["pipe"] == kept["seq"] == list(range(len(kept["seq"])))


def test_startup_objects_are_frozen_during_the_frames_only(tmp_path: Path) -> None:
    """The objects alive before the frames (models, imports) are out of the collector's passes
    while the frames run (gc.freeze), and collectable again once the run ends; a caller that
    froze objects itself (as importing torch through the models package does) keeps its freeze,
    and the frames' start-up objects are frozen on top of it."""
    import gc

    if not SAMPLE.exists():
        pytest.skip("the sample recording is not in this checkout")
    cfg = load_config(ReplayConfig, None, ["max_frames=3"], preset=DEMO_PRESET)
    gc.unfreeze()  # (harmless: whatever an earlier test froze becomes collectable again)
    during: list[int] = []
    replay_recording(
        SAMPLE, cfg, tmp_path / "a", on_frame=lambda r: during.append(gc.get_freeze_count())
    )
    assert len(during) == 3 and min(during) > 0
    assert gc.get_freeze_count() == 0  # handed back to the collector
    keep = [[] for _ in range(1000)]  # objects of the caller's, alive through its own freeze
    gc.freeze()  # a caller's own freeze stays as it is
    try:
        mine = gc.get_freeze_count()
        seen: list[int] = []
        replay_recording(
            SAMPLE, cfg, tmp_path / "b", on_frame=lambda r: seen.append(gc.get_freeze_count())
        )
        # frozen on top (the replay's start-up objects too), never unfrozen under the caller
        assert len(seen) == 3 and all(c > mine for c in seen)
        assert gc.get_freeze_count() >= len(keep)
    finally:
        gc.unfreeze()
