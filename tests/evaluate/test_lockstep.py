"""The lockstep closed loop: K episodes stepped together, one batched model call per step, and
records that do not depend on K, on which episodes share a batch, or on --workers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from vilam_viz.errors import EvalError
from vilam_viz.evaluate import EvaluateConfig, run_evaluation
from vilam_viz.evaluate.episode import record_file
from vilam_viz.evaluate.schedule import plan_episodes
from vilam_viz.executors import ExecutorSpec
from vilam_viz.models.checkpoint import load_model
from vilam_viz.models.modeling_vilam import merged_student
from vilam_viz.models.streaming import StreamingAttention

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "recordings" / "models"
# wall-clock figures differ run to run: everything else of a record must be byte-identical
TIMING = ("wall_s", "steps_per_s", "latency_ms")


def _grid(**kw: object) -> EvaluateConfig:
    base: dict[str, object] = {
        "scenarios": [2],
        "trials": 2,
        "time_limit_s": 3.0,
        "methods": {"run": ["vilam", "vanp", "dwa_lidar"]},
        "rerun": {"enabled": False},
        "figures": {"formats": ["png"], "all_trials": False},
    }
    return EvaluateConfig.model_validate({**base, **kw})


def _records(cfg: EvaluateConfig, out: Path) -> dict[str, bytes]:
    got = {}
    for spec in plan_episodes(cfg):
        rec = json.loads(record_file(out, spec).read_text(encoding="utf-8"))
        assert rec["status"] == "ok", rec.get("error")
        for k in TIMING:
            rec.pop(k)
        got[spec.id] = json.dumps(rec, sort_keys=True).encode()
    return got


@pytest.mark.slow
def test_records_do_not_depend_on_k_batch_mates_or_workers(tmp_path: Path) -> None:
    runs = {}
    for name, kw, executor in (
        ("k1", {"lockstep": 1}, None),
        ("k3", {"lockstep": 3}, None),
        ("k2_workers2", {"lockstep": 2, "workers": 2}, ExecutorSpec.resolve(None, 2)),
    ):
        cfg = _grid(**kw)
        summary = run_evaluation(cfg, tmp_path / name, write_outputs=False, executor=executor)
        assert summary.ran == 6 and not summary.crashed
        runs[name] = _records(cfg, tmp_path / name)
    assert runs["k1"] == runs["k3"] == runs["k2_workers2"]
    # the same config hash (K and workers only choose how episodes are run) ...
    assert _grid(lockstep=1).episode_hash() == _grid(lockstep=3).episode_hash()
    # ... and another than the one-at-a-time loop's, whose records it must not mix with
    assert _grid(lockstep=1).episode_hash() != _grid().episode_hash()
    assert _grid().episode_hash() == _grid(lockstep=0, lockstep_batch=4).episode_hash()


def test_fixed_shape_batch_rows_do_not_depend_on_each_other() -> None:
    """The property lockstep rests on: at one batch shape, a frame's maps are bitwise the same
    whatever frames of other recordings share its batch, in whichever row it sits."""
    torch.set_num_threads(1)
    teacher, _ = load_model(MODELS / "sample_teacher")
    models = {
        "teacher": teacher.eval(),
        "vilam": merged_student(teacher, MODELS / "sample_student"),
    }
    rng = np.random.default_rng(0)
    ours = [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(4)]
    stamps = [1_000_000_000 + k * 100_000_000 for k in range(4)]
    maps = []
    for others, row in ((0, 0), (3, 3), (7, 5), (2, 1)):
        stream = StreamingAttention(models)
        got = []
        for k in range(4):
            rgbs = [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(others)]
            ids = [f"other{j}" for j in range(others)]
            rgbs.insert(row, ours[k])
            ids.insert(row, "ours")
            out = stream.step_streams(rgbs, [stamps[k]] * len(rgbs), ids, batch_size=8)
            got.append({n: (r.map, r.vanp_map, r.history_map) for n, r in out[row].items()})
        maps.append(got)
    for other in maps[1:]:
        for k in range(4):
            for n in models:
                for a, b in zip(maps[0][k][n], other[k][n], strict=True):
                    np.testing.assert_array_equal(a, b)
    # and batch 1 is not bitwise batch 8 (why the reference loop stays the default)
    single = StreamingAttention(models).step(ours[0], stamps[0], "ours")
    assert any(not np.array_equal(single[n].vanp_map, maps[0][0][n][1]) for n in models)


def test_lockstep_must_fit_the_batch_and_is_refused_on_ray(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="do not fit a model batch"):
        _grid(lockstep=9, lockstep_batch=8)
    cfg = _grid(lockstep=2)
    with pytest.raises(EvalError, match="not on Ray"):
        run_evaluation(
            cfg, tmp_path / "r", write_outputs=False, executor=ExecutorSpec(kind="ray", workers=2)
        )
