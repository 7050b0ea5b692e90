"""Students load for inference without peft: the plain-torch merge equals peft's merge."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from vilam_viz.errors import ModelError
from vilam_viz.models.checkpoint import load_model, read_safetensors
from vilam_viz.models.configuration_vanp import StudentConfig
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.modeling_vilam import (
    ADAPTERS_NAME,
    VilamStudent,
    load_student,
    merged_student,
)
from vilam_viz.models.streaming import StreamingAttention

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "recordings" / "models"
SAMPLES = ("sample_student", "sample_student_no_history", "sample_student_people_only")
# the tolerance the student tests already hold merged against unmerged maps to
RTOL, ATOL = 1e-4, 1e-5


def _teacher(cfg) -> VanpModel:
    model = VanpModel(cfg.model_copy(update={"seed": 5})).eval()
    with torch.no_grad():  # trained-looking BN statistics
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
    return model


def _trained(teacher: VanpModel, config: StudentConfig, out: Path) -> Path:
    """A student whose adapters and heads moved away from zero, saved as adapters."""
    student = VilamStudent(teacher, config)
    g = torch.Generator().manual_seed(7)
    with torch.no_grad():
        for p in student.trainable_parameters().values():
            p.add_(torch.randn(p.shape, generator=g) * 0.3)
    return student.save_adapters(out)


@pytest.mark.parametrize(
    "config",
    [
        # 3×3 and 1×1 convolutions, the history Transformer's attention (in_proj and out_proj)
        # and linears, and a retrained map head
        StudentConfig(rank=2, alpha=4.0, train_map_head=True),
        # a motion student: a new head trained whole, LoRA on every convolution
        StudentConfig(rank=3, alpha=3.0, attention="motion", backbone_targets=["*"]),
    ],
    ids=["history", "motion"],
)
def test_plain_merge_equals_peft_merge(tmp_path, tiny_config, config) -> None:
    teacher = _teacher(tiny_config)
    adapters = _trained(teacher, config, tmp_path / "a")
    want = load_student(teacher, adapters).merged()
    got = merged_student(teacher, adapters)
    assert type(got) is VanpModel and not got.training
    assert got.cfg == want.cfg
    ws, gs = want.state_dict(), got.state_dict()
    assert gs.keys() == ws.keys()  # (peft re-registers in_proj_weight last: order differs)
    diff = {k: float((gs[k].float() - ws[k].float()).abs().max()) for k in ws}
    assert max(diff.values()) <= 1e-6, {k: d for k, d in diff.items() if d > 1e-6}
    # and the adapters did change the weights the config targets
    ts = teacher.state_dict()
    assert any(not torch.equal(gs[k], ts[k]) for k in ts if k.startswith("visual_encoder.layer4"))
    assert all(not p.requires_grad for p in got.parameters())
    frames = torch.rand(2, tiny_config.obs_len, 3, *tiny_config.image_size)
    with torch.no_grad():
        a, b = want.attention_maps(frames), got.attention_maps(frames)
    torch.testing.assert_close(b.vanp, a.vanp, rtol=RTOL, atol=ATOL)
    torch.testing.assert_close(b.history, a.history, rtol=RTOL, atol=ATOL)


def test_plain_merge_refuses_another_base_and_damaged_adapters(tmp_path, tiny_config) -> None:
    teacher = _teacher(tiny_config)
    adapters = _trained(teacher, StudentConfig(rank=2), tmp_path / "a")
    other = VanpModel(tiny_config.model_copy(update={"seed": 99}))
    with pytest.raises(ModelError, match="adapters were trained on base"):
        merged_student(other, adapters)
    # a tensor left out of the file: the error names the file and the key
    from safetensors.torch import save_file

    tensors, meta = read_safetensors(adapters / ADAPTERS_NAME)
    gone = next(k for k in tensors if k.endswith("self_attn.lora_B.weight"))
    del tensors[gone]
    save_file(tensors, str(adapters / ADAPTERS_NAME), metadata=meta)
    with pytest.raises(ModelError, match=rf"{ADAPTERS_NAME}: missing {gone}"):
        merged_student(teacher, adapters)


_CHILD = """
import json, sys
import numpy as np
from vilam_viz.models.factory import build_attention
from vilam_viz.core.config import ModelsConfig

names = sys.argv[2].split(",")
cfg = ModelsConfig.model_validate({
    "teacher": {"checkpoint": "recordings/models/sample_teacher"},
    "students": {n: {"adapters": f"recordings/models/{n}"} for n in names},
})
stream, kinds, notes = build_attention(cfg, names)
rng = np.random.default_rng(3)
maps = {}
for k in range(3):
    rgb = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    for name, r in stream.step(rgb, 1_000_000_000 + k * 100_000_000, "t").items():
        maps[f"{name}/{k}/map"] = r.map
        maps[f"{name}/{k}/vanp"] = r.vanp_map
np.savez(sys.argv[1], **maps)
print(json.dumps({"peft": "peft" in sys.modules, "transformers": "transformers" in sys.modules,
                  "notes": notes}))
"""


def test_sample_students_load_for_inference_without_peft(tmp_path) -> None:
    """In a fresh interpreter, loading the sample students as a run does imports neither peft nor
    transformers, and gives the maps of peft's merge (within the student tests' tolerance)."""
    out = tmp_path / "maps.npz"
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(out), ",".join(SAMPLES)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["peft"] is False and report["transformers"] is False, report
    assert not any("LEFT OUT" in n for n in report["notes"]), report["notes"]
    got = np.load(out)
    teacher, _ = load_model(MODELS / "sample_teacher")
    models: dict[str, VanpModel] = {"teacher": teacher.eval()}
    for n in SAMPLES:
        models[n] = load_student(teacher, MODELS / n).merged()  # peft's merge
    stream = StreamingAttention(models)
    rng = np.random.default_rng(3)
    torch.set_num_threads(1)
    for k in range(3):
        rgb = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
        for name, r in stream.step(rgb, 1_000_000_000 + k * 100_000_000, "t").items():
            np.testing.assert_allclose(got[f"{name}/{k}/map"], r.map, rtol=RTOL, atol=ATOL)
            np.testing.assert_allclose(got[f"{name}/{k}/vanp"], r.vanp_map, rtol=RTOL, atol=ATOL)
