"""`StreamingAttention.step_many`: a batch of consecutive frames through the backbone and the heads
at once gives `step`'s maps, histories and cache, and a failure leaves the cache as it was."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch

from vilam_viz.errors import ModelError
from vilam_viz.models.configuration_vanp import StudentConfig, VanpConfig
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.modeling_vilam import VilamStudent
from vilam_viz.models.streaming import StreamingAttention, StreamResult

# the batched backbone and heads round differently from batch 1 (~1e-6 in the maps); the
# tolerance tests/models/test_motion.py and tests/replay/test_pipeline.py use for the same paths
ATOL = RTOL = 1e-5


def _perturbed(student: VilamStudent, seed: int) -> VilamStudent:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in student.trainable_parameters().values():
            p.add_(torch.randn(p.shape, generator=g) * 0.05)
    return student.eval()


def _models(cfg: VanpConfig) -> dict[str, VanpModel | VilamStudent]:
    """A teacher, a 2x motion student (the sample student's kind), its no-history ablation and a
    history student; every map depends on its history (the heads perturbed).

    The perturbation is small (features of the order of a trained model's): at 6x it drove some
    students' layer4 features to ~3e3 with maps whose min-max normalisation then magnified the
    batch's 1e-7 relative rounding to 1e-3 (measured, one seed in six)."""
    torch.manual_seed(0)  # the LoRA initialisation
    teacher = VanpModel(cfg.model_copy(update={"seed": 5})).eval()
    with torch.no_grad():
        teacher.map_head.weight.normal_(0, 0.5, generator=torch.Generator().manual_seed(9))

    def student(seed: int, **over: object) -> VilamStudent:
        sc = StudentConfig(rank=2, alpha=4.0, dropout=0.0, backbone_targets=["layer4.*"], **over)
        return _perturbed(VilamStudent(teacher, sc), seed)

    return {
        "teacher": teacher,
        "motion": student(1, attention="motion", motion_upscale=2),
        "motion_no_history": student(2, attention="motion", motion_upscale=2, use_history=False),
        "history": student(3, attention="history"),
    }


def _images(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(n)]


def _stamps(n: int, hz: float, t0: int = 10**9) -> list[int]:
    return [t0 + round(i * 1e9 / hz) for i in range(n)]


def _batches(n: int, size: int) -> list[slice]:
    return [slice(i, min(i + size, n)) for i in range(0, n, size)]


def _assert_same(seq: list[dict[str, StreamResult]], bat: list[dict[str, StreamResult]]) -> None:
    assert len(seq) == len(bat)
    for i, (a, b) in enumerate(zip(seq, bat, strict=True)):
        assert a.keys() == b.keys()
        for n in a:
            assert a[n].history_stamps_ns == b[n].history_stamps_ns, (i, n)
            assert b[n].backbone_passes == 1
            for name in ("map", "vanp_map", "history_map"):
                x, y = getattr(a[n], name), getattr(b[n], name)
                assert x.shape == y.shape and y.dtype == np.float32, (i, n, name)
                np.testing.assert_allclose(y, x, rtol=RTOL, atol=ATOL, err_msg=f"{i} {n} {name}")


def _assert_same_cache(a: StreamingAttention, b: StreamingAttention) -> None:
    """The two streams hold the same recordings (in the same order), frames and features."""
    assert list(a._caches) == list(b._caches)
    for rid, ca in a._caches.items():
        cb = b._caches[rid]
        assert ca.stamps == cb.stamps, rid
        for store_a, store_b in ((ca.embeddings, cb.embeddings), (ca.features, cb.features)):
            assert store_a.keys() == store_b.keys()
            for n in store_a:
                assert len(store_a[n]) == len(store_b[n]) == len(ca.stamps), (rid, n)
                if not store_a[n]:
                    continue
                # embeddings and features are not normalised (the perturbed students' reach
                # ~1e3): within ATOL of their largest value
                x, y = torch.stack(store_a[n]), torch.stack(store_b[n])
                torch.testing.assert_close(y, x, rtol=0, atol=ATOL * float(x.abs().max()))


@pytest.mark.parametrize(
    ("hz", "size", "back_at"),
    [
        (15.0, 8, None),  # 40 frames = 2.7 s: batches span the 1.5 s window (pruning inside one)
        (15.0, 8, 21),  # a stamp going back in time inside the third batch: its cache resets
        (60.0, 8, None),  # a batch (0.13 s) closer than one history period (0.25 s)
        (15.0, 5, 9),  # batches that do not divide the recording, a reset at a batch's end
    ],
)
def test_step_many_equals_step_in_cache_and_maps(
    tiny_config: VanpConfig, hz: float, size: int, back_at: int | None
) -> None:
    models = _models(tiny_config)
    one, many = StreamingAttention(models), StreamingAttention(models)
    assert one.shared_units > 0  # the teacher's trunk runs once for every model
    images, stamps = _images(40), _stamps(40, hz)
    if back_at is not None:
        stamps = stamps[:back_at] + [t - stamps[back_at] + stamps[3] for t in stamps[back_at:]]
    seq = [one.step(r, t, "rec") for r, t in zip(images, stamps, strict=True)]
    bat = [
        out
        for s in _batches(len(images), size)
        for out in many.step_many(images[s], stamps[s], "rec")
    ]
    _assert_same(seq, bat)
    _assert_same_cache(one, many)
    window = tiny_config.obs_len / tiny_config.history_rate_hz * 1e9
    assert stamps[-1] - one._caches["rec"].stamps[0] <= window + 1e9 / hz  # pruned
    hist = seq[-1]["motion"].history_stamps_ns
    if hz == 60.0:  # frames closer than the history rate: each target's nearest frame
        # 0.65 s of frames: the targets before the oldest frame repeat it, the others 0.25 s apart
        gaps = np.diff(sorted(set(hist)))[1:]
        assert len(gaps) >= 2 and np.all(np.abs(gaps - 0.25e9) <= 0.5e9 / hz)
        assert hist[-1] == stamps[-1]
    if back_at is not None:
        first = seq[back_at]["teacher"].history_stamps_ns
        assert first == (stamps[back_at],) * tiny_config.obs_len  # a new history
    # the ablation's maps do not depend on the history: the last frame alone gives them; the
    # motion student's do (so a wrong history would show above)
    alone = StreamingAttention(models).step(images[-1], stamps[-1], "x")
    ablation = alone["motion_no_history"].map
    np.testing.assert_allclose(bat[-1]["motion_no_history"].map, ablation, rtol=RTOL, atol=ATOL)
    assert np.abs(bat[-1]["motion"].map - alone["motion"].map).max() > 1e-3


def test_a_batch_of_one_is_step_bit_for_bit(tiny_config: VanpConfig) -> None:
    """`pipeline.batch_frames: 1`: step_many of one frame is `step` itself."""
    models = _models(tiny_config)
    one, many = StreamingAttention(models), StreamingAttention(models)
    images, stamps = _images(12, seed=3), _stamps(12, 15.0)
    for r, t in zip(images, stamps, strict=True):
        a, (b,) = one.step(r, t, "rec"), many.step_many([r], [t], "rec")
        for n in a:
            for name in ("map", "vanp_map", "history_map"):
                assert np.array_equal(getattr(a[n], name), getattr(b[n], name)), (n, name)


class _FailingOnce:
    """A model's `motion_map` that raises on its first call after `arm()` (a fault injected into
    the heads after every frame of a batch has picked its history)."""

    def __init__(self, model: VanpModel) -> None:
        self.model, self.real, self.armed = model, model.motion_map, False
        model.motion_map = self  # type: ignore[method-assign]

    def arm(self) -> None:
        self.armed = True

    def __call__(self, *args: torch.Tensor | None) -> torch.Tensor:
        if self.armed:
            self.armed = False
            raise RuntimeError("injected failure in the heads")
        return self.real(*args)


@pytest.mark.parametrize("batched", [True, False])
def test_a_failure_in_the_heads_leaves_the_cache_as_it_was(
    tiny_config: VanpConfig, batched: bool
) -> None:
    """A failed call (here in the last head, the time going back in its batch) adds none of its
    frames and undoes its reset; the stream then goes on as one that never saw that call."""
    models = _models(tiny_config)
    stream, clean = StreamingAttention(models), StreamingAttention(models)
    fault = _FailingOnce(stream.models["motion"])
    images, stamps = _images(24, seed=5), _stamps(24, 15.0)
    failed = [t - stamps[8] + stamps[1] for t in stamps[8:16]]  # back in time
    stream.step_many(images[:8], stamps[:8], "rec")
    clean.step_many(images[:8], stamps[:8], "rec")
    stream.step_many(images[:2], stamps[:2], "other")
    clean.step_many(images[:2], stamps[:2], "other")
    before = {rid: list(c.stamps) for rid, c in stream._caches.items()}
    fault.arm()
    with pytest.raises(RuntimeError, match="injected"):
        if batched:
            stream.step_many(images[8:16], failed, "rec")
        else:
            stream.step(images[8], failed[0], "rec")
    assert {rid: list(c.stamps) for rid, c in stream._caches.items()} == before
    _assert_same_cache(clean, stream)
    got = stream.step_many(images[16:], stamps[16:], "rec")
    want = clean.step_many(images[16:], stamps[16:], "rec")
    for a, b in zip(want, got, strict=True):
        for n in a:
            assert a[n].history_stamps_ns == b[n].history_stamps_ns
            assert np.array_equal(a[n].map, b[n].map), n
    _assert_same_cache(clean, stream)


@pytest.mark.parametrize("batched", [True, False])
def test_only_the_wanted_maps_and_their_heads_run(tiny_config: VanpConfig, batched: bool) -> None:
    """`only_maps`: the teacher's VANP map alone skips its history Transformer; the maps computed
    are bitwise those of a stream computing every map, the others None."""
    models = _models(tiny_config)
    full, lean = StreamingAttention(models), StreamingAttention(models)
    wanted = {"teacher": {"vanp_map"}, "motion": {"map"}, "history": {"history_map", "map"}}
    lean.only_maps(wanted)
    runs = {n: 0 for n in models}

    def counter(n: str) -> Callable[..., None]:
        def hook(*_: object) -> None:
            runs[n] += 1

        return hook

    for n, m in lean.models.items():
        m.transformer_encoder.register_forward_hook(counter(n))
    images, stamps = _images(16, seed=7), _stamps(16, 15.0)
    if batched:
        a = full.step_many(images[:8], stamps[:8]) + full.step_many(images[8:], stamps[8:])
        b = lean.step_many(images[:8], stamps[:8]) + lean.step_many(images[8:], stamps[8:])
    else:
        a = [full.step(r, t) for r, t in zip(images, stamps, strict=True)]
        b = [lean.step(r, t) for r, t in zip(images, stamps, strict=True)]
    calls = 2 if batched else 16
    assert runs == {"teacher": 0, "motion": calls, "motion_no_history": calls, "history": calls}
    for x, y in zip(a, b, strict=True):
        for n in models:
            kept = wanted.get(n, {"map", "vanp_map", "history_map"})
            for name in ("map", "vanp_map", "history_map"):
                got = getattr(y[n], name)
                if name in kept:
                    assert got is not None and np.array_equal(got, getattr(x[n], name)), (n, name)
            assert y[n].history_stamps_ns == x[n].history_stamps_ns
    last = b[-1]
    assert last["motion"].vanp_map is None and last["motion"].history_map is None
    assert last["teacher"].history_map is None
    assert np.array_equal(last["teacher"].get("map"), a[-1]["teacher"].get("vanp_map"))
    with pytest.raises(ModelError, match="did not compute 'history_map'"):
        last["teacher"].get("history_map")
    with pytest.raises(ModelError, match="no model 'nope'"):
        lean.only_maps({"nope": {"map"}})
    with pytest.raises(ModelError, match="unknown maps"):
        lean.only_maps({"teacher": {"motion_map"}})
