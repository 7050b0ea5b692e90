"""ViLAM distillation on generated recordings with oracle annotations: data join, the cached
training path, a short run that learns, frozen base weights, resume, the ablation, the CLI."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.cli import inproc
from vilam_viz.config import dump_config, read_yaml
from vilam_viz.errors import ModelError, TrainError
from vilam_viz.models.checkpoint import load_checkpoint, save_checkpoint
from vilam_viz.models.configuration_vanp import StudentConfig, VanpConfig, VanpPreset
from vilam_viz.models.modeling_vanp import VanpModel, map_size, native_map_size
from vilam_viz.models.modeling_vilam import VilamStudent, load_student, student_model_config
from vilam_viz.models.preprocess import resize_rgb
from vilam_viz.models.streaming import StreamingAttention
from vilam_viz.train.distill import (
    distill,
    first_adapted_stage,
    maps_from_stage,
    prepare,
    stage_inputs,
)
from vilam_viz.train.distill_config import DistillConfig, DistillPreset
from vilam_viz.train.distill_data import (
    DistillSamples,
    history_indices,
    load_distill_recording,
    split_by_recording,
)
from vilam_viz.vlm.cache import AnnotationStore
from vilam_viz.vlm.config import VlmConfig
from vilam_viz.vlm.maps import vlm_map_at

# one xdist worker runs the whole module, so its module fixtures (three simulated and annotated
# recordings, the CLI's trainings) are built once, not once on each worker
pytestmark = pytest.mark.xdist_group("train-distill")

SMALL_CAMERA = [
    "camera.width=160",
    "camera.height=120",
    "camera.fx=154",
    "camera.fy=154",
    "camera.cx=80",
    "camera.cy=60",
    "lidar.beams=31",
]
RECORDINGS = [(4, 0), (4, 1), (4, 2)]  # scenario 4 (a crowd): people in every frame
DURATION_S = 6.0
EVERY_S = 0.15  # about 2 of 3 camera frames (10 Hz): more samples for no extra simulation


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Tiny models, shared 2-core machine: one thread is faster and makes runs bit-reproducible."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def tiny_config(**over: object) -> VanpConfig:
    base: dict[str, object] = {
        "backbone": {"depth": 18, "width": 8, "zero_init_residual": False},
        "feature_size": 32,
        "history": {"nhead": 2, "dim_feedforward": 64, "num_layers": 2, "dropout": 0.1},
        "action": {"d_model": 16, "nhead": 2, "dim_feedforward": 32, "num_layers": 1},
        "projector": {"hidden_dim": 32, "out_dim": 32},
        "inference": {"precision": "float32", "channels_last": False},
        "seed": 3,
    }
    base.update(over)
    return VanpConfig.model_validate(base)


STUDENT = StudentConfig(rank=4, alpha=8.0, dropout=0.0, attention="history", use_history=True)


def preset(**distill_over: object) -> DistillPreset:
    d = {
        "lambda_vlm": 0.5,
        "epochs": 6,
        "batch_size": 16,
        "lr": 5e-3,
        "warmup_steps": 2,
        "val_recordings": [],
        "val_fraction": 0.34,
        "seed": 0,
    }
    d.update(distill_over)
    return DistillPreset(student=STUDENT, distill=DistillConfig.model_validate(d))


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Three short generated crowd recordings (small camera), their oracle annotations and the
    VLM config beside them (as `vilam-viz annotate` writes it), and a tiny random teacher."""
    from vilam_viz.sim import generate_recording
    from vilam_viz.vlm.annotate import annotate_recordings

    root = tmp_path_factory.mktemp("distill")
    paths = [
        generate_recording(
            s, seed, root / f"s{s}_{seed}.bag", duration_s=DURATION_S, sets=SMALL_CAMERA
        )
        for s, seed in RECORDINGS
    ]
    cfg = VlmConfig(every_s=EVERY_S)  # backend oracle
    ann = root / "annotations.jsonl"
    annotate_recordings(paths, cfg, ann)
    dump_config(cfg, root / "annotations.config.yaml")
    teacher = VanpModel(tiny_config()).eval()
    ckpt = save_checkpoint(teacher, root / "teacher", preset=VanpPreset(model=teacher.cfg))
    return {"root": root, "paths": paths, "ann": ann, "vlm": cfg, "teacher": ckpt}


def load_samples(data: dict[str, object], teacher: VanpModel) -> DistillSamples:
    store = AnnotationStore.load(data["ann"])  # type: ignore[arg-type]
    cfg = teacher.cfg
    recs = [
        load_distill_recording(
            p,
            store,
            image_size=cfg.image_size,
            map_size=native_map_size(cfg),
            obs_len=cfg.obs_len,
            history_rate_hz=cfg.history_rate_hz,
            vlm=data["vlm"],  # type: ignore[arg-type]
        )
        for p in data["paths"]  # type: ignore[attr-defined]
    ]
    return DistillSamples.join(recs)


@pytest.fixture(scope="module")
def teacher(data: dict[str, object]) -> VanpModel:
    return load_checkpoint(data["teacher"])[0]  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def samples(data: dict[str, object], teacher: VanpModel) -> DistillSamples:
    return load_samples(data, teacher)


def perturbed_student(teacher: VanpModel, config: StudentConfig, seed: int = 0) -> VilamStudent:
    """A student whose adapters and map head are random (not the zero init), in eval mode."""
    student = VilamStudent(teacher, config)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in student.trainable_parameters().items():
            p.add_(torch.randn(p.shape, generator=g) * (0.3 if "map_head" in name else 0.05))
    return student.eval()


# --- data ---------------------------------------------------------------------------------


def test_samples_join_annotations_by_recording_and_stamp(
    data: dict[str, object], samples: DistillSamples, teacher: VanpModel
) -> None:
    store = AnnotationStore.load(data["ann"])  # type: ignore[arg-type]
    c = samples.counts
    n_ann = sum(len(store.annotations(r)) for r in samples.recording_ids)
    print(f"{c['samples']} samples, {c['skipped_no_annotation']} of {c['frames']} frames skipped")
    assert c["samples"] == len(samples) == n_ann > 0
    assert c["skipped_no_annotation"] == c["frames"] - c["samples"] > 0  # 10 Hz camera, 0.15 s grid
    assert c["unmatched_annotations"] == 0
    assert samples.annotation_sources == [("oracle", "oracle-gt-v1")]
    # every sample's newest history frame is its annotated frame; its A_vlm is vlm_map_at's
    from vilam_viz.recording import open_recording

    k = int(np.flatnonzero(samples.recording == 1)[5])
    with open_recording(data["paths"][1]) as rec:  # type: ignore[index]
        frame = next(f for f in rec.frames() if f.stamp_ns == samples.stamps_ns[k])
    ann = store.lookup(frame.recording_id, frame.stamp_ns)
    assert ann is not None and ann.age_ns == 0
    cfg: VlmConfig = data["vlm"]  # type: ignore[assignment]
    want = vlm_map_at(frame.camera, ann.annotation.scores, cfg.frontiers, cfg.map, (4, 4))
    assert np.array_equal(samples.a_vlm[k].numpy(), want)
    newest = samples.images[samples.history[k, -1]].numpy()
    assert np.array_equal(newest, resize_rgb(frame.image.rgb(), teacher.cfg.image_size))
    assert float(samples.a_vlm.amax()) > 0.5  # the crowd fills frontiers


def test_histories_are_the_ones_streaming_feeds_the_model(teacher: VanpModel) -> None:
    """Irregular camera stamps (a 15 Hz stream with jitter and a gap): the training history of
    each frame equals the frames StreamingAttention uses at inference."""
    rng = np.random.default_rng(0)
    dt = rng.uniform(0.05, 0.09, 60)
    dt[30] = 0.9  # a dropped-frame gap
    stamps = (np.cumsum(dt) * 1e9).astype(np.int64)
    stream = StreamingAttention(teacher)
    img = np.zeros((30, 40, 3), dtype=np.uint8)
    for i, s in enumerate(stamps):
        got = stream.step(img, int(s), "rec")["model"].history_stamps_ns
        idx = history_indices(stamps, i, teacher.cfg.obs_len, teacher.cfg.history_rate_hz)
        assert tuple(stamps[idx].tolist()) == got


def test_split_holds_out_whole_recordings() -> None:
    ids = ["a", "b", "c", "d"]
    train, val = split_by_recording(ids, ["x/a.bag", "x/b.bag", "x/c.bag", "x/d.bag"], 0.25, [], 0)
    assert len(val) == 1 and sorted(train + val) == [0, 1, 2, 3]
    assert split_by_recording(ids, ids, 0.25, [], 0) == (train, val)  # seeded, order-free
    assert split_by_recording(ids, ["x/a.bag", "x/b.bag", "x/c.bag", "x/d.bag"], 0, ["c.bag"], 0)[
        1
    ] == [2]


# --- the cached training path -------------------------------------------------------------


@pytest.mark.parametrize("use_history", [True, False])
def test_cached_stages_give_the_models_own_maps(teacher: VanpModel, use_history: bool) -> None:
    """Entering after the frozen stages (cached once) gives exactly the student's attention_maps
    on the image histories, with and without history."""
    student = perturbed_student(teacher, STUDENT.model_copy(update={"use_history": use_history}))
    n, (h, w) = teacher.cfg.obs_len, teacher.cfg.image_size
    images = torch.randint(0, 256, (3 * n, h, w, 3), dtype=torch.uint8)  # (F, H, W, 3)
    frames_u8 = images.view(3, n, h, w, 3).movedim(-1, -3).float() / 255  # (B, n, 3, H, W)
    with torch.no_grad():
        want = student.attention_maps(frames_u8)
    hist = torch.arange(3 * teacher.cfg.obs_len).view(3, -1)
    start = first_adapted_stage(student)
    assert start == 4  # layer4.* adapters: stem..layer3 are cached
    for s in (0, start):
        inputs = stage_inputs(student.model, images, s)
        x = inputs[hist if use_history else hist[:, -1:]]
        with torch.no_grad():
            got = maps_from_stage(student.model, x, s)
        assert torch.allclose(got.history, want.history, atol=1e-5)
        assert torch.allclose(got.vanp, want.vanp, atol=1e-5)
    with torch.no_grad():
        teacher_maps = teacher.attention_maps(frames_u8)
    assert not torch.allclose(want.history, teacher_maps.history, atol=1e-3)


@pytest.mark.parametrize("targets", [["layer4.*"], []], ids=["layer4", "no-backbone-adapter"])
def test_cached_stages_give_a_detail_students_own_maps(
    teacher: VanpModel, targets: list[str]
) -> None:
    """A motion student with a layer3 detail head: with `cache_frozen` the cached tensor is
    layer3's output (also when no backbone stage is adapted: the cache stops there), and the
    head reads it for the newest frame; the maps are the student's attention_maps."""
    cfg = StudentConfig(
        rank=4,
        alpha=8.0,
        dropout=0.0,
        attention="motion",
        motion_upscale=2,
        detail_layer="layer3",
        backbone_targets=targets,
    )
    student = perturbed_student(teacher, cfg, seed=2)
    assert student.model.detail_head is not None
    n, (h, w) = teacher.cfg.obs_len, teacher.cfg.image_size
    images = torch.randint(0, 256, (3 * n, h, w, 3), dtype=torch.uint8)
    frames_u8 = images.view(3, n, h, w, 3).movedim(-1, -3).float() / 255
    with torch.no_grad():
        want = student.attention_maps(frames_u8)
    assert want.motion is not None
    hist = torch.arange(3 * n).view(3, -1)
    samples = DistillSamples(
        ["r"], images, hist, torch.zeros(3, *map_size(student.cfg)), np.zeros(3, int), np.zeros(3)
    )
    prep = prepare(teacher, student, samples)
    assert prep.start == 4  # stage-4 inputs = layer3's output
    with torch.no_grad():
        layer3 = student.model.visual_encoder.forward_stages(
            student.model.normalize(frames_u8.flatten(0, 1))
        )["layer3"]
        torch.testing.assert_close(prep.inputs, layer3, rtol=0, atol=1e-6)
    for s in (0, 4):
        x = stage_inputs(student.model, images, s)[hist]
        with torch.no_grad():
            got = maps_from_stage(student.model, x, s)
        assert got.motion is not None
        assert torch.allclose(got.motion, want.motion, atol=1e-5)
        assert torch.allclose(got.history, want.history, atol=1e-5)
    # the head's read-out matters: without it the same student's map is another
    head = student.model.detail_head
    student.model.detail_head = None
    with torch.no_grad():
        headless = maps_from_stage(student.model, prep.inputs[hist], 4).motion
    student.model.detail_head = head
    assert headless is not None and not torch.allclose(headless, want.motion, atol=1e-3)
    with pytest.raises(ModelError, match="layer3"):  # layer4 inputs come after layer3
        maps_from_stage(student.model, torch.zeros(3, n, 64, 4, 4), 5)


def test_no_history_student_sees_only_the_current_frame(teacher: VanpModel, tmp_path: Path) -> None:
    """The ablation, merged and streamed: different pasts, same current frame -> the same map;
    the history student's map depends on the past."""
    rng = np.random.default_rng(1)
    past_a = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(8)]
    past_b = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(8)]
    now = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    maps = {}
    for hist in (True, False):
        student = perturbed_student(teacher, STUDENT.model_copy(update={"use_history": hist}))
        merged_dir = student.save_merged(tmp_path / f"merged-{hist}")
        merged = load_checkpoint(merged_dir)[0]
        assert merged.cfg.use_history is hist and merged.cfg.attention == "history"
        stream = StreamingAttention(merged)
        out = []
        for rid, past in (("a", past_a), ("b", past_b)):
            for i, img in enumerate(past):
                stream.step(img, i * 250_000_000, rid)
            out.append(stream.step(now, 8 * 250_000_000, rid)["model"].map)
        maps[hist] = out
    assert np.array_equal(maps[False][0], maps[False][1])
    assert not np.allclose(maps[True][0], maps[True][1], atol=1e-4)


# --- training -----------------------------------------------------------------------------


def _base_state(student: VilamStudent) -> dict[str, torch.Tensor]:
    """The student's frozen base tensors (parameters and BatchNorm buffers) under the teacher's
    names: peft's wrappers renamed back, adapters and the trainable head copy left out."""
    out = {}
    for k, v in student.peft.state_dict().items():
        if "lora_" in k or "modules_to_save" in k:
            continue
        name = k.removeprefix("base_model.model.").replace(".base_layer", "")
        out[name.replace(".original_module", "")] = v
    return out


def test_short_run_moves_toward_the_vlm_and_keeps_the_base_frozen(
    teacher: VanpModel, samples: DistillSamples, tmp_path: Path
) -> None:
    before = {k: v.clone() for k, v in teacher.state_dict().items()}
    result = distill(preset(), teacher, samples, tmp_path / "run", progress=False)
    first, best = result.history[0], result.history[result.best_epoch]
    print(
        f"held-out cosine to A_vlm: teacher {first['cos_pretrained_vlm']:.3f}, student "
        f"{best['cos_vilam_vlm']:.3f} (epoch {result.best_epoch}); student to teacher "
        f"{best['cos_vilam_pretrained']:.3f}"
    )
    assert first["cos_vilam_vlm"] == pytest.approx(first["cos_pretrained_vlm"], abs=1e-6)
    assert first["cos_vilam_pretrained"] == pytest.approx(1.0, abs=1e-6)
    assert result.best_epoch > 0
    assert best["cos_vilam_vlm"] > first["cos_pretrained_vlm"] + 0.02
    assert best["cos_vilam_pretrained"] > 0.8  # still close to the teacher
    assert best["train_loss"] < result.history[1]["train_loss"]
    assert 0.0 < best["cos_history_vs_current"] <= 1.0 + 1e-9  # what the history changes
    # base weights bit-identical: the teacher, and the student's frozen base
    after = teacher.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    student = load_student(teacher, result.best_dir)
    base = _base_state(student)
    assert set(base) == set(before)
    assert all(torch.equal(base[k], before[k]) for k in before)
    assert any(
        p.abs().max() > 0 for n, p in student.trainable_parameters().items() if "lora_B" in n
    )
    rows = json.loads((tmp_path / "run" / "metrics.json").read_text())["epochs"]
    assert [r["epoch"] for r in rows] == list(range(7))
    assert (tmp_path / "run" / "checkpoints" / "epoch-0006" / "optimizer.pt").is_file()
    assert not (tmp_path / "run" / "checkpoints" / "epoch-0004").exists()  # keep 2


def test_a_finer_motion_student_distils_at_its_own_grid(
    data: dict[str, object], teacher: VanpModel, tmp_path: Path
) -> None:
    """motion_upscale 2: A_vlm is made at the student's 2× grid, the teacher's A_pretrained is
    upsampled to it, the student starts at that (cos ≥ 0.999) and moves toward A_vlm."""
    student_cfg = StudentConfig(
        rank=4, alpha=8.0, dropout=0.0, attention="motion", motion_upscale=2
    )
    h, w = native_map_size(teacher.cfg)
    fine = map_size(student_model_config(teacher.cfg, student_cfg))
    assert fine == (2 * h, 2 * w)
    samples = _samples_at(data, teacher, fine, data["paths"])  # type: ignore[arg-type]
    assert tuple(samples.a_vlm.shape[1:]) == fine
    p = preset(epochs=3).model_copy(update={"student": student_cfg})
    result = distill(p, teacher, samples, tmp_path / "run", progress=False)
    first, best = result.history[0], result.history[result.best_epoch]
    # A_pretrained is the teacher's (min-max normalised) map upsampled; the new student's map is
    # the raw map upsampled, then normalised: the same up to that last rescaling
    assert first["cos_vilam_pretrained"] >= 0.999
    assert best["cos_vilam_vlm"] > first["cos_vilam_vlm"]
    student = load_student(teacher, result.best_dir)
    assert student.cfg.motion_upscale == 2 and student.cfg.attention == "motion"
    coarse = dataclasses.replace(samples, a_vlm=torch.zeros(len(samples), h, w))
    with pytest.raises(TrainError, match="A_vlm maps are"):  # layer4's grid no longer fits
        prepare(teacher, student, coarse)


def test_a_detail_student_trains_its_head_and_saves_it(
    data: dict[str, object], teacher: VanpModel, tmp_path: Path
) -> None:
    """`student.detail_layer: layer3` on a 2× motion student: epoch 0 is the head-less map
    (zero read-out), training moves the head, and the best adapters reload with it."""
    student_cfg = StudentConfig(
        rank=4, alpha=8.0, dropout=0.0, attention="motion", motion_upscale=2, detail_layer="layer3"
    )
    fine = map_size(student_model_config(teacher.cfg, student_cfg))
    samples = _samples_at(data, teacher, fine, data["paths"][:2])  # type: ignore[index]
    p = preset(epochs=2).model_copy(update={"student": student_cfg})
    result = distill(p, teacher, samples, tmp_path / "run", progress=False)
    first, last = result.history[0], result.history[-1]
    assert first["cos_vilam_pretrained"] >= 0.999  # the upsampled teacher map, as without it
    assert last["cos_vilam_pretrained"] < first["cos_vilam_pretrained"]  # it moved
    student = load_student(teacher, tmp_path / "run" / "checkpoints" / "epoch-0002" / "adapters")
    assert student.cfg.detail_layer == "layer3"
    head = {n: v for n, v in student.trainable_parameters().items() if "detail_head" in n}
    out = next(v for n, v in head.items() if n.endswith("out.weight"))
    assert float(out.detach().abs().max()) > 0  # the zero-initialised read-out trained
    assert read_yaml(tmp_path / "run" / "config.yaml")["student"]["detail_layer"] == "layer3"


def test_resume_continues_with_the_same_optimizer_state(
    teacher: VanpModel, samples: DistillSamples, tmp_path: Path
) -> None:
    keep = np.flatnonzero(samples.recording < 2)[::2]  # two recordings, every other sample
    small = DistillSamples(
        samples.recording_ids[:2],
        samples.images,
        samples.history[keep],
        samples.a_vlm[keep],
        samples.recording[keep],
        samples.stamps_ns[keep],
        samples.counts,
    )
    p = preset(epochs=3, val_fraction=0.5)
    distill(p, teacher, small, tmp_path / "whole", progress=False)

    def crash(epoch: int, _row: dict[str, float]) -> None:
        if epoch == 1:
            raise KeyboardInterrupt  # killed after the first epoch's checkpoint

    with pytest.raises(KeyboardInterrupt):
        distill(p, teacher, small, tmp_path / "part", progress=False, on_epoch=crash)
    assert not (tmp_path / "part" / "checkpoints" / "epoch-0002").exists()
    resumed = distill(p, teacher, small, tmp_path / "part", progress=False)
    assert resumed.resumed_from == 1 and resumed.epochs_done == 3
    for name in ("adapters/adapters.safetensors",):
        from safetensors.torch import load_file

        a = load_file(str(tmp_path / "whole" / "checkpoints" / "epoch-0003" / name))
        b = load_file(str(tmp_path / "part" / "checkpoints" / "epoch-0003" / name))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    oa = torch.load(tmp_path / "whole" / "checkpoints" / "epoch-0003" / "optimizer.pt")
    ob = torch.load(tmp_path / "part" / "checkpoints" / "epoch-0003" / "optimizer.pt")
    assert oa["state"].keys() == ob["state"].keys() and len(oa["state"]) > 0
    for k in oa["state"]:
        assert int(oa["state"][k]["step"]) == int(ob["state"][k]["step"]) > 0
        assert torch.equal(oa["state"][k]["exp_avg"], ob["state"][k]["exp_avg"])
        assert torch.equal(oa["state"][k]["exp_avg_sq"], ob["state"][k]["exp_avg_sq"])
    steps = (tmp_path / "part" / "steps.csv").read_text().splitlines()
    assert steps == (tmp_path / "whole" / "steps.csv").read_text().splitlines()
    # a different student config cannot continue the run
    from vilam_viz.errors import TrainError

    other = p.model_copy(update={"student": STUDENT.model_copy(update={"rank": 2})})
    with pytest.raises(TrainError, match="another student config"):
        distill(other, teacher, small, tmp_path / "part", progress=False)


# --- CLI ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CliRun:
    """One `vilam-viz distill` command of `cli_runs`: its folder, exit code and stderr."""

    dir: Path
    returncode: int
    stderr: str


@pytest.fixture(scope="module")
def cli_runs(
    data: dict[str, object], tmp_path_factory: pytest.TempPathFactory
) -> dict[str, CliRun]:
    """The module's `vilam-viz distill` commands, each in its own folder, run in this process
    through the CLI's entry point (tests/cli/inproc.py: a fresh process pays ~7 s of imports
    before it trains; `python -m vilam_viz distill` runs as a real process, killed and resumed,
    in tests/train/test_resume.py), each with its own stderr and exit code; by test."""
    paths = [str(p) for p in data["paths"]]  # type: ignore[attr-defined]
    teacher, ann = ["--teacher", str(data["teacher"])], ["--annotations", str(data["ann"])]
    short = ["--set", "distill.epochs=1", "--set", "distill.batch_size=64"]
    dirs = {n: tmp_path_factory.mktemp(n) for n in ("no_history", "detail", "bad", "one", "nope")}
    commands = {
        "no_history": [
            "distill", "--config", "configs/models/vilam_no_history.yaml", *teacher, *ann,
            *paths, "--out", str(dirs["no_history"] / "run"),
            "--export", str(dirs["no_history"] / "export"), *short,
        ],
        "detail": [
            "distill", "--config", "configs/models/vilam_small.yaml", *teacher, *ann, *paths,
            "--out", str(dirs["detail"] / "run"), "--export", str(dirs["detail"] / "export"),
            "--set", "student.detail_layer=layer3", *short,
        ],
        "bad": [  # a detail head over a student whose map is not 'motion'
            "distill", *teacher, *ann, *paths, "--out", str(dirs["bad"] / "bad"),
            "--set", "student.attention=history", "--set", "student.detail_layer=layer3",
        ],
        "one": [  # one recording: nothing to hold out
            "distill", "--config", "configs/models/vilam_small.yaml", *teacher, *ann, paths[0],
            "--out", str(dirs["one"] / "run"), "--no-merged", *short,
        ],
        "nope": [
            "distill", *teacher, "--annotations", str(dirs["nope"] / "nope.jsonl"), paths[0],
            "--out", str(dirs["nope"] / "run"),
        ],
    }  # fmt: skip
    done = {name: inproc.run(*cmd) for name, cmd in commands.items()}
    return {name: CliRun(dirs[name], r.rc, r.err) for name, r in done.items()}


@pytest.mark.slow
def test_cli_trains_the_no_history_ablation(cli_runs: dict[str, CliRun]) -> None:
    r = cli_runs["no_history"]
    out, tmp_path = r.dir / "run", r.dir
    assert r.returncode == 0, r.stderr
    err = " ".join(r.stderr.split())
    assert "frames skipped (no annotation at their stamp)" in err
    assert "ground-truth oracle oracle-gt-v1 (a stand-in for the VLM, not a VLM)" in err
    assert "held-out cosine" in err
    merged = load_checkpoint(out / "merged")[0]
    assert merged.cfg.use_history is False and merged.cfg.attention == "motion"
    assert (tmp_path / "export" / "adapters.safetensors").is_file()
    summary = json.loads((tmp_path / "export" / "summary.json").read_text())
    rows = json.loads((tmp_path / "export" / "metrics.json").read_text())["epochs"]
    assert [r["cos_history_vs_current"] for r in rows] == [1.0, 1.0]  # current frame only
    assert len(summary["validation_recordings"]) == 1


def test_cli_trains_a_detail_student(data: dict[str, object], cli_runs: dict[str, CliRun]) -> None:
    """`--set student.detail_layer=layer3` over the small motion preset: the run trains, the
    merged checkpoint and the exported adapters (loaded without peft) carry the head; over a
    student whose map is not 'motion' it is one line, exit 2."""
    from vilam_viz.models.modeling_vilam import merged_student

    r = cli_runs["detail"]
    out, tmp_path = r.dir / "run", r.dir
    assert r.returncode == 0, r.stderr
    merged = load_checkpoint(out / "merged")[0]
    assert merged.cfg.detail_layer == "layer3" and merged.detail_head is not None
    teacher = load_checkpoint(data["teacher"])[0]  # type: ignore[arg-type]
    plain = merged_student(teacher, tmp_path / "export")
    frames = torch.rand(2, teacher.cfg.obs_len, 3, *teacher.cfg.image_size)
    with torch.no_grad():
        a, b = merged.attention_maps(frames).motion, plain.attention_maps(frames).motion
    assert a is not None and b is not None and torch.equal(a, b)
    bad = cli_runs["bad"]
    assert bad.returncode == 2 and "needs attention 'motion'" in bad.stderr
    assert "Traceback" not in bad.stderr and not (bad.dir / "bad").exists()


def test_cli_without_held_out_data_says_so(cli_runs: dict[str, CliRun]) -> None:
    """One recording: nothing to hold out (whole recordings only), so no NaN "held-out" line but
    a sentence saying there is no validation data and how the best epoch was chosen."""
    r = cli_runs["one"]
    out = r.dir / "run"
    assert r.returncode == 0, r.stderr
    err = " ".join(r.stderr.split())
    assert "nan" not in err.lower() and "held-out cosine" not in err
    assert "no validation data (one recording): best epoch " in err
    assert "by the training loss, no held-out figures" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["validation_recordings"] == [] and summary["samples"]["validation"] == 0


def test_cli_missing_annotations_is_one_line(cli_runs: dict[str, CliRun]) -> None:
    r = cli_runs["nope"]
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "nope.jsonl: no such annotation file" in r.stderr
    assert not (r.dir / "run").exists()


@pytest.mark.parametrize("name", ["vilam_paper", "vilam_small", "vilam_no_history"])
def test_presets_load_and_build_their_student(name: str) -> None:
    """Each preset validates and its adapter targets exist in the VANP architecture."""
    from vilam_viz.config import CONFIGS_DIR, load_config

    p = load_config(DistillPreset, CONFIGS_DIR / "models" / f"{name}.yaml")
    student = VilamStudent(VanpModel(tiny_config()), p.student)
    # the sample presets use the motion map (issue 12); the paper preset keeps the history map
    assert student.cfg.attention == ("history" if name == "vilam_paper" else "motion")
    assert student.cfg.use_history is (name != "vilam_no_history")
    assert first_adapted_stage(student) == 4
    assert any(n.startswith("transformer_encoder.") for n in student.target_names)


def _samples_at(
    data: dict[str, object], teacher: VanpModel, fine: tuple[int, int], paths: list[Path]
) -> DistillSamples:
    """The fixture's recordings as distillation samples with A_vlm on the `fine` map grid."""
    store = AnnotationStore.load(data["ann"])  # type: ignore[arg-type]
    cfg = teacher.cfg
    return DistillSamples.join(
        [
            load_distill_recording(
                p,
                store,
                image_size=cfg.image_size,
                map_size=fine,
                obs_len=cfg.obs_len,
                history_rate_hz=cfg.history_rate_hz,
                vlm=data["vlm"],  # type: ignore[arg-type]
            )
            for p in paths
        ]
    )
