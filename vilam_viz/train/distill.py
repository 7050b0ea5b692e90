"""ViLAM distillation: train the LoRA student's map toward the frozen teacher's and the VLM's."""

# L = (1 − λ)·L_s(A_vilam, A_pretrained) + λ·L_s(A_vilam, A_vlm) (`losses.distillation_loss`); only
# the adapters and the student's new head train (AdamW, warm-up + cosine schedule). What is frozen
# is computed once: the teacher's map of every sample, and the student's ResNet stages before its
# first adapter (identical to the teacher's, BatchNorm in eval mode), so each step runs only the
# adapted stages and the history Transformer. The run directory holds the resolved `config.yaml`,
# `metrics.csv`/`metrics.json` (per epoch, epoch 0 = before training), `steps.csv`,
# `checkpoints/epoch-NNNN/` (adapters, optimizer, scheduler, state; the last few kept), `best/` (the
# adapters of the best validation loss) and `summary.json`. Sample order and dropout are seeded per
# epoch and a checkpoint also holds the random streams and the sampler (`train/runs.py`), so a
# resumed run equals an uninterrupted one bit for bit (tests/train/test_resume.py).

from __future__ import annotations

import json
import logging
import math
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn.functional as F

from vilam_viz.config import atomic_folder, atomic_write_text
from vilam_viz.errors import ModelError, TrainError
from vilam_viz.models.modeling_vanp import AttentionMaps, VanpModel, map_size
from vilam_viz.models.modeling_vilam import VilamStudent, load_student
from vilam_viz.models.streaming import STAGES, run_stages
from vilam_viz.rundirs import write_config
from vilam_viz.train.distill_config import DistillPreset
from vilam_viz.train.distill_data import DistillSamples, split_by_recording
from vilam_viz.train.distributed import Dist, distributed
from vilam_viz.train.losses import cosine_similarity, distillation_loss, ssim
from vilam_viz.train.progress import epoch_progress
from vilam_viz.train.runs import (
    TRAIN_STATE_NAME,
    atomic_torch_save,
    check_resumable,
    epoch_order,
    load_train_state,
    read_rows,
    refuse_fresh_over,
    sampler_state,
    train_state,
    write_csv,
    write_epoch,
)

if TYPE_CHECKING:
    from rich.progress import Progress, TaskID

log = logging.getLogger(__name__)

TRAIN_KEYS = ("lr", "train_loss", "train_teacher", "train_vlm")
VAL_KEYS = (
    "val_loss",
    "val_teacher",
    "val_vlm",
    "cos_vilam_vlm",
    "cos_vilam_pretrained",
    "cos_pretrained_vlm",
    "ssim_vilam_vlm",
    "ssim_vilam_pretrained",
    "ssim_pretrained_vlm",
    "cos_history_vs_current",
)
EPOCH_KEYS = ("epoch", "step", *TRAIN_KEYS, *VAL_KEYS)
STEP_KEYS = ("epoch", "step", "lr", "loss", "teacher", "vlm")

EpochCallback = Callable[[int, dict[str, float]], None]
LAYER3_END = STAGES.index("layer3") + 1  # stage-LAYER3_END inputs are layer3's output


def first_adapted_stage(student: VilamStudent) -> int:
    """Index into STAGES of the first ResNet stage holding an adapter (len(STAGES) if none)."""
    stages = []
    for name in student.target_names:
        if not name.startswith("visual_encoder."):
            continue
        top = name.split(".")[1]
        stages.append(STAGES.index(top) if top in STAGES else 0)  # conv1/bn1 are the stem
    return min(stages, default=len(STAGES))


def _to_float(images: torch.Tensor) -> torch.Tensor:
    """uint8 (..., H, W, 3) -> float (..., 3, H, W) in [0, 1]."""
    return images.movedim(-1, -3).float().div_(255.0)


def stage_inputs(
    model: VanpModel, images: torch.Tensor, start: int, batch: int = 64
) -> torch.Tensor:
    """The input of stage `start` for every frame (F, H, W, 3) uint8: computed once, no grad.

    `start` = 0 keeps the images themselves (uint8; normalised per step)."""
    if start == 0:
        return images
    out = []
    with torch.no_grad():
        for i in range(0, images.shape[0], batch):
            x = model.normalize(_to_float(images[i : i + batch]))
            out.append(run_stages(model.visual_encoder, x, 0, start))
    return torch.cat(out)


def maps_from_stage(model: VanpModel, x: torch.Tensor, start: int) -> AttentionMaps:
    """Maps of the newest frame from stage-`start` inputs (B, m, ...), m = obs_len or 1.

    The same computation as `VanpModel.attention_maps` (tests check it), entered after the
    frozen stages; m = 1 is the current-frame-only ablation (its embedding repeated n times).
    A model with a detail head needs `start` <= LAYER3_END (at LAYER3_END the cached input is
    layer3's output itself, which the head reads for the newest frame).
    """
    b, m = x.shape[:2]
    flat = x.flatten(0, 1)
    if start == 0:
        flat = model.normalize(_to_float(flat))
    if model.detail_head is None:
        feats = run_stages(model.visual_encoder, flat, start, len(STAGES))  # (B*m, C, h, w)
        return model.maps_from_features(feats.view(b, m, *feats.shape[1:]))
    if start > LAYER3_END:
        raise ModelError(f"a detail head reads layer3's output; stage-{start} inputs come after it")
    l3 = run_stages(model.visual_encoder, flat, start, LAYER3_END)  # the input itself at 4
    feats = run_stages(model.visual_encoder, l3, LAYER3_END, len(STAGES))
    newest3 = l3.view(b, m, *l3.shape[1:])[:, -1]  # (B, C3, h3, w3)
    return model.maps_from_features(feats.view(b, m, *feats.shape[1:]), newest3)


@dataclass
class FrozenTargets:
    """Everything frozen, computed once: stage inputs per frame, teacher maps, VLM maps."""

    start: int
    inputs: torch.Tensor  # (F, ...) stage-`start` inputs (uint8 images when start = 0)
    history: torch.Tensor  # (S, n) int64 into inputs
    a_pretrained: torch.Tensor  # (S, h, w)
    a_vlm: torch.Tensor  # (S, h, w)

    def to(self, device: torch.device) -> FrozenTargets:
        """The same tensors on `device` (itself when they are there already)."""
        if device == self.inputs.device:
            return self
        t = [x.to(device) for x in (self.inputs, self.history, self.a_pretrained, self.a_vlm)]
        return FrozenTargets(self.start, *t)

    def batch_inputs(self, idx: torch.Tensor, use_history: bool) -> torch.Tensor:
        """(B, n, ...) history inputs, or (B, 1, ...) of the newest frame without history."""
        hist = self.history[idx]
        return self.inputs[hist if use_history else hist[:, -1:]]


def prepare(
    teacher: VanpModel,
    student: VilamStudent,
    samples: DistillSamples,
    *,
    cache_frozen: bool = True,
    batch: int = 32,
) -> FrozenTargets:
    """Compute the teacher's map of every sample and the student's frozen-stage inputs."""
    start = first_adapted_stage(student) if cache_frozen else 0
    if student.model.detail_head is not None or teacher.detail_head is not None:
        start = min(start, LAYER3_END)  # a detail head reads layer3's output: cache no later
    student.eval()
    inputs = stage_inputs(student.model, samples.images, start)
    # the teacher's stages before `start` are the student's (frozen copies): share the inputs
    a_pre = []
    with torch.no_grad():
        for i in range(0, len(samples), batch):
            x = inputs[samples.history[i : i + batch]]
            a_pre.append(maps_from_stage(teacher, x, start).select(teacher.cfg.attention))
    h, w = map_size(student.cfg)
    a_pretrained = torch.cat(a_pre) if a_pre else torch.zeros(0, h, w)
    if tuple(a_pretrained.shape[1:]) != (h, w):  # a finer student map: the teacher's upsampled
        # bilinearly, half-pixel centres (as the student's own base map is)
        a_pretrained = F.interpolate(
            a_pretrained[:, None], size=(h, w), mode="bilinear", align_corners=False
        )[:, 0]
    if tuple(samples.a_vlm.shape[1:]) != (h, w) and len(samples):
        raise TrainError(
            f"A_vlm maps are {tuple(samples.a_vlm.shape[1:])}, the model's maps {(h, w)}"
        )
    return FrozenTargets(start, inputs, samples.history, a_pretrained, samples.a_vlm)


def student_maps(
    student: VilamStudent, prep: FrozenTargets, idx: torch.Tensor, use_history: bool | None = None
) -> torch.Tensor:
    """A_vilam (the student's configured map) for samples `idx`: (B, h, w); `use_history`
    overrides the student's own setting (False = the current frame only)."""
    cfg = student.cfg
    x = prep.batch_inputs(idx, cfg.use_history if use_history is None else use_history)
    return maps_from_stage(student.model, x, prep.start).select(cfg.attention)


def _nanmean(x: torch.Tensor) -> float:
    return float(x.mean()) if x.numel() else float("nan")


def validate(
    student: VilamStudent, prep: FrozenTargets, idx: np.ndarray, preset: DistillPreset
) -> dict[str, float]:
    """Validation figures on samples `idx` (eval mode): the loss terms, and cosine and SSIM of
    A_vilam to A_vlm and to A_pretrained, with the teacher's A_pretrained-to-A_vlm as the
    reference line. Agreement with A_vlm is averaged over samples whose A_vlm is not all zero
    (an empty scene's map has no direction); the loss terms over all samples.
    `cos_history_vs_current` measures what the image history changes: the cosine between the
    student's map from its history and from the current frame only (1 without history)."""
    d = preset.distill
    if len(idx) == 0:
        return {k: float("nan") for k in VAL_KEYS}
    was_training = student.training
    student.eval()
    maps, current = [], []
    with torch.no_grad():
        t = torch.as_tensor(idx)
        for i in range(0, len(t), 64):
            maps.append(student_maps(student, prep, t[i : i + 64]))
            if student.cfg.use_history:
                current.append(student_maps(student, prep, t[i : i + 64], use_history=False))
    student.train(was_training)
    a = torch.cat(maps).double()
    now = torch.cat(current).double() if current else a
    pre, vlm = prep.a_pretrained[idx].double(), prep.a_vlm[idx].double()
    loss = distillation_loss(a, pre, vlm, d.lambda_vlm, d.similarity, ssim_sigma=d.ssim_sigma)
    has = vlm.flatten(1).amax(1) > 0
    return {
        "val_loss": float(loss.total),
        "val_teacher": float(loss.teacher),
        "val_vlm": float(loss.vlm),
        "cos_vilam_vlm": _nanmean(cosine_similarity(a[has], vlm[has])),
        "cos_vilam_pretrained": _nanmean(cosine_similarity(a, pre)),
        "cos_pretrained_vlm": _nanmean(cosine_similarity(pre[has], vlm[has])),
        "ssim_vilam_vlm": _nanmean(ssim(a[has], vlm[has])),
        "ssim_vilam_pretrained": _nanmean(ssim(a, pre)),
        "ssim_pretrained_vlm": _nanmean(ssim(pre[has], vlm[has])),
        "cos_history_vs_current": _nanmean(cosine_similarity(a, now)),
    }


def _lr_lambda(preset: DistillPreset, total_steps: int) -> Callable[[int], float]:
    d = preset.distill

    def f(step: int) -> float:
        if d.warmup_steps and step < d.warmup_steps:
            return (step + 1) / d.warmup_steps
        if d.schedule == "constant":
            return 1.0
        span = max(1, total_steps - d.warmup_steps)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, (step - d.warmup_steps) / span)))

    return f


def _optimizer(
    student: VilamStudent, preset: DistillPreset, total_steps: int
) -> tuple[torch.optim.AdamW, torch.optim.lr_scheduler.LambdaLR]:
    d = preset.distill
    params = list(student.trainable_parameters().values())
    opt = torch.optim.AdamW(params, lr=d.lr, betas=d.betas, eps=d.eps, weight_decay=d.weight_decay)
    return opt, torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(preset, total_steps))


@dataclass
class DistillResult:
    """Where the run lives and what it did."""

    run_dir: Path
    best_dir: Path
    best_epoch: int
    samples: dict[str, int]  # train / validation sample counts
    epochs_done: int
    resumed_from: int
    history: list[dict[str, float]] = field(default_factory=list)  # per epoch, 0 = before


def _check_resumable(run_dir: Path, preset: DistillPreset, fingerprint: str) -> None:
    """A run may continue with other training settings (more epochs), not another student."""
    check_resumable(run_dir, "student", preset.student, missing_ok=False)
    summary = run_dir / "summary.json"
    if summary.is_file():
        base = json.loads(summary.read_text(encoding="utf-8")).get("teacher_fingerprint")
        if base and base != fingerprint:
            raise TrainError(f"{run_dir}: the run was started from another teacher")


def _selected(recording: np.ndarray, ks: list[int]) -> np.ndarray:
    return np.flatnonzero(np.isin(recording, ks))


def distill(
    preset: DistillPreset,
    teacher: VanpModel,
    samples: DistillSamples,
    run_dir: Path,
    *,
    sources: list[str] | None = None,
    resume: bool = True,
    progress: bool = True,
    on_epoch: EpochCallback | None = None,
    provenance: dict[str, Any] | None = None,
) -> DistillResult:
    """Distil a student of `teacher` on `samples` (or continue the run in `run_dir`).

    `sources` are the recordings' file paths (in `samples.recording_ids` order), so
    `distill.val_recordings` may name files; `on_epoch` receives each epoch's figures (a curve
    sink plugs in here); `provenance` is stored in `summary.json`. Under `torchrun` each rank
    trains on its share of every batch (DistributedDataParallel) and rank 0 writes the run.
    """
    threads = torch.get_num_threads()
    if preset.distill.threads is not None:
        torch.set_num_threads(preset.distill.threads)
    try:
        with distributed() as dd:
            return _distill(
                preset,
                teacher,
                samples,
                Path(run_dir),
                sources,
                resume,
                progress and dd.main,
                on_epoch,
                provenance,
                dd,
            )
    finally:
        torch.set_num_threads(threads)


@dataclass
class _Split:
    train_rec: list[int]
    val_rec: list[int]
    train_idx: np.ndarray
    val_idx: np.ndarray


def _split(preset: DistillPreset, samples: DistillSamples, sources: list[str] | None) -> _Split:
    """Whole recordings to training and held-out, and their samples; refuses empty sets."""
    d = preset.distill
    if len(samples) == 0:
        raise TrainError(
            f"no samples: none of the {samples.counts.get('frames', 0)} frames of "
            f"{samples.counts.get('recordings', 0)} recording(s) has an annotation at its stamp"
        )
    srcs = sources or samples.recording_ids
    train_rec, val_rec = split_by_recording(
        samples.recording_ids, srcs, d.val_fraction, d.val_recordings, d.seed
    )
    train_idx = _selected(samples.recording, train_rec)
    val_idx = _selected(samples.recording, val_rec)
    if len(train_idx) == 0:
        raise TrainError("the training recordings hold no annotated frames")
    if val_rec and len(val_idx) == 0:
        raise TrainError("the held-out recordings hold no annotated frames")
    if not val_rec:
        log.warning("no held-out recording: best-on-validation falls back to the training loss")
    return _Split(train_rec, val_rec, train_idx, val_idx)


@dataclass
class _Run:
    """The training state that a checkpoint holds and an epoch advances."""

    student: VilamStudent
    optimizer: torch.optim.AdamW
    scheduler: torch.optim.lr_scheduler.LambdaLR
    start_epoch: int
    step: int
    best: float
    best_epoch: int
    history: list[dict[str, float]]
    step_rows: list[dict[str, float]]
    order: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    position: int = 0  # samples of `order` consumed (all of them at an epoch's end)


def _order(seed: int, epoch: int, train_idx: np.ndarray) -> np.ndarray:
    """The training samples of `epoch` in the order they are drawn."""
    return train_idx[epoch_order(seed, epoch, len(train_idx))]


def _start(
    preset: DistillPreset,
    teacher: VanpModel,
    fresh: VilamStudent,
    run_dir: Path,
    last: tuple[int, Path] | None,
    total_steps: int,
    train_idx: np.ndarray,
    dd: Dist,
) -> _Run:
    """A fresh run, or the one in the newest complete checkpoint (optimizer, schedule, random
    streams and sampler too)."""
    if last is None:
        student = fresh.to(dd.device)
        optimizer, scheduler = _optimizer(student, preset, total_steps)
        return _Run(student, optimizer, scheduler, 0, 0, math.inf, 0, [], [])
    start_epoch, ckpt = last
    try:
        student = load_student(teacher, ckpt / "adapters").to(dd.device)
    except ModelError as err:
        raise TrainError(f"{ckpt}: cannot resume ({err})") from err
    state = json.loads((ckpt / "state.json").read_text(encoding="utf-8"))
    step = int(state["step"])
    best = math.inf if state["best"] is None else float(state["best"])
    optimizer, scheduler = _optimizer(student, preset, total_steps)
    optimizer.load_state_dict(
        torch.load(ckpt / "optimizer.pt", map_location=dd.device, weights_only=True)
    )
    scheduler.load_state_dict(
        torch.load(ckpt / "scheduler.pt", map_location=dd.device, weights_only=True)
    )
    load_train_state(ckpt, _order(preset.distill.seed, start_epoch, train_idx))
    log.info("resuming %s after epoch %d", run_dir, start_epoch)
    history = read_rows(run_dir / "metrics.csv")[: start_epoch + 1]
    step_rows = [r for r in read_rows(run_dir / "steps.csv") if r.get("step", 0) <= step]
    return _Run(
        student,
        optimizer,
        scheduler,
        start_epoch,
        step,
        best,
        int(state["best_epoch"]),
        history,
        step_rows,
    )


class _StudentMaps(torch.nn.Module):
    """The student's map from stage inputs, as a module DistributedDataParallel can wrap."""

    def __init__(self, student: VilamStudent, start: int) -> None:
        super().__init__()
        self.student = student
        self.start = start

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return maps_from_stage(self.student.model, x, self.start).select(self.student.cfg.attention)


def _distill(
    preset: DistillPreset,
    teacher: VanpModel,
    samples: DistillSamples,
    run_dir: Path,
    sources: list[str] | None,
    resume: bool,
    progress: bool,
    on_epoch: EpochCallback | None,
    provenance: dict[str, Any] | None,
    dd: Dist,
) -> DistillResult:
    """The run on this rank: set it up, score epoch 0, train the epochs, write the summary."""
    d = preset.distill
    split = _split(preset, samples, sources)
    teacher = teacher.eval().requires_grad_(False)
    torch.manual_seed(d.seed)  # LoRA's A matrices are drawn at random (B = 0): reproducible runs
    fresh = VilamStudent(teacher, preset.student)
    batch = min(d.batch_size, len(split.train_idx))
    steps_per_epoch = math.ceil(len(split.train_idx) / batch)
    total_steps = d.epochs * steps_per_epoch

    last = _open_run_dir(run_dir, preset, fresh, resume, dd)
    prep = prepare(teacher, fresh, samples, cache_frozen=d.cache_frozen).to(dd.device)
    run = _start(preset, teacher, fresh, run_dir, last, total_steps, split.train_idx, dd)
    counts = {"train": len(split.train_idx), "validation": len(split.val_idx)}
    summary_base = _summary_base(fresh, samples, split, counts, provenance)
    if run.start_epoch == 0:  # epoch 0: the untrained student (equal to the teacher's map)
        _epoch_zero(run_dir, run, prep, split, preset, dd)
    forward = _ddp_forward(run, prep, dd)

    with epoch_progress("distill", progress) as bar:
        task = bar.add_task(
            "distill",
            total=(d.epochs - run.start_epoch) * steps_per_epoch
            if d.epochs > run.start_epoch
            else 0,
            epoch=f"{run.start_epoch + 1}/{d.epochs}",
            terms="",
        )
        for epoch in range(run.start_epoch + 1, d.epochs + 1):
            show = _step_display(bar, task, epoch, preset)
            means = _train_epoch(
                run, preset, prep, split.train_idx, batch, epoch, forward, dd, show
            )
            _end_epoch(run_dir, run, preset, prep, split, epoch, means, dd, on_epoch)
    return _finish(run_dir, run, preset, summary_base, counts, dd)


def _open_run_dir(
    run_dir: Path, preset: DistillPreset, fresh: VilamStudent, resume: bool, dd: Dist
) -> tuple[int, Path] | None:
    """The checkpoint to resume (checked to fit), else None; rank 0 writes the run's config."""
    last = refuse_fresh_over(run_dir, resume)
    if last is not None:
        _check_resumable(run_dir, preset, fresh.base_fingerprint)
    if dd.main:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_config(preset, run_dir)
    return last


def _summary_base(
    fresh: VilamStudent,
    samples: DistillSamples,
    split: _Split,
    counts: dict[str, int],
    provenance: dict[str, Any] | None,
) -> dict[str, Any]:
    """What `summary.json` says about the inputs: teacher, recordings, samples, provenance."""
    return {
        "teacher_fingerprint": fresh.base_fingerprint,
        "train_recordings": [samples.recording_ids[k] for k in split.train_rec],
        "validation_recordings": [samples.recording_ids[k] for k in split.val_rec],
        "samples": counts,
        "data": samples.counts,
        "annotation_sources": [list(s) for s in samples.annotation_sources],
        **(provenance or {}),
    }


def _epoch_zero(
    run_dir: Path, run: _Run, prep: FrozenTargets, split: _Split, preset: DistillPreset, dd: Dist
) -> None:
    """Score the untrained student as epoch 0, the first best (on validation) and its adapters."""
    row = _full_row(
        {"epoch": 0.0, "step": 0.0, **_validate_everywhere(run, prep, split, preset, dd)}
    )
    run.history = [row]
    if split.val_rec:
        run.best, run.best_epoch = row["val_loss"], 0
    if dd.main:
        run.student.save_adapters(run_dir / "best")


def _ddp_forward(run: _Run, prep: FrozenTargets, dd: Dist) -> torch.nn.Module | None:
    """The student's map wrapped in DistributedDataParallel under torchrun, else None."""
    if not dd.enabled:
        return None
    from torch.nn.parallel import DistributedDataParallel

    ids = [dd.device.index] if dd.device.type == "cuda" else None
    return DistributedDataParallel(
        _StudentMaps(run.student, prep.start),
        device_ids=ids,
        find_unused_parameters=True,  # a map kind that leaves the new head unused
        broadcast_buffers=False,  # BatchNorm is frozen: nothing to keep in step
    )


def _step_display(
    bar: Progress, task: TaskID, epoch: int, preset: DistillPreset
) -> Callable[[dict[str, float]], None]:
    """The bar update after each step of `epoch`: one step on, the loss and its two terms."""
    d = preset.distill

    def show(terms: dict[str, float]) -> None:
        bar.update(
            task,
            advance=1,
            epoch=f"{epoch}/{d.epochs}",
            terms=f"loss {terms['loss']:.3f} = {1 - d.lambda_vlm:g}·teacher "
            f"{terms['teacher']:.3f} + {d.lambda_vlm:g}·vlm {terms['vlm']:.3f}",
        )

    return show


def _end_epoch(
    run_dir: Path,
    run: _Run,
    preset: DistillPreset,
    prep: FrozenTargets,
    split: _Split,
    epoch: int,
    means: dict[str, float],
    dd: Dist,
    on_epoch: EpochCallback | None,
) -> None:
    """Score a trained epoch, keep the best adapters, checkpoint, then log and report its row."""
    d = preset.distill
    row = _full_row(
        {
            "epoch": float(epoch),
            "step": float(run.step),
            "lr": run.optimizer.param_groups[0]["lr"],
            **means,
            **_validate_everywhere(run, prep, split, preset, dd),
        }
    )
    run.history.append(row)
    score = row["val_loss"] if split.val_rec else row["train_loss"]
    if score < run.best:
        run.best, run.best_epoch = score, epoch
        if dd.main:
            run.student.save_adapters(run_dir / "best")
    if dd.main:
        _save_epoch(run_dir, run, preset, epoch)
    dd.barrier()  # every rank sees the checkpoint complete before it goes on
    log.info("epoch %d/%d: %s", epoch, d.epochs, " ".join(f"{k}={v:.4g}" for k, v in row.items()))
    if on_epoch is not None:
        on_epoch(epoch, row)


def _train_epoch(
    run: _Run,
    preset: DistillPreset,
    prep: FrozenTargets,
    train_idx: np.ndarray,
    batch: int,
    epoch: int,
    forward: torch.nn.Module | None,
    dd: Dist,
    show: Callable[[dict[str, float]], None],
) -> dict[str, float]:
    """One epoch over the training samples (each rank its share of every batch); the mean
    training loss terms over the epoch's steps."""
    d = preset.distill
    # dropout: rank 0 draws what one process would; the others their own streams
    torch.manual_seed(d.seed * 1000 + epoch + 7919 * dd.rank)
    order = _order(d.seed, epoch, train_idx)
    run.order, run.position = order, 0
    steps = math.ceil(len(train_idx) / batch)
    trainable = list(run.student.trainable_parameters().values())
    run.student.train()
    sums = dict.fromkeys(("train_loss", "train_teacher", "train_vlm"), 0.0)
    for b in range(steps):
        whole = order[b * batch : (b + 1) * batch]
        if forward is None:
            idx = torch.as_tensor(whole)
            a = student_maps(run.student, prep, idx)
            weight = 1.0
        else:
            mine = dd.shard(whole)
            # a rank left without samples still takes part in the gradient exchange, weight 0
            idx = torch.as_tensor(mine if len(mine) else whole[:1])
            a = forward(prep.batch_inputs(idx, run.student.cfg.use_history))
            weight = len(mine) * dd.world / len(whole)
        loss = distillation_loss(
            a,
            prep.a_pretrained[idx],
            prep.a_vlm[idx],
            d.lambda_vlm,
            d.similarity,
            ssim_sigma=d.ssim_sigma,
        )
        if not torch.isfinite(loss.total):
            raise TrainError(
                f"loss became {loss.total.item()} at epoch {epoch}, step {run.step + 1}"
            )
        run.optimizer.zero_grad(set_to_none=True)
        # DDP averages the ranks' gradients: each rank's mean weighted by its share of the batch
        # gives the gradient of the whole batch's mean
        (loss.total if forward is None else loss.total * weight).backward()
        if d.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(trainable, d.grad_clip)
        lr = run.optimizer.param_groups[0]["lr"]
        run.optimizer.step()
        run.scheduler.step()
        run.step += 1
        run.position = min(len(order), (b + 1) * batch)
        parts = [loss.total.item(), loss.teacher.item(), loss.vlm.item()]
        if forward is not None:  # the whole batch's means
            parts = dd.sum([v * weight / dd.world for v in parts])
        terms = {"loss": parts[0], "teacher": parts[1], "vlm": parts[2]}
        sums["train_loss"] += terms["loss"]
        sums["train_teacher"] += terms["teacher"]
        sums["train_vlm"] += terms["vlm"]
        run.step_rows.append({"epoch": epoch, "step": run.step, "lr": lr, **terms})
        show(terms)
    return {k: v / steps for k, v in sums.items()}


def _validate_everywhere(
    run: _Run, prep: FrozenTargets, split: _Split, preset: DistillPreset, dd: Dist
) -> dict[str, float]:
    """`validate` on every rank (the same figures everywhere). Not on rank 0 alone: peft's LoRA
    on attention re-registers the frozen projection weights when the mode changes, so ranks
    with different eval/train histories list their parameters in different orders, which
    DistributedDataParallel's first broadcast would pair wrongly."""
    del dd  # (the figures are identical on every rank: same weights, same samples)
    return validate(run.student, prep, split.val_idx, preset)


def _finish(
    run_dir: Path,
    run: _Run,
    preset: DistillPreset,
    summary_base: dict[str, Any],
    counts: dict[str, int],
    dd: Dist,
) -> DistillResult:
    d = preset.distill
    if dd.main:
        _write_history(run_dir, run.history, run.step_rows)
        summary = {
            **summary_base,
            "best_epoch": run.best_epoch,
            "best": _clean(run.history[run.best_epoch])
            if run.best_epoch < len(run.history)
            else None,
            "epochs": max(d.epochs, run.start_epoch),
        }
        atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=1, default=str))
    dd.barrier()
    return DistillResult(
        run_dir,
        run_dir / "best",
        run.best_epoch,
        counts,
        max(d.epochs, run.start_epoch),
        run.start_epoch,
        run.history,
    )


def _full_row(row: dict[str, float]) -> dict[str, float]:
    """Every epoch key present (NaN where a figure does not apply, e.g. no training at epoch 0)."""
    return {k: float(row.get(k, math.nan)) for k in EPOCH_KEYS}


def _clean(row: dict[str, Any]) -> dict[str, Any]:
    """NaN (a figure that does not apply) as null, so the JSON files stay standard JSON."""
    return {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in row.items()}


def _write_history(
    run_dir: Path, history: list[dict[str, float]], step_rows: list[dict[str, float]]
) -> None:
    def counters(rows: list[dict[str, float]]) -> list[dict[str, Any]]:
        return [{**r, "epoch": int(r["epoch"]), "step": int(r["step"])} for r in rows]

    write_csv(run_dir / "metrics.csv", counters(history), EPOCH_KEYS)
    write_csv(run_dir / "steps.csv", counters(step_rows), STEP_KEYS)
    clean = [_clean(r) for r in counters(history)]
    atomic_write_text(run_dir / "metrics.json", json.dumps({"epochs": clean}, indent=1))


def _save_epoch(run_dir: Path, run: _Run, preset: DistillPreset, epoch: int) -> None:
    """Write the epoch checkpoint (adapters, optimizer, scheduler, random streams and sampler,
    state) and the curves; the epoch directory appears complete or not at all; old checkpoints
    are pruned."""
    _write_history(run_dir, run.history, run.step_rows)
    best = run.best if math.isfinite(run.best) else None
    state = {"epoch": epoch, "step": run.step, "best": best, "best_epoch": run.best_epoch}

    def fill(tmp: Path) -> None:
        run.student.save_adapters(tmp / "adapters")
        atomic_torch_save(run.optimizer.state_dict(), tmp / "optimizer.pt")
        atomic_torch_save(run.scheduler.state_dict(), tmp / "scheduler.pt")
        sampler = sampler_state(preset.distill.seed, epoch, run.order, run.position)
        atomic_torch_save(train_state(sampler, step=run.step), tmp / TRAIN_STATE_NAME)
        atomic_write_text(tmp / "state.json", json.dumps(state))

    write_epoch(run_dir, epoch, fill, preset.distill.keep_checkpoints)


EXPORT_FILES = ("config.yaml", "metrics.csv", "metrics.json", "summary.json")


def export_student(run_dir: Path, dest: Path) -> Path:
    """Copy the best student (adapters.safetensors + adapter_config.yaml) and the run's config,
    validation figures and summary to `dest`, replacing it whole (temp dir, then rename)."""
    run_dir, dest = Path(run_dir), Path(dest)
    best = run_dir / "best"
    if not (best / "adapters.safetensors").is_file():
        raise TrainError(f"{best}: no trained student to export")
    with atomic_folder(dest) as tmp:
        shutil.copytree(best, tmp, dirs_exist_ok=True)
        for name in EXPORT_FILES:
            if (run_dir / name).is_file():
                shutil.copy2(run_dir / name, tmp / name)
    return dest


def write_merged(teacher: VanpModel, adapters: Path, out_dir: Path) -> Path:
    """The student of `adapters` merged into a plain checkpoint (its map kind and history mode
    in its config.yaml), loadable by `models.load_checkpoint` and `StreamingAttention`."""
    return load_student(teacher, adapters).save_merged(out_dir)
