"""A replay with `models.precision: auto` in a compiled runtime calibrates int8 on the first frames
of the recording it replays and says in metrics.json which precision ran and by how much."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.replay.fixtures import short_recording, tiny_config
from vilam_viz.models import runtime as runtime_mod
from vilam_viz.replay.run import replay_recording


def _notes(run: Path) -> list[str]:
    return list(json.loads((run / "metrics.json").read_text(encoding="utf-8"))["notes"])


@pytest.mark.skipif(
    not runtime_mod.runtime_available("onnxruntime"), reason="onnxruntime not installed"
)
def test_replay_calibrates_on_its_recording_and_states_the_precision(tmp_path: Path) -> None:
    bag = short_recording(tmp_path)
    common = {"max_frames": 3, "rerun": {"enabled": False}}
    auto = tiny_config(
        tmp_path,
        models={
            **tiny_config(tmp_path).models.model_dump(mode="json"),
            "precision": "auto",
            "runtime": "onnxruntime",
        },
        **common,
    )
    replay_recording(bag, auto, tmp_path / "auto")
    said = [n for n in _notes(tmp_path / "auto") if n.startswith("maps: ")]
    assert len(said) == 1, _notes(tmp_path / "auto")
    note = said[0]
    assert "in onnxruntime (precision auto)" in note
    assert "replay_crossing.bag" in note and "max abs" in note and "min cosine" in note
    assert note.startswith("maps: int8") or "int8 outside" in note  # either way, measured
    # the default (torch) replay says nothing new and reads no calibration frames
    replay_recording(bag, tiny_config(tmp_path, **common), tmp_path / "torch")
    assert not [n for n in _notes(tmp_path / "torch") if n.startswith("maps: ")]


@pytest.mark.skipif(
    not runtime_mod.runtime_available("onnxruntime"), reason="onnxruntime not installed"
)
def test_a_batch_calibrates_each_recording_on_its_own_frames(tmp_path: Path) -> None:
    from tests.conftest import ROOT
    from vilam_viz.replay.batch import batch_replay

    sample = ROOT / "recordings" / "sample" / "scenario2_seed0.bag"
    if not sample.exists():
        pytest.skip("the sample recording is not in this checkout")
    models = {**tiny_config(tmp_path).models.model_dump(mode="json")}
    models.update(precision="auto", runtime="onnxruntime")
    cfg = tiny_config(tmp_path, models=models, max_frames=3, rerun={"enabled": False})
    s = batch_replay([short_recording(tmp_path), sample], cfg, tmp_path / "out")
    assert not s.failed
    for run, name in (("replay_crossing", "replay_crossing.bag"), ("scenario2_seed0", sample.name)):
        said = [n for n in _notes(tmp_path / "out" / run) if n.startswith("maps: ")]
        assert len(said) == 1 and name in said[0], said  # its own frames, not the first run's
