"""Backbone runtimes: the same maps from torch, ONNX Runtime and OpenVINO; clean fallbacks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vilam_viz.errors import ModelError
from vilam_viz.models import runtime as runtime_mod
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.modeling_vilam import VilamStudent
from vilam_viz.models.runtime import BackbonePass, compile_backbone, resolve_runtime
from vilam_viz.models.streaming import StreamingAttention, shared_unit_count

CAMERA_HZ = 15.0


def _frames(n: int, seed: int = 0) -> list[tuple[np.ndarray, int]]:
    rng = np.random.default_rng(seed)
    return [
        (rng.integers(0, 256, (120, 160, 3), dtype=np.uint8), 10**9 + round(i * 1e9 / CAMERA_HZ))
        for i in range(n)
    ]


def _pair(tiny_config, tiny_student_config) -> dict[str, VanpModel | VilamStudent]:
    teacher = VanpModel(tiny_config).eval()
    student = VilamStudent(teacher, tiny_student_config).eval()
    with torch.no_grad():
        for n, p in student.trainable_parameters().items():
            if "lora_B" in n:
                p.normal_(0, 0.3)
    return {"teacher": teacher, "student": student}


def test_backbone_pass_equals_each_models_own_features(tiny_config, tiny_student_config) -> None:
    pair = _pair(tiny_config, tiny_student_config)
    models = [pair["teacher"], pair["student"].merged()]  # type: ignore[union-attr]
    shared = shared_unit_count(models)
    assert 0 < shared < 9  # the stem and blocks up to layer3 are shared, layer4 is not
    example = torch.rand(1, 3, 64, 80)
    fn = compile_backbone(BackbonePass(models, shared), "torch", example, channels_last=False)
    x = torch.rand(3, 3, 64, 80)
    with torch.inference_mode():
        want = [m.frame_features(x) for m in models]
    got = fn(x)
    assert len(got) == 2
    for g, w in zip(got, want, strict=True):
        assert torch.equal(g, w)


@pytest.mark.parametrize("name", ["onnxruntime", "openvino"])
def test_other_runtimes_give_the_same_maps(name, tiny_config, tiny_student_config) -> None:
    if not runtime_mod.runtime_available(name):
        pytest.skip(f"{name} not installed (optional extra)")
    pair = _pair(tiny_config, tiny_student_config)
    exact = StreamingAttention(pair)
    other = StreamingAttention(
        pair, inference=tiny_config.inference.model_copy(update={"runtime": name})
    )
    assert other.runtime == name and exact.runtime == "torch"
    baseline = StreamingAttention(pair, use_cache=False)  # a batch of frames through the runtime
    other_nc = StreamingAttention(
        pair, use_cache=False, inference=tiny_config.inference.model_copy(update={"runtime": name})
    )
    worst = 0.0
    for img, t in _frames(8, seed=4):
        a, b = exact.step(img, t), other.step(img, t)
        c, d = baseline.step(img, t), other_nc.step(img, t)
        for k in a:
            for x, y in ((a[k], b[k]), (c[k], d[k])):
                worst = max(worst, float(np.abs(x.map - y.map).max()))
                worst = max(worst, float(np.abs(x.vanp_map - y.vanp_map).max()))
    assert worst < 1e-4


def test_auto_falls_back_to_torch_without_the_extras(monkeypatch) -> None:
    monkeypatch.setattr(runtime_mod.importlib.util, "find_spec", lambda name: None)
    assert resolve_runtime("auto") == "torch"
    with pytest.raises(ModelError, match=r"vilam-viz\[openvino\]"):
        resolve_runtime("openvino")
    with pytest.raises(ModelError, match=r"vilam-viz\[onnx\]"):
        resolve_runtime("onnxruntime")


def test_auto_prefers_the_first_installed(monkeypatch) -> None:
    monkeypatch.setattr(runtime_mod, "runtime_available", lambda name: name != "openvino")
    assert resolve_runtime("auto") == "onnxruntime"
    monkeypatch.setattr(runtime_mod, "runtime_available", lambda name: True)
    assert resolve_runtime("auto") == "openvino"


def test_models_runtime_reaches_the_stream() -> None:
    from vilam_viz.core.config import ModelsConfig
    from vilam_viz.models.factory import build_attention

    plain, _, _ = build_attention(ModelsConfig(students={}), [])
    assert plain.runtime == "torch"  # the sample teacher's own setting
    if not runtime_mod.runtime_available("onnxruntime"):
        pytest.skip("onnxruntime not installed (optional extra)")
    fast, _, _ = build_attention(ModelsConfig(students={}, runtime="onnxruntime"), [])
    assert fast.runtime == "onnxruntime"
    for img, t in _frames(3, seed=5):
        a, b = plain.step(img, t), fast.step(img, t)
    assert max(float(np.abs(a[k].map - b[k].map).max()) for k in a) < 1e-4
