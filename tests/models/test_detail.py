"""The opt-in layer3 detail head of a motion student (`detail_layer: layer3`): starts as today's
map, trains, streams like the batch path, saves, merges without peft, refuses what it cannot do."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch

from vilam_viz.config import load_config
from vilam_viz.errors import ConfigError, ModelError
from vilam_viz.models.checkpoint import load_checkpoint
from vilam_viz.models.configuration_vanp import StudentConfig, VanpConfig, VanpPreset
from vilam_viz.models.modeling_vanp import DetailHead, VanpModel, map_size
from vilam_viz.models.modeling_vilam import VilamStudent, load_student, merged_student
from vilam_viz.models.preprocess import prepare
from vilam_viz.models.streaming import StreamingAttention
from vilam_viz.train.distill_config import DistillPreset


def _teacher(cfg: VanpConfig) -> VanpModel:
    return VanpModel(cfg.model_copy(update={"seed": 5})).eval()


def _config(**over: object) -> StudentConfig:
    return StudentConfig(
        rank=2,
        alpha=4.0,
        dropout=0.0,
        backbone_targets=["layer4.*"],
        attention="motion",
        **over,  # type: ignore[arg-type]
    )


def _student(cfg: VanpConfig, **over: object) -> VilamStudent:
    return VilamStudent(_teacher(cfg), _config(**over)).eval()


def _frames(cfg: VanpConfig, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(2, cfg.obs_len, 3, *cfg.image_size, generator=g)


def _perturb(student: VilamStudent, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in student.trainable_parameters().values():
            p.add_(torch.randn(p.shape, generator=g) * 0.3)


@pytest.mark.parametrize("upscale", [1, 2, 4])
def test_detail_head_starts_as_todays_map_and_one_step_changes_it(tiny_config, upscale) -> None:
    """Zero-initialised: the map equals the head-less student's exactly (same seed, same
    LoRA draws); one optimisation step on the head alone makes it differ."""
    frames = _frames(tiny_config)
    torch.manual_seed(0)
    plain = _student(tiny_config, motion_upscale=upscale)
    rng_plain = torch.random.get_rng_state()
    torch.manual_seed(0)
    detail = _student(tiny_config, motion_upscale=upscale, detail_layer="layer3")
    # the head draws from its own seed: the global stream (LoRA's draws) is left as it was
    assert torch.equal(torch.random.get_rng_state(), rng_plain)
    assert detail.model.detail_head is not None and plain.model.detail_head is None
    with torch.no_grad():
        want, got = plain.attention_maps(frames), detail.attention_maps(frames)
    assert want.motion is not None and got.motion is not None
    assert got.motion.shape[1:] == map_size(detail.cfg)
    assert torch.equal(got.motion, want.motion)
    assert torch.equal(got.history, want.history) and torch.equal(got.vanp, want.vanp)
    head = {n: p for n, p in detail.trainable_parameters().items() if "detail_head" in n}
    assert head and all("detail_head.modules_to_save" in n for n in head)
    opt = torch.optim.SGD(head.values(), lr=0.5)
    target = torch.rand_like(got.motion)
    detail.train()
    loss = (detail(frames) - target).square().mean()
    loss.backward()
    opt.step()
    detail.eval()
    with torch.no_grad():
        after = detail.attention_maps(frames)
    assert after.motion is not None
    assert float((after.motion - want.motion).abs().max()) > 1e-4
    assert torch.equal(after.history, want.history)  # the head touches the motion map only


def test_detail_head_reads_the_newest_frames_layer3(tiny_config) -> None:
    """The ResNet hands out layer3's output (7×8 at 98×126) beside layer4's from one pass, and
    the trained head's read-out of the newest frame's layer3 is what moves the map."""
    student = _student(tiny_config, motion_upscale=2, detail_layer="layer3")
    _perturb(student, seed=1)
    frames = _frames(tiny_config, seed=2)
    model = student.model
    enc = model.visual_encoder
    x = model.normalize(frames.flatten(0, 1))
    with torch.no_grad():
        l3, l4 = enc.forward_layers34(x)
        stages = enc.forward_stages(x)
        assert torch.equal(l3, stages["layer3"]) and torch.equal(l4, stages["layer4"])
        assert l3.shape[2:] == (7, 8) and l4.shape[2:] == (4, 4)
        feats = l4.view(2, tiny_config.obs_len, *l4.shape[1:])
        newest3 = l3.view(2, tiny_config.obs_len, *l3.shape[1:])[:, -1]
        want = model.attention_maps(frames).motion
        got = model.maps_from_features(feats, newest3).motion
        oldest = model.maps_from_features(feats, l3.view(2, -1, *l3.shape[1:])[:, 0]).motion
    assert want is not None and got is not None and oldest is not None
    assert torch.equal(got, want)  # the batch path reads the newest frame's layer3
    assert not torch.allclose(oldest, want, atol=1e-4)  # ... and what it reads matters


def test_detail_student_streams_like_the_batch_path(tiny_config) -> None:
    student = _student(tiny_config, motion_upscale=2, detail_layer="layer3")
    _perturb(student, seed=3)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(20)]
    stamps = [10**9 + round(i * 1e9 / 15) for i in range(20)]
    teacher = _teacher(tiny_config)
    cached = StreamingAttention({"teacher": teacher, "model": student})
    assert cached.shared_units > 0  # layer3 comes from the shared trunk
    alone = StreamingAttention(student)
    plain = StreamingAttention(student, use_cache=False)
    batched = StreamingAttention(student).step_many(images, stamps, "r")
    lockstep = StreamingAttention(student)
    for i, (img, t) in enumerate(zip(images, stamps, strict=True)):
        a = cached.step(img, t, "r")["model"]
        b = plain.step(img, t, "r")["model"]
        c = alone.step(img, t, "r")["model"]
        s = lockstep.step_streams([img], [t], ["r"], batch_size=3)[0]["model"]
        # other batch shapes round the convolutions differently (about 1e-6 in the features)
        np.testing.assert_allclose(a.map, b.map, rtol=1e-4, atol=5e-5)
        np.testing.assert_array_equal(a.map, c.map)
        np.testing.assert_allclose(a.map, batched[i]["model"].map, rtol=1e-4, atol=5e-5)
        np.testing.assert_allclose(a.map, s.map, rtol=1e-4, atol=5e-5)
    used = [stamps.index(t) for t in a.history_stamps_ns]
    frames = torch.cat([prepare(images[i], tiny_config.image_size) for i in used])[None]
    with torch.no_grad():
        want = student.attention_maps(frames)
    assert want.motion is not None
    np.testing.assert_allclose(a.map, want.motion[0].numpy(), rtol=1e-4, atol=1e-5)
    # without its head the same student streams another map: the stream serves the head's
    student.model.detail_head = None
    with torch.no_grad():
        headless = student.attention_maps(frames).motion
    assert headless is not None and not np.allclose(a.map, headless[0].numpy(), atol=1e-4)


def test_detail_student_saves_reloads_and_merges_without_peft(tmp_path, tiny_config) -> None:
    student = _student(tiny_config, motion_upscale=2, detail_layer="layer3")
    _perturb(student, seed=4)
    frames = _frames(tiny_config, seed=5)
    with torch.no_grad():
        want = student.attention_maps(frames).motion
    assert want is not None
    teacher = _teacher(tiny_config)
    adapters = student.save_adapters(tmp_path / "a")
    again = load_student(teacher, adapters).eval()
    assert again.student_config.detail_layer == "layer3" and again.cfg.detail_layer == "layer3"
    with torch.no_grad():
        got = again.attention_maps(frames).motion
    assert got is not None and torch.equal(got, want)
    plain = merged_student(teacher, adapters)  # no peft
    peft_merge = again.merged()
    assert plain.detail_head is not None and plain.cfg.detail_layer == "layer3"
    assert torch.equal(
        plain.state_dict()["detail_head.out.weight"],
        student.model.detail_head.state_dict()["modules_to_save.default.out.weight"],  # type: ignore[union-attr]
    )
    with torch.no_grad():
        a, b = plain.attention_maps(frames).motion, peft_merge.attention_maps(frames).motion
    assert a is not None and b is not None and torch.equal(a, b)
    torch.testing.assert_close(a, want, rtol=1e-4, atol=1e-5)
    ckpt, _ = load_checkpoint(student.save_merged(tmp_path / "m"))
    assert ckpt.cfg.detail_layer == "layer3" and ckpt.detail_head is not None
    with torch.no_grad():
        c = ckpt.attention_maps(frames).motion
    assert c is not None and torch.equal(c, b)


def test_unset_detail_layer_changes_no_dump(tiny_config) -> None:
    """None is left out of every dump, so configs, saved files and what is compared or hashed
    from them are as before the field; a set field travels."""
    for cfg in (StudentConfig(), VanpConfig(), VanpPreset()):
        assert "detail_layer" not in cfg.model_dump_json()
    assert StudentConfig(attention="motion", detail_layer="layer3").model_dump()["detail_layer"]
    model = tiny_config.model_copy(update={"attention": "motion", "detail_layer": "layer3"})
    again = VanpConfig.model_validate(model.model_dump(mode="json"))
    assert again == model and VanpModel(again).detail_head is not None


def test_invalid_detail_configs_are_clear_errors(tiny_config, tmp_path) -> None:
    with pytest.raises(ValueError, match="detail_layer 'layer3' needs attention 'motion'"):
        StudentConfig(attention="history", detail_layer="layer3")
    with pytest.raises(ValueError, match="needs attention 'motion'"):
        VanpConfig.model_validate({**tiny_config.model_dump(mode="json"), "detail_layer": "layer3"})
    with pytest.raises(ConfigError, match=r"student\.detail_layer"):
        load_config(DistillPreset, sets=["student.detail_layer=layer4"])
    with pytest.raises(ConfigError, match="needs attention 'motion'"):
        load_config(
            DistillPreset, sets=["student.attention=history", "student.detail_layer=layer3"]
        )
    # the teacher's map kind (vanp) with a student that names no attention: a ModelError
    with pytest.raises(ModelError, match=r"set student\.attention=motion"):
        VilamStudent(_teacher(tiny_config), StudentConfig(rank=2, detail_layer="layer3"))
    with pytest.raises(ModelError, match="needs attention 'motion'"):
        VanpModel(tiny_config.model_copy(update={"detail_layer": "layer3"}))
    with pytest.raises(ModelError, match="layer3 output"):  # the head needs its input
        m = VanpModel(tiny_config.model_copy(update={"attention": "motion"}))
        m.add_detail_head()
        feats = torch.rand(1, tiny_config.obs_len, m.feature_channels, 4, 4)
        m.maps_from_features(feats)


def test_compiled_runtimes_refuse_or_auto_falls_back_to_torch(tiny_config, caplog) -> None:
    student = _student(tiny_config, detail_layer="layer3")
    auto = tiny_config.inference.model_copy(update={"runtime": "auto"})
    with caplog.at_level(logging.INFO, logger="vilam_viz.models.streaming"):
        stream = StreamingAttention(student, inference=auto)
    assert stream.runtime == "torch"
    assert any("layer3 detail head" in r.getMessage() for r in caplog.records)
    for runtime in ("onnxruntime", "torch_compile"):
        explicit = tiny_config.inference.model_copy(update={"runtime": runtime})
        with pytest.raises(ModelError, match="layer3 detail head"):
            StreamingAttention(student, inference=explicit)


def test_detail_head_shapes() -> None:
    head = DetailHead(channels=6, hidden=4)
    assert torch.equal(head(torch.randn(2, 6, 7, 8), (16, 16)), torch.zeros(2, 16, 16))
