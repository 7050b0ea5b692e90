"""Methods that share a planner preset keep their own planner state (the map's ground memory)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vilam_viz.config import load_config
from vilam_viz.core.records import FrameResult
from vilam_viz.replay.config import PROJECT_ROOT, ReplayConfig
from vilam_viz.replay.run import replay_recording

SAMPLE = PROJECT_ROOT / "recordings" / "sample" / "scenario2_seed0.bag"
FRAMES = 30


def _replay(tmp: Path, methods: str) -> list[FrameResult]:
    cfg = load_config(ReplayConfig, None, [f"max_frames={FRAMES}", f"methods.run={methods}"])
    out: list[FrameResult] = []
    replay_recording(SAMPLE, cfg, tmp, on_frame=out.append)
    return out


def test_a_method_plans_the_same_with_or_without_another_on_the_same_preset(
    tmp_path: Path,
) -> None:
    if not SAMPLE.exists():
        pytest.skip("the sample recording is not in this checkout")
    cfg = load_config(ReplayConfig, None, [])
    specs = cfg.methods.specs
    assert specs["vanp"].planner == specs["vilam"].planner
    assert cfg.methods.planners[specs["vilam"].planner].social.memory_s  # a stateful preset
    alone = _replay(tmp_path / "alone", "[vilam]")
    both = _replay(tmp_path / "both", "[vanp,vilam]")
    assert len(alone) == len(both) == FRAMES
    compared = 0
    for a, b in zip(alone, both, strict=True):
        ma, mb = a.methods["vilam"], b.methods["vilam"]
        assert (ma is None) == (mb is None)
        if ma is None or mb is None:
            continue
        assert (ma.chosen, ma.command) == (mb.chosen, mb.command), a.index
        costs = {k: v for k, v in a.columns.items() if k.startswith("vilam/cost/")}
        assert costs, sorted(a.columns)[:20]
        assert costs == {k: b.columns[k] for k in costs}, a.index
        if ma.rollout is not None and mb.rollout is not None:
            assert np.array_equal(ma.rollout, mb.rollout)
        compared += 1
    assert compared > FRAMES // 2  # vilam planned on most frames, so the comparison means something
