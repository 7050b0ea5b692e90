"""Streaming inference: one backbone pass per frame, 4 Hz history from any camera rate."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vilam_viz.errors import ModelError
from vilam_viz.models.attention import normalize_maps, upsample_map
from vilam_viz.models.modeling_vanp import VanpModel, native_map_size
from vilam_viz.models.modeling_vilam import VilamStudent
from vilam_viz.models.preprocess import prepare
from vilam_viz.models.streaming import StreamingAttention, select_history

CAMERA_HZ = 15.0


def _images(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(n)]


def _stamps(n: int, hz: float = CAMERA_HZ, t0: int = 10**9) -> list[int]:
    return [t0 + round(i * 1e9 / hz) for i in range(n)]


class _PassCounter:
    """Counts images through a ResNet's stem (a full backbone pass starts there)."""

    def __init__(self, model: VanpModel) -> None:
        self.images = 0
        model.visual_encoder.conv1.register_forward_hook(self._hook)

    def _hook(self, _m, inp, _out) -> None:
        self.images += inp[0].shape[0]


def test_select_history_samples_at_4hz() -> None:
    stamps = np.array(_stamps(40))
    idx = select_history(stamps, int(stamps[-1]), 6, 4.0)
    got = stamps[idx]
    want = stamps[-1] - np.arange(5, -1, -1) * 0.25e9
    assert np.all(np.abs(got - want) <= 0.5e9 / CAMERA_HZ)  # nearest camera frame to each target
    assert idx[-1] == len(stamps) - 1
    early = select_history(stamps[:3], int(stamps[2]), 6, 4.0)  # too little history: repeat oldest
    assert list(early) == [0, 0, 0, 0, 0, 2]


def test_stream_equals_batch_maps_and_costs_one_pass_per_frame(tiny_config) -> None:
    model = VanpModel(tiny_config).eval()
    stream = StreamingAttention(model)
    counter = _PassCounter(stream.models["model"])
    images, stamps = _images(30), _stamps(30)
    for i, (img, t) in enumerate(zip(images, stamps, strict=True)):
        res = stream.step(img, t, "rec-a")["model"]
        assert counter.images == i + 1  # one image through the backbone per new frame
        assert res.backbone_passes == 1
    assert res.map.dtype == np.float32 and res.map.shape == native_map_size(tiny_config)
    assert res.map.min() >= 0.0 and res.map.max() == pytest.approx(1.0)
    # the same history through the batch path
    used = [stamps.index(t) for t in res.history_stamps_ns]
    assert len(used) == tiny_config.obs_len and used[-1] == 29
    frames = torch.cat([prepare(images[i], tiny_config.image_size) for i in used])[None]
    with torch.no_grad():
        batch = model.attention_maps(frames)
    np.testing.assert_allclose(res.vanp_map, batch.vanp[0].numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(res.history_map, batch.history[0].numpy(), rtol=1e-5, atol=1e-6)


def test_no_cache_baseline_gives_the_same_maps(tiny_config) -> None:
    model = VanpModel(tiny_config).eval()
    with_cache, without = StreamingAttention(model), StreamingAttention(model, use_cache=False)
    counter = _PassCounter(without.models["model"])
    for img, t in zip(_images(12, seed=1), _stamps(12), strict=True):
        a = with_cache.step(img, t)["model"]
        b = without.step(img, t)["model"]
    assert counter.images == 12 * tiny_config.obs_len and b.backbone_passes == tiny_config.obs_len
    np.testing.assert_allclose(a.history_map, b.history_map, rtol=1e-5, atol=1e-6)
    assert a.history_stamps_ns == b.history_stamps_ns


def test_caches_are_per_recording_and_reset_on_seek(tiny_config) -> None:
    stream = StreamingAttention(VanpModel(tiny_config).eval())
    imgs, stamps = _images(10), _stamps(10)
    for img, t in zip(imgs, stamps, strict=True):
        stream.step(img, t, "a")
        other = stream.step(img, t + 5 * 10**9, "b")["model"]
    assert all(t >= stamps[0] + 5 * 10**9 for t in other.history_stamps_ns)
    back = stream.step(imgs[0], stamps[0], "a")["model"]  # seeking back starts a new history
    assert back.history_stamps_ns == (stamps[0],) * tiny_config.obs_len


def test_teacher_and_merged_student_share_the_unadapted_trunk(noisy_pair) -> None:
    models = noisy_pair()
    teacher, student = models["teacher"], models["student"]
    assert isinstance(student, VilamStudent)
    pair = StreamingAttention(models)
    assert pair.shared_units == 1 + 2 + 2 + 2  # stem..layer3 (2 blocks each); layer4 adapted
    alone_t, alone_s = StreamingAttention(teacher), StreamingAttention(student.merged())
    for img, t in zip(_images(8, seed=2), _stamps(8), strict=True):
        both = pair.step(img, t)
        rt, rs = alone_t.step(img, t)["model"], alone_s.step(img, t)["model"]
    np.testing.assert_allclose(both["teacher"].vanp_map, rt.vanp_map, atol=1e-6)
    np.testing.assert_allclose(both["student"].vanp_map, rs.vanp_map, atol=1e-6)
    assert np.abs(both["student"].vanp_map - both["teacher"].vanp_map).max() > 1e-3


def test_bfloat16_channels_last_inference_stays_close(tiny_config) -> None:
    model = VanpModel(tiny_config).eval()
    fast = StreamingAttention(
        model,
        inference=tiny_config.inference.model_copy(
            update={"precision": "bfloat16", "channels_last": True}
        ),
    )
    exact = StreamingAttention(model)
    for img, t in zip(_images(4, seed=3), _stamps(4), strict=True):
        a, b = fast.step(img, t)["model"], exact.step(img, t)["model"]
    assert a.map.dtype == np.float32
    assert np.abs(a.map - b.map).max() < 0.1


def test_map_helpers() -> None:
    maps = normalize_maps(torch.tensor([[[1.0, 3.0], [2.0, 5.0]], [[2.0, 2.0], [2.0, 2.0]]]))
    assert maps.dtype == torch.float32
    assert torch.equal(maps[0], torch.tensor([[0.0, 0.5], [0.25, 1.0]]))
    assert torch.equal(maps[1], torch.zeros(2, 2))  # a constant map carries no attention
    up = upsample_map(maps[0].numpy(), (48, 64))
    assert up.shape == (48, 64) and up.dtype == np.float32 and up.min() >= 0.0 and up.max() <= 1.0
    assert up[-1, -1] > 0.9 and up[0, 0] < 0.1


@pytest.mark.parametrize("hw", [(98, 126), (224, 224), (240, 320), (61, 83)])
def test_native_map_size_matches_the_network(tiny_config, hw) -> None:
    cfg = tiny_config.model_copy(update={"image_height": hw[0], "image_width": hw[1]})
    with torch.no_grad():
        feats = VanpModel(cfg).eval().frame_features(torch.rand(1, 3, *hw))
    assert tuple(feats.shape[-2:]) == native_map_size(cfg)


def test_without_history_ablation_sees_only_the_newest_frame(tiny_config) -> None:
    cfg = tiny_config.model_copy(update={"use_history": False})
    model = VanpModel(cfg).eval()
    with torch.no_grad():
        model.map_head.weight.normal_(0, 0.5)  # make the history map depend on the CLS
    stream = StreamingAttention(model)
    images, stamps = _images(10, seed=4), _stamps(10)
    for img, t in zip(images, stamps, strict=True):
        res = stream.step(img, t)["model"]
    newest = prepare(images[-1], cfg.image_size)
    with torch.no_grad():
        repeated = model.attention_maps(newest[None].expand(1, cfg.obs_len, -1, -1, -1))
        other_past = torch.cat([prepare(images[0], cfg.image_size)] * (cfg.obs_len - 1) + [newest])
        same = model.attention_maps(other_past[None])
    np.testing.assert_allclose(res.history_map, repeated.history[0].numpy(), rtol=1e-5, atol=1e-6)
    assert torch.equal(same.history, repeated.history)  # the past frames do not matter


def test_sharing_goes_down_to_single_blocks(tiny_config) -> None:
    from vilam_viz.models.configuration_vanp import StudentConfig

    teacher = VanpModel(tiny_config).eval()
    last_block = StudentConfig(rank=2, alpha=4.0, backbone_targets=["layer4.1.*"])
    student = VilamStudent(teacher, last_block).eval()
    with torch.no_grad():
        for n, p in student.trainable_parameters().items():
            if "lora_B" in n:
                p.normal_(0, 0.3)
    pair = StreamingAttention({"teacher": teacher, "student": student})
    assert pair.shared_units == 8  # everything up to layer4.1
    alone = StreamingAttention(student.merged())
    for img, t in zip(_images(3, seed=5), _stamps(3), strict=True):
        both, ref = pair.step(img, t), alone.step(img, t)["model"]
    np.testing.assert_allclose(both["student"].history_map, ref.history_map, atol=1e-6)


def test_auto_precision_follows_the_cpu_flags() -> None:
    from vilam_viz.models.streaming import cpu_has_native_bf16

    assert cpu_has_native_bf16("processor : 0\nflags : fpu sse avx2 avx512f amx_bf16 amx_tile\n")
    assert cpu_has_native_bf16("flags\t\t: fpu avx512_bf16\n")
    assert not cpu_has_native_bf16("flags : fpu sse avx2 avx512f\n")
    assert not cpu_has_native_bf16("")


def test_numpy_images_become_the_same_input_as_tensors() -> None:
    """`to_input`'s numpy path (no torch ops) gives torch's quotients bit for bit, in torch's
    memory layout (channels-last strides, which pick the convolutions' kernels), for one image
    and a batch, and refuses what is not RGB."""
    from vilam_viz.models.preprocess import to_input

    rng = np.random.default_rng(3)
    for shape in ((98, 126, 3), (4, 98, 126, 3)):
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        img[..., 0, 0, :] = (0, 255, 1)  # the ends of the range
        got, want = to_input(img), to_input(torch.from_numpy(img))
        assert got.dtype == torch.float32 and got.stride() == want.stride()
        assert got.is_contiguous(memory_format=torch.channels_last)
        assert got.shape == (1 if img.ndim == 3 else 4, 3, 98, 126)
        assert torch.equal(got, want)
        assert float(got.max()) == 1.0 and float(got.min()) == 0.0
    with pytest.raises(ModelError, match="RGB"):
        to_input(np.zeros((98, 126, 4), np.uint8))


def _weight_copies(stream: StreamingAttention, image: np.ndarray, stamp: int) -> int:
    """How many convolution weights one `step` copied (aten::clone of a 4-D weight shape)."""
    from torch.profiler import ProfilerActivity, profile

    shapes = {
        list(m.weight.shape).__repr__()
        for model in stream.models.values()
        for m in model.modules()
        if isinstance(m, torch.nn.Conv2d)
    }
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        stream.step(image, stamp, "rec")
    return sum(
        1
        for e in prof.events()
        if e.name == "aten::clone" and e.input_shapes and repr(e.input_shapes[0]) in shapes
    )


def test_conv_weights_laid_out_as_read_give_the_same_maps_without_copies(noisy_pair) -> None:
    """The torch pass stores each convolution weight channels-last, as the permuted camera
    image makes every convolution read it: no weight is copied on a call any more, and the maps
    (teacher and merged student; batch 1, a padded batch of recordings and a batch of one
    recording's frames) are bitwise those of the weights as they were."""
    models = noisy_pair()
    new = StreamingAttention(models)
    old = StreamingAttention(models)
    for model in old.models.values():  # the layout before: contiguous weights
        for m in model.modules():
            if isinstance(m, torch.nn.Conv2d):
                m.weight.data = m.weight.data.contiguous()
    images, stamps = _images(12, seed=5), _stamps(12)
    for img, t in zip(images[:-1], stamps[:-1], strict=True):
        a, b = new.step(img, t, "rec"), old.step(img, t, "rec")
        for name in a:
            for field in ("map", "vanp_map", "history_map"):
                assert np.array_equal(getattr(a[name], field), getattr(b[name], field))
    rows = [img[::-1].copy() for img in images[:3]]
    for a, b in zip(
        new.step_streams(rows, stamps[:3], ["x", "y", "z"], batch_size=4),
        old.step_streams(rows, stamps[:3], ["x", "y", "z"], batch_size=4),
        strict=True,
    ):
        assert all(np.array_equal(a[n].map, b[n].map) for n in a)
    later = [t + 10**9 for t in stamps[:4]]  # consecutive frames of one recording, batched
    for a, b in zip(
        new.step_many(images[:4], later, "rec"),
        old.step_many(images[:4], later, "rec"),
        strict=True,
    ):
        assert all(np.array_equal(a[n].history_map, b[n].history_map) for n in a)
    assert _weight_copies(old, images[-1], stamps[-1] + 10**10) > 0  # what the layout saves
    assert _weight_copies(new, images[-1], stamps[-1] + 10**10) == 0
