"""VANP's pretext training: VICReg between the history CLS and the goal image / future actions."""

# loss = goal_weight · VICReg(P(cls), P(goal)) + (1 − goal_weight) · VICReg(P(cls), P(actions)) with
# one shared projector P, AdamW and gradient clipping (VANP train_pretext.py). A run directory holds
# the resolved `config.yaml`, `metrics.csv` / `metrics.json` (per epoch) and `steps.csv` (per step),
# `checkpoints/epoch-NNNN/` (model, optimizer, state; the last few kept) and `model/` (the latest
# model). Sample order, augmentation and dropout are seeded per epoch and a checkpoint also holds
# the random streams and the sampler (`train/runs.py`), so a resumed run equals an uninterrupted
# one bit for bit (tests/train/test_resume.py).

from __future__ import annotations

import json
import logging
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from vilam_viz.config import atomic_write_text
from vilam_viz.errors import ModelError, TrainError
from vilam_viz.models.checkpoint import load_checkpoint, load_model, save_checkpoint
from vilam_viz.models.configuration_vanp import VanpPreset
from vilam_viz.models.factory import build_model
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.rundirs import write_config
from vilam_viz.train.datasets import PretextBatch, PretextSamples, RecordingFrames, augment
from vilam_viz.train.distributed import Dist, distributed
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
from vilam_viz.train.vicreg import vicreg_loss

log = logging.getLogger(__name__)

METRIC_KEYS = (
    "loss",
    "goal_vicreg",
    "goal_sim",
    "goal_std",
    "goal_cov",
    "action_vicreg",
    "action_sim",
    "action_std",
    "action_cov",
)

StepCallback = Callable[[int, dict[str, float]], None]
EpochCallback = Callable[[int, dict[str, float]], None]


@dataclass
class PretrainResult:
    """Where the run lives and what it did."""

    run_dir: Path
    model_dir: Path
    samples: int
    epochs_done: int
    resumed_from: int  # epoch the run continued after (0 = fresh)
    history: list[dict[str, float]] = field(default_factory=list)  # per-epoch means


def collapse_message(means: dict[str, float], std_coeff: float) -> str | None:
    """A warning when VICReg's variance term nears its maximum of 2 (a constant embedding).

    With VANP's published coefficients (sim 25, std 0.5, cov 25) a constant embedding costs
    only 0.5 · 2 = 1.0, so the pretext loss can fall by collapsing (measured on the simulator's
    recordings: the variance term reached 1.96 within 3 epochs)."""
    worst = max(means["goal_std"], means["action_std"])
    if worst <= 1.9:
        return None
    return (
        f"VICReg variance term {worst:.2f} (at most 2): the embeddings have collapsed to a "
        f"constant, which costs only {2 * std_coeff:.2f} with pretrain.std_coeff={std_coeff:g}; "
        "raise it (VICReg's own coefficients are sim 25, std 25, cov 1)"
    )


def _make_optimizer(model: VanpModel, preset: VanpPreset) -> torch.optim.AdamW:
    p = preset.pretrain
    if p.freeze_backbone:
        model.visual_encoder.requires_grad_(False)
    model.map_head.requires_grad_(
        False
    )  # not part of the pretext loss; keeps the history map = VANP's
    params = [q for q in model.parameters() if q.requires_grad]
    return torch.optim.AdamW(params, lr=p.lr, betas=p.betas, eps=p.eps, weight_decay=p.weight_decay)


def pretrain(
    preset: VanpPreset,
    recordings: Sequence[RecordingFrames],
    run_dir: Path,
    *,
    resume: bool = True,
    init: Path | None = None,
    progress: bool = True,
    on_step: StepCallback | None = None,
    on_epoch: EpochCallback | None = None,
) -> PretrainResult:
    """Train (or continue training) a VANP model on `recordings`; returns the run's summary.

    `init` starts a fresh run from a checkpoint (a VANP .pth or a project checkpoint).
    `on_step` / `on_epoch` receive the loss terms (the viz stage's curve sink plugs in here).
    Under `torchrun` each rank takes its share of every batch (DistributedDataParallel) and the
    VICReg terms see the whole batch (embeddings gathered from every rank); rank 0 writes.
    """
    with distributed() as dd:
        return _pretrain(
            preset, recordings, Path(run_dir), resume, init, progress and dd.main, on_step,
            on_epoch, dd,
        )  # fmt: skip


class _Pretext(torch.nn.Module):
    """`VanpModel.pretext` as a module's forward, for DistributedDataParallel."""

    def __init__(self, model: VanpModel) -> None:
        super().__init__()
        self.model = model

    def forward(
        self, past: torch.Tensor, goal: torch.Tensor, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        out = self.model.pretext(past, goal, actions)
        return out.history_z, out.goal_z, out.action_z


def _gathered(z: torch.Tensor, dd: Dist) -> torch.Tensor:
    """Every rank's rows of `z`, differentiably (VICReg's variance and covariance are batch
    statistics: each rank computes them over the whole batch)."""
    if not dd.enabled:
        return z
    from torch.distributed.nn.functional import all_gather

    with warnings.catch_warnings():  # (deprecated in favour of a private module; still right)
        warnings.simplefilter("ignore", FutureWarning)
        return torch.cat(all_gather(z))


@dataclass
class _Run:
    """The training state that a checkpoint holds and an epoch advances."""

    model: VanpModel
    optimizer: torch.optim.AdamW
    start_epoch: int  # the epoch the run continues after (0 = fresh)
    step: int
    history: list[dict[str, float]]  # per-epoch means
    step_rows: list[dict[str, float]]  # per-step terms


def _pretrain(
    preset: VanpPreset,
    recordings: Sequence[RecordingFrames],
    run_dir: Path,
    resume: bool,
    init: Path | None,
    progress: bool,
    on_step: StepCallback | None,
    on_epoch: EpochCallback | None,
    dd: Dist,
) -> PretrainResult:
    """`pretrain` in this process of the (maybe distributed) group: the samples, the run
    directory, the model to start from, the remaining epochs, then the final model."""
    p = preset.pretrain
    samples, batch = _pretext_samples(preset, recordings, dd)
    n = len(samples)
    steps_per_epoch = n // batch
    last = _open_run_dir(run_dir, resume, preset, dd)
    run = _start(preset, run_dir, last, init, n, dd)
    start_epoch = run.start_epoch
    trainable = [q for q in run.model.parameters() if q.requires_grad]
    forward = _forward_module(run.model, dd)

    with epoch_progress("pretrain", progress) as bar:
        task = bar.add_task(
            "pretrain",
            total=(p.epochs - start_epoch) * steps_per_epoch,
            epoch=f"{start_epoch + 1}/{p.epochs}",
            terms="",
        )

        def show(epoch: int, terms: dict[str, float]) -> None:
            bar.update(
                task,
                advance=1,
                epoch=f"{epoch}/{p.epochs}",
                terms=f"loss {terms['loss']:.2f} goal {terms['goal_vicreg']:.2f} "
                f"action {terms['action_vicreg']:.2f}",
            )

        warned = False
        for epoch in range(start_epoch + 1, p.epochs + 1):
            means, order = _train_epoch(
                run, preset, samples, batch, epoch, forward, trainable, dd, on_step, show
            )
            drawn = steps_per_epoch * batch  # whole batches: the remainder below a batch is dropped
            warned = _end_epoch(run, preset, run_dir, epoch, means, order, drawn, dd, warned)
            if on_epoch is not None:
                on_epoch(epoch, means)
    if last is not None and start_epoch >= p.epochs:
        log.info("%s: already trained for %d epochs", run_dir, start_epoch)
    model_dir = run_dir / "model"
    if dd.main and not (model_dir / "model.safetensors").is_file():  # completed before this call
        save_checkpoint(
            run.model.eval(), model_dir, preset=preset, metadata={"epoch": str(start_epoch)}
        )
    return PretrainResult(
        run_dir, model_dir, n, max(p.epochs, start_epoch), start_epoch, run.history
    )


def _pretext_samples(
    preset: VanpPreset, recordings: Sequence[RecordingFrames], dd: Dist
) -> tuple[PretextSamples, int]:
    """The pretext samples of `recordings` and the batch size (at most the sample count); a
    TrainError before anything is written when there are too few samples to train on, or the
    batch does not split evenly over the torchrun processes."""
    p, mcfg = preset.pretrain, preset.model
    samples = PretextSamples(
        recordings,
        obs_len=mcfg.obs_len,
        pred_len=mcfg.action.pred_len,
        goal_future_index=p.goal_future_index,
        rate_hz=p.sample_rate_hz,
        min_future_motion_m=p.min_future_motion_m,
    )
    n = len(samples)
    if n < 2:
        frames = sum(len(r) for r in recordings)
        raise TrainError(
            f"only {n} pretext samples from {len(recordings)} recording(s) ({frames} frames at "
            f"{p.sample_rate_hz:g} Hz); each needs {mcfg.obs_len + mcfg.action.pred_len} "
            "consecutive frames with odometry"
        )
    batch = min(p.batch_size, n)
    if batch % dd.world:
        raise TrainError(
            f"pretrain.batch_size={batch} must be a multiple of the {dd.world} torchrun processes"
        )
    return samples, batch


def _open_run_dir(
    run_dir: Path, resume: bool, preset: VanpPreset, dd: Dist
) -> tuple[int, Path] | None:
    """The checkpoint to resume from (None: a fresh run), checked to be of the same model; rank
    0 creates the run directory and writes the resolved config while the others wait."""
    last = refuse_fresh_over(run_dir, resume)
    if last is not None:
        check_resumable(run_dir, "model", preset.model, missing_ok=True)
    if dd.main:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_config(preset, run_dir)
    dd.barrier()
    return last


def _start(
    preset: VanpPreset,
    run_dir: Path,
    last: tuple[int, Path] | None,
    init: Path | None,
    n: int,
    dd: Dist,
) -> _Run:
    """The run in the newest complete checkpoint (model, optimizer, random streams), or a fresh
    one (from `init` when given), with the curves written so far."""
    mcfg = preset.model
    if last is not None:
        start_epoch, ckpt = last
        try:
            model, _ = load_checkpoint(ckpt, mcfg)
        except ModelError as err:
            raise TrainError(f"{ckpt}: cannot resume ({err})") from err
        state = json.loads((ckpt / "state.json").read_text(encoding="utf-8"))
        step = int(state["step"])
        model = model.to(dd.device)
        optimizer = _make_optimizer(model, preset)
        optimizer.load_state_dict(
            torch.load(ckpt / "optimizer.pt", map_location=dd.device, weights_only=True)
        )
        load_train_state(ckpt, epoch_order(preset.pretrain.seed, start_epoch, n))
        log.info("resuming %s after epoch %d", run_dir, start_epoch)
    else:
        start_epoch, step = 0, 0
        if init is not None:
            model, report = load_model(init, mcfg)
            log.info("initialised from %s", report.summary())
        else:
            model = build_model(mcfg)
        model = model.to(dd.device)
        optimizer = _make_optimizer(model, preset)
    # the counters back as ints, so a resumed run's curves are the uninterrupted run's byte for byte
    history = [_counters(r) for r in read_rows(run_dir / "metrics.csv")[:start_epoch]]
    step_rows = [_counters(r) for r in read_rows(run_dir / "steps.csv") if r.get("step", 0) <= step]
    return _Run(model, optimizer, start_epoch, step, history, step_rows)


def _forward_module(model: VanpModel, dd: Dist) -> torch.nn.Module:
    """The pretext forward as a module, wrapped in DistributedDataParallel under torchrun."""
    forward: torch.nn.Module = _Pretext(model)
    if dd.enabled:
        from torch.nn.parallel import DistributedDataParallel

        ids = [dd.device.index] if dd.device.type == "cuda" else None
        forward = DistributedDataParallel(forward, device_ids=ids, find_unused_parameters=True)
    return forward


def _train_epoch(
    run: _Run,
    preset: VanpPreset,
    samples: PretextSamples,
    batch: int,
    epoch: int,
    forward: torch.nn.Module,
    trainable: list[torch.nn.Parameter],
    dd: Dist,
    on_step: StepCallback | None,
    show: Callable[[int, dict[str, float]], None],
) -> tuple[dict[str, float], np.ndarray]:
    """One epoch of whole batches (each rank its share of every batch), the step rows appended
    to `run`; the epoch's mean loss terms and its sample order."""
    p = preset.pretrain
    n = len(samples)
    steps_per_epoch = n // batch
    # dropout and augmentation: rank 0 draws what one process would, the others their own
    torch.manual_seed(p.seed * 1000 + epoch + 7919 * dd.rank)
    gen = torch.Generator().manual_seed(p.seed * 1000 + epoch + 7919 * dd.rank)
    order = epoch_order(p.seed, epoch, n)
    run.model.train()
    sums = dict.fromkeys(METRIC_KEYS, 0.0)
    for b in range(steps_per_epoch):
        data = samples.batch(dd.shard(order[b * batch : (b + 1) * batch]))
        where = f"epoch {epoch}, step {run.step + 1}"
        terms = _step(forward, data, preset, gen, run.optimizer, trainable, dd, where)
        run.step += 1
        for k, v in terms.items():
            sums[k] += v
        run.step_rows.append({"epoch": epoch, "step": run.step, **terms})
        if on_step is not None:
            on_step(run.step, terms)
        show(epoch, terms)
    return {k: v / steps_per_epoch for k, v in sums.items()}, order


def _end_epoch(
    run: _Run,
    preset: VanpPreset,
    run_dir: Path,
    epoch: int,
    means: dict[str, float],
    order: np.ndarray,
    drawn: int,
    dd: Dist,
    warned: bool,
) -> bool:
    """The epoch's row in the curves, its checkpoint (rank 0; every rank waits for it), its log
    line and, the first time only, the collapse warning; whether that warning has been given.
    `drawn`: how many samples of `order` the epoch consumed (kept in the checkpoint's sampler)."""
    p = preset.pretrain
    run.history.append({"epoch": epoch, "step": run.step, **means})
    if dd.main:
        sampler = sampler_state(p.seed, epoch, order, drawn)  # the samples drawn
        _save_epoch(
            run_dir,
            run.model,
            run.optimizer,
            preset,
            epoch,
            run.step,
            run.history,
            run.step_rows,
            sampler,
        )
    dd.barrier()  # every rank sees the checkpoint complete before it goes on
    log.info(
        "epoch %d/%d: %s",
        epoch,
        p.epochs,
        " ".join(f"{k}={v:.4g}" for k, v in means.items()),
    )
    warning = collapse_message(means, p.std_coeff)
    if warning is not None and not warned:
        log.warning("%s: epoch %d: %s", run_dir, epoch, warning)
        warned = True
    return warned


def _counters(row: dict[str, float]) -> dict[str, float]:
    """A curve row read back from CSV with its epoch and step as ints (as they were written)."""
    return {**row, "epoch": int(row["epoch"]), "step": int(row["step"])}


def _step(
    forward: torch.nn.Module,
    data: PretextBatch,
    preset: VanpPreset,
    gen: torch.Generator,
    optimizer: torch.optim.Optimizer,
    trainable: list[torch.nn.Parameter],
    dd: Dist,
    where: str,
) -> dict[str, float]:
    """One optimisation step on this rank's share of a batch; the loss terms of the whole batch."""
    p = preset.pretrain
    past, goal = data.past, data.goal
    if p.augment.enabled:
        bsz, hist = past.shape[:2]
        flat = augment(torch.cat([past.flatten(0, 1), goal]), p.augment, gen)
        past, goal = flat[: bsz * hist].view_as(past), flat[bsz * hist :]
    to = dd.device
    hz, gz, az = (_gathered(z, dd) for z in forward(past.to(to), goal.to(to), data.actions.to(to)))
    # (each rank's loss is the whole batch's; the gather's backward sums the ranks' gradients
    # and DDP averages them again: together the whole batch's gradient)
    g = vicreg_loss(hz, gz, p.sim_coeff, p.std_coeff, p.cov_coeff)
    a = vicreg_loss(hz, az, p.sim_coeff, p.std_coeff, p.cov_coeff)
    loss = p.goal_weight * g.total + (1.0 - p.goal_weight) * a.total
    if not torch.isfinite(loss):
        raise TrainError(f"loss became {loss.item()} at {where}")
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if p.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(trainable, p.grad_clip)
    optimizer.step()
    return {
        "loss": loss.item(),
        "goal_vicreg": g.total.item(),
        "goal_sim": g.sim.item(),
        "goal_std": g.std.item(),
        "goal_cov": g.cov.item(),
        "action_vicreg": a.total.item(),
        "action_sim": a.sim.item(),
        "action_std": a.std.item(),
        "action_cov": a.cov.item(),
    }


def _save_epoch(
    run_dir: Path,
    model: VanpModel,
    optimizer: torch.optim.Optimizer,
    preset: VanpPreset,
    epoch: int,
    step: int,
    history: list[dict[str, float]],
    step_rows: list[dict[str, float]],
    sampler: dict[str, Any],
) -> None:
    """Write the epoch checkpoint (model, optimizer, random streams and sampler, state), curves
    and latest model; prune old checkpoints."""
    keys = ("epoch", "step", *METRIC_KEYS)
    write_csv(run_dir / "metrics.csv", history, keys)
    write_csv(run_dir / "steps.csv", step_rows, keys)
    atomic_write_text(run_dir / "metrics.json", json.dumps({"epochs": history}, indent=1))
    meta = {"epoch": str(epoch), "step": str(step), "source": "vilam-viz pretrain"}

    def fill(tmp: Path) -> None:
        save_checkpoint(model, tmp, preset=preset, metadata=meta)
        atomic_torch_save(optimizer.state_dict(), tmp / "optimizer.pt")
        atomic_torch_save(train_state(sampler, step=step), tmp / TRAIN_STATE_NAME)
        atomic_write_text(tmp / "state.json", json.dumps({"epoch": epoch, "step": step}))

    write_epoch(run_dir, epoch, fill, preset.pretrain.keep_checkpoints)
    save_checkpoint(model, run_dir / "model", preset=preset, metadata=meta)


def export_model(model_dir: Path, out_dir: Path, *, half: bool = False) -> Path:
    """Copy a trained model to `out_dir` (optionally stored as float16 to keep it small)."""
    model, _ = load_checkpoint(model_dir)
    preset_path = Path(model_dir) / "config.yaml"
    preset = VanpPreset.model_validate(yaml.safe_load(preset_path.read_text(encoding="utf-8")))
    return save_checkpoint(
        model,
        out_dir,
        preset=preset,
        metadata={
            "source": f"vilam-viz pretrain ({model_dir})",
            "stored_dtype": "float16" if half else "float32",
        },
        dtype=torch.float16 if half else None,
    )
