"""The LoRA student: equal to the teacher before training, trains only adapters, saves/merges."""

from __future__ import annotations

import copy

import pytest
import torch

from vilam_viz.errors import ModelError
from vilam_viz.models.checkpoint import load_checkpoint
from vilam_viz.models.configuration_vanp import StudentConfig
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.modeling_vilam import VilamStudent, load_student


def _teacher(tiny_config) -> VanpModel:
    model = VanpModel(tiny_config.model_copy(update={"seed": 21})).eval()
    with torch.no_grad():  # non-trivial BN statistics, as a trained teacher has
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
    return model


def _frames(cfg, seed: int = 0) -> torch.Tensor:
    return torch.rand(
        2, cfg.obs_len, 3, *cfg.image_size, generator=torch.Generator().manual_seed(seed)
    )


def _perturb(student: VilamStudent, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in student.trainable_parameters().values():
            p.add_(torch.randn(p.shape, generator=g) * 0.3)


def test_student_before_training_gives_exactly_the_teachers_maps(tiny_config) -> None:
    teacher = _teacher(tiny_config)
    student = VilamStudent(teacher, StudentConfig(rank=2, alpha=4.0, backbone_targets=["*"])).eval()
    frames = _frames(tiny_config)
    with torch.no_grad():
        t, s = teacher.attention_maps(frames), student.attention_maps(frames)
    assert torch.equal(s.vanp, t.vanp)
    assert torch.equal(s.history, t.history)
    assert torch.equal(s.cls, t.cls)


def test_only_adapters_and_new_head_require_grad(tiny_config, tiny_student_config) -> None:
    teacher = _teacher(tiny_config)
    student = VilamStudent(teacher, tiny_student_config)
    trainable = student.trainable_parameters()
    assert trainable
    for name in trainable:
        assert ".lora_A." in name or ".lora_B." in name or "map_head.modules_to_save" in name, name
    assert any("map_head" in n for n in trainable)
    frozen = [n for n, p in student.named_parameters() if not p.requires_grad]
    assert any("visual_encoder.layer1.0.conv1" in n for n in frozen)
    # adapters where the config asks: layer4 convolutions and the history Transformer, never
    # the rest of the backbone or the (pretext-only) action encoder
    targets = student.target_names
    assert all(
        t.startswith(("visual_encoder.layer4.", "transformer_encoder.layers.")) for t in targets
    )
    assert "visual_encoder.layer4.0.downsample.0" in targets
    assert not any("action_encoder" in n for n in trainable)
    assert all(p.requires_grad for p in teacher.parameters())  # the teacher itself is untouched


def test_training_step_moves_only_adapters_and_keeps_bn_statistics(
    tiny_config, tiny_student_config
) -> None:
    teacher = _teacher(tiny_config)
    student = VilamStudent(teacher, tiny_student_config)
    before = {k: v.clone() for k, v in student.model.state_dict().items()}
    opt = torch.optim.AdamW(student.trainable_parameters().values(), lr=1e-2)
    student.train()
    for _ in range(2):
        maps = student.attention_maps(_frames(tiny_config, seed=1))
        loss = (
            1
            - torch.nn.functional.cosine_similarity(
                maps.history.flatten(1), torch.rand_like(maps.history.flatten(1)), dim=1
            ).mean()
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = student.model.state_dict()
    moved = {k for k in before if not torch.equal(before[k], after[k])}
    assert moved, "nothing trained"
    assert all(("lora_" in k) or ("modules_to_save" in k) for k in moved), sorted(moved)[:5]


def test_frozen_attention_weights_stay_exact_through_training_and_eval(
    tiny_config, tiny_student_config
) -> None:
    """peft merges LoRA into MultiheadAttention's frozen weights for each call and subtracts it
    after; (W + dW) - dW rounds, and the base drifted by an ulp per call (so a run resumed from
    its adapters, on the exact base, left the uninterrupted one). The base must stay the
    teacher's bit for bit, and the gradients must be the ones of the exact base."""
    teacher = _teacher(tiny_config)
    student = VilamStudent(teacher, tiny_student_config)
    _perturb(student)  # dW well above an ulp of W, as after some training
    exact = {k: v.clone() for k, v in teacher.state_dict().items()}
    twin = copy.deepcopy(student)  # its first call sees the same exact base
    opt = torch.optim.AdamW(student.trainable_parameters().values(), lr=1e-2)
    student.train()
    for seed in range(3):
        loss = student.attention_maps(_frames(tiny_config, seed=seed)).history.square().mean()
        opt.zero_grad()
        loss.backward()
        if seed == 0:  # the hook changes no gradient
            twin.train()
            twin.attention_maps(_frames(tiny_config, seed=0)).history.square().mean().backward()
            mine, theirs = student.trainable_parameters(), twin.trainable_parameters()
            assert all(torch.equal(mine[n].grad, theirs[n].grad) for n in mine)
        opt.step()
    student.eval()
    with torch.no_grad():
        student.attention_maps(_frames(tiny_config, seed=5))
    with torch.inference_mode():
        student.attention_maps(_frames(tiny_config, seed=6))
    student.train()
    student.attention_maps(_frames(tiny_config, seed=7)).history.sum().backward()
    base = {k: v for k, v in student.model.state_dict().items() if "lora_" not in k}
    base = {
        k.replace(".base_layer", "").replace(".original_module", ""): v
        for k, v in base.items()
        if "modules_to_save" not in k
    }
    attention = [k for k in exact if "self_attn" in k and k.endswith("weight")]
    assert attention and all(k in base for k in attention)
    changed = [k for k in exact if not torch.equal(exact[k], base[k])]
    assert not changed, changed


def test_unmerged_student_matches_merged_in_eval_and_inference_mode(
    tiny_config, tiny_student_config
) -> None:
    """Guards against torch's Transformer fast path, which skips adapters in eval mode."""
    teacher = _teacher(tiny_config)
    student = VilamStudent(teacher, tiny_student_config).eval()
    _perturb(student)
    merged = student.merged()
    assert type(merged) is VanpModel
    frames = _frames(tiny_config, seed=2)
    with torch.no_grad():
        s, m, t = (
            student.attention_maps(frames),
            merged.attention_maps(frames),
            teacher.attention_maps(frames),
        )
    with torch.inference_mode():
        si = student.attention_maps(frames)
    assert (s.cls - t.cls).abs().max() > 1e-2 and (s.history - t.history).abs().max() > 1e-2
    torch.testing.assert_close(s.cls, m.cls, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(s.history, m.history, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(si.cls, m.cls, rtol=1e-4, atol=1e-5)


def test_adapters_saved_apart_and_merged_checkpoint_reload(
    tmp_path, tiny_config, tiny_student_config
) -> None:
    teacher = _teacher(tiny_config)
    student = VilamStudent(teacher, tiny_student_config).eval()
    _perturb(student, seed=3)
    frames = _frames(tiny_config, seed=4)
    with torch.no_grad():
        want = student.attention_maps(frames)
    out = student.save_adapters(tmp_path / "adapters")
    size = (out / "adapters.safetensors").stat().st_size
    base = sum(v.numel() * 4 for v in teacher.state_dict().values())
    assert size < base / 2  # adapters only, not the base weights
    again = load_student(teacher, out).eval()
    with torch.no_grad():
        got = again.attention_maps(frames)
    assert torch.equal(got.history, want.history) and torch.equal(got.cls, want.cls)
    merged_dir = student.save_merged(tmp_path / "merged")
    plain, _ = load_checkpoint(merged_dir)
    with torch.no_grad():
        m = plain.attention_maps(frames)
    torch.testing.assert_close(m.history, want.history, rtol=1e-4, atol=1e-5)


def test_adapters_refuse_another_base(tmp_path, tiny_config, tiny_student_config) -> None:
    student = VilamStudent(_teacher(tiny_config), tiny_student_config)
    student.save_adapters(tmp_path / "a")
    other = VanpModel(tiny_config.model_copy(update={"seed": 99}))
    with pytest.raises(ModelError, match="adapters were trained on base"):
        load_student(other, tmp_path / "a")


def test_target_pattern_that_matches_nothing(tiny_config) -> None:
    with pytest.raises(ModelError, match=r"target 'layer9\.\*' matches no module"):
        VilamStudent(_teacher(tiny_config), StudentConfig(backbone_targets=["layer9.*"]))
