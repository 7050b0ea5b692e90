"""The student's spatial history path (`attention: motion`): starts as the history map, can depend
on motion, streams like the batch path, saves and merges."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from vilam_viz.errors import ModelError
from vilam_viz.models.attention import normalize_maps
from vilam_viz.models.checkpoint import load_checkpoint
from vilam_viz.models.configuration_vanp import StudentConfig
from vilam_viz.models.modeling_vanp import MotionHead, VanpModel, map_size, native_map_size
from vilam_viz.models.modeling_vilam import VilamStudent, load_student
from vilam_viz.models.preprocess import prepare
from vilam_viz.models.streaming import StreamingAttention


def _teacher(cfg) -> VanpModel:
    return VanpModel(cfg.model_copy(update={"seed": 5})).eval()


def _student(cfg, **over: object) -> VilamStudent:
    sc = StudentConfig(
        rank=2, alpha=4.0, dropout=0.0, backbone_targets=["layer4.*"], attention="motion", **over
    )
    return VilamStudent(_teacher(cfg), sc).eval()


def _frames(cfg, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(2, cfg.obs_len, 3, *cfg.image_size, generator=g)


def _perturb(student: VilamStudent, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in student.trainable_parameters().values():
            p.add_(torch.randn(p.shape, generator=g) * 0.3)


def test_motion_map_starts_as_the_history_map_and_its_head_trains(tiny_config) -> None:
    student = _student(tiny_config)
    with torch.no_grad():
        maps = student.attention_maps(_frames(tiny_config))
    assert maps.motion is not None
    assert torch.equal(maps.motion, maps.history)  # zero-initialised read-out
    assert torch.equal(student(_frames(tiny_config)), maps.motion)  # the student's default map
    trainable = student.trainable_parameters()
    assert any("motion_head" in n for n in trainable)
    assert all(
        ".lora_" in n or "map_head.modules_to_save" in n or "motion_head.modules_to_save" in n
        for n in trainable
    )


def test_trained_motion_map_depends_on_the_history(tiny_config) -> None:
    student = _student(tiny_config)
    _perturb(student, seed=1)
    frames = _frames(tiny_config, seed=2)
    repeated = frames[:, -1:].expand_as(frames)  # the current frame n times
    with torch.no_grad():
        real, still = student.attention_maps(frames), student.attention_maps(repeated)
    assert real.motion is not None and still.motion is not None
    assert (real.motion - still.motion).abs().max() > 1e-3
    # the no-history ablation of the same student sees only the newest frame
    ablation = _student(tiny_config, use_history=False)
    ablation.load_state_dict(student.state_dict())
    with torch.no_grad():
        a_real, a_still = ablation.attention_maps(frames), ablation.attention_maps(repeated)
    assert a_real.motion is not None and a_still.motion is not None
    assert torch.equal(a_real.motion, a_still.motion)


def test_stream_equals_batch_for_a_motion_student(tiny_config) -> None:
    student = _student(tiny_config)
    _perturb(student, seed=3)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(20)]
    stamps = [10**9 + round(i * 1e9 / 15) for i in range(20)]
    cached = StreamingAttention(student)
    plain = StreamingAttention(student, use_cache=False)
    for img, t in zip(images, stamps, strict=True):
        a = cached.step(img, t, "r")["model"]
        b = plain.step(img, t, "r")["model"]
    np.testing.assert_allclose(a.map, b.map, rtol=1e-5, atol=1e-6)
    used = [stamps.index(t) for t in a.history_stamps_ns]
    frames = torch.cat([prepare(images[i], tiny_config.image_size) for i in used])[None]
    with torch.no_grad():
        want = student.attention_maps(frames)
    assert want.motion is not None
    np.testing.assert_allclose(a.map, want.motion[0].numpy(), rtol=1e-4, atol=1e-5)
    assert not np.allclose(a.map, a.history_map)  # the stream serves the motion map


def test_motion_student_saves_and_merges(tmp_path, tiny_config) -> None:
    student = _student(tiny_config)
    _perturb(student, seed=4)
    frames = _frames(tiny_config, seed=5)
    with torch.no_grad():
        want = student.attention_maps(frames).motion
    teacher = _teacher(tiny_config)
    again = load_student(teacher, student.save_adapters(tmp_path / "a")).eval()
    with torch.no_grad():
        got = again.attention_maps(frames).motion
    assert want is not None and got is not None and torch.equal(got, want)
    plain, _ = load_checkpoint(student.save_merged(tmp_path / "m"))
    with torch.no_grad():
        merged = plain.attention_maps(frames).motion
    assert merged is not None
    torch.testing.assert_close(merged, want, rtol=1e-4, atol=1e-5)


def test_finer_motion_map_starts_as_the_upsampled_history_map(tiny_config) -> None:
    student = _student(tiny_config, motion_upscale=2)
    h, w = native_map_size(tiny_config)
    assert map_size(student.cfg) == (2 * h, 2 * w) and map_size(student.cfg, "vanp") == (h, w)
    with torch.no_grad():
        maps = student.attention_maps(_frames(tiny_config))
    assert maps.motion is not None and maps.motion.shape[1:] == (2 * h, 2 * w)
    assert maps.history.shape[1:] == (h, w)
    # zero read-out: the history map's raw channel mean upsampled by half-pixel bilinear, then
    # min-max normalised; min-max commutes with an affine map, so upsampling the normalised
    # history map gives the same (bilinear weights sum to 1)
    up = F.interpolate(maps.history[:, None], scale_factor=2, mode="bilinear", align_corners=False)
    torch.testing.assert_close(maps.motion, normalize_maps(up[:, 0]), rtol=1e-5, atol=1e-6)


def test_finer_motion_head_lays_each_location_out_as_a_block(tiny_config) -> None:
    head = MotionHead(channels=4, obs_len=2, locations=6, dim=8, upscale=3)
    last = head.out[2]
    assert isinstance(last, torch.nn.Linear)
    with torch.no_grad():  # output k of every location = k (row-major within its 3×3 block)
        last.weight.zero_()
        last.bias.copy_(torch.arange(9, dtype=torch.float32))
    r = head(torch.randn(1, 2, 4, 2, 3))  # (B, n, C, h=2, w=3)
    assert r.shape == (1, 6, 9)
    block = torch.arange(9, dtype=torch.float32).view(3, 3)
    for i in range(2):
        for j in range(3):
            torch.testing.assert_close(r[0, 3 * i : 3 * i + 3, 3 * j : 3 * j + 3], block)


def test_finer_motion_student_streams_saves_and_merges(tmp_path, tiny_config) -> None:
    student = _student(tiny_config, motion_upscale=2)
    _perturb(student, seed=6)
    frames = _frames(tiny_config, seed=7)
    with torch.no_grad():
        want = student.attention_maps(frames).motion
    assert want is not None
    again = load_student(_teacher(tiny_config), student.save_adapters(tmp_path / "a")).eval()
    with torch.no_grad():
        got = again.attention_maps(frames).motion
    assert got is not None and torch.equal(got, want)
    plain, _ = load_checkpoint(student.save_merged(tmp_path / "m"))
    assert plain.cfg.motion_upscale == 2
    with torch.no_grad():
        merged = plain.attention_maps(frames).motion
    assert merged is not None
    torch.testing.assert_close(merged, want, rtol=1e-4, atol=1e-5)
    rng = np.random.default_rng(1)
    images = [rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(12)]
    stamps = [10**9 + round(i * 1e9 / 15) for i in range(12)]
    stream = StreamingAttention(student)
    batched = StreamingAttention(student).step_many(images, stamps, "r")
    for img, t, b in zip(images, stamps, batched, strict=True):
        a = stream.step(img, t, "r")["model"]
        np.testing.assert_allclose(a.map, b["model"].map, rtol=1e-5, atol=1e-5)
    assert a.map.shape == want.shape[1:] and a.vanp_map.shape == native_map_size(tiny_config)


def test_a_student_cannot_change_the_grid_of_a_teachers_motion_head(tiny_config) -> None:
    """A merged motion model on layer4's grid as the teacher of a 2x student: a clear error, not
    a config that says 2x over a head that reads out 1x."""
    merged = VanpModel(tiny_config.model_copy(update={"attention": "motion", "seed": 5})).eval()
    assert merged.motion_head is not None and merged.motion_head.upscale == 1
    with pytest.raises(ModelError, match="motion_upscale=2"):
        VilamStudent(merged, StudentConfig(attention="motion", motion_upscale=2))
