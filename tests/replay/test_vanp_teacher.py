"""`replay --teacher vanp.pth` in one flag (issue 13): a VANP-format `.pth` of the paper preset
(made here from our own network, grouped as VANP's train_pretext.py saves it) is matched to the
preset with its shapes, whatever the run's configured teacher preset; the sample students, made
for the small sample teacher, are left out with a note instead of failing the run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from tests.cli import inproc
from tests.replay.fixtures import short_recording
from vilam_viz.config import CONFIGS_DIR
from vilam_viz.errors import ModelError
from vilam_viz.models.factory import infer_vanp_preset, load_preset
from vilam_viz.models.modeling_vanp import VanpModel

GROUPS = (
    "visual_encoder",
    "transformer_encoder",
    "img_compressor",
    "action_encoder",
    "action_compressor",
)
PAPER = CONFIGS_DIR / "models" / "vanp_paper.yaml"
SMALL = CONFIGS_DIR / "models" / "vanp_small.yaml"


@pytest.fixture(scope="module")
def paper_pth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    model = VanpModel(load_preset(preset=PAPER).model)
    sd = model.state_dict()
    data: dict[str, object] = {"epoch": 3, "model_name": "PretextModel"}
    for g in GROUPS:
        data[g] = {k[len(g) + 1 :]: v for k, v in sd.items() if k.startswith(g + ".")}
    path = tmp_path_factory.mktemp("vanp") / "vanp.pth"
    torch.save(data, path)
    return path


def test_architecture_inferred_from_the_shapes(paper_pth: Path, tmp_path: Path) -> None:
    preset, used = infer_vanp_preset(paper_pth, SMALL)  # configured small, file is paper-sized
    assert (
        used == PAPER
        and preset.model.backbone.depth == load_preset(preset=PAPER).model.backbone.depth
    )
    data = torch.load(paper_pth, weights_only=True)
    data["img_compressor"] = {
        k: v[:, :100] if v.ndim == 2 else v for k, v in data["img_compressor"].items()
    }
    odd = tmp_path / "odd.pth"
    torch.save(data, odd)
    with pytest.raises(ModelError) as err:
        infer_vanp_preset(odd, SMALL)
    assert "none of the teacher presets" in str(err.value)
    assert "--set models.teacher.preset=" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.slow
def test_replay_with_a_vanp_pth_in_one_flag(paper_pth: Path, tmp_path: Path) -> None:
    """In-process (`tests.cli.inproc.run`): the run's notes and methods are the point, not the
    process (tests/cli/test_replay_cli.py runs replay as a subprocess)."""
    rec = short_recording(tmp_path)
    out = tmp_path / "run"
    r = inproc.run(
        "replay",
        str(rec),
        "--teacher",
        str(paper_pth),
        "--out",
        str(out),
        "--max-frames",
        "3",
        "--no-rrd",
    )
    assert r.rc == 0, r.err
    metrics = json.loads((out / "metrics.json").read_text())
    notes = " | ".join(metrics["notes"])
    assert "architecture vanp_paper.yaml, inferred from the checkpoint's shapes" in notes
    assert "vilam: LEFT OUT, it does not fit this teacher" in notes
    assert "methods left out with their student" in notes
    assert metrics["frames"] == 3 and "vanp" in metrics["methods"]
    assert not any(m.startswith("vilam") for m in metrics["methods"])
