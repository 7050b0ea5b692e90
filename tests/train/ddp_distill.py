"""A tiny distillation run for the torchrun test: `python ddp_distill.py OUT` trains in one
process, `torchrun --nproc-per-node 2 ddp_distill.py OUT` on two ranks (gloo, CPU). The data are
made here from a seed (smooth random images, painted A_vlm maps), so every rank sees the same.

One launch may train several runs from scratch, one after another (each process pays ~7 s of
imports before it trains, so the tests launch fewer): `alone=OUT` is trained by rank 0 by itself
as a one-process run (the group is not used: `WORLD_SIZE` reads 1 for it), `pretrain=OUT` is the
pretraining run of tests/train/ddp_pretrain.py, and `...@K` stops every rank after epoch K's
checkpoint (as a kill would leave the run; the launch goes on to its next run). The launch exits
0 when every run finished or stopped where it was told to."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from tests.train import ddp_pretrain
from tests.train.ddp_pretrain import Stopped
from vilam_viz.models.configuration_vanp import StudentConfig, VanpConfig
from vilam_viz.models.modeling_vanp import VanpModel, native_map_size
from vilam_viz.train.distill import distill
from vilam_viz.train.distill_config import DistillConfig, DistillPreset
from vilam_viz.train.distill_data import DistillSamples


def tiny_teacher() -> VanpModel:
    cfg = VanpConfig.model_validate(
        {
            "backbone": {"depth": 18, "width": 8, "zero_init_residual": False},
            "feature_size": 32,
            # no dropout: two ranks cannot draw one process's masks, everything else is exact
            "history": {"nhead": 2, "dim_feedforward": 64, "num_layers": 1, "dropout": 0.0},
            "action": {"d_model": 16, "nhead": 2, "dim_feedforward": 32, "num_layers": 1},
            "projector": {"hidden_dim": 32, "out_dim": 32},
            "inference": {"precision": "float32", "channels_last": False},
            "obs_len": 3,
            "seed": 3,
        }
    )
    return VanpModel(cfg).eval()


def samples(teacher: VanpModel, n_frames: int = 30) -> DistillSamples:
    g = torch.Generator().manual_seed(11)
    h, w = teacher.cfg.image_size
    coarse = torch.rand(n_frames, 3, 6, 8, generator=g)
    images = torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear")
    images = (images * 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous()  # (F, H, W, 3)
    n = teacher.cfg.obs_len
    per = n_frames // 2  # two recordings of 15 frames
    hist, rec = [], []
    for k in range(2):
        for i in range(n - 1, per):
            hist.append([k * per + i - n + 1 + j for j in range(n)])
            rec.append(k)
    mh, mw = native_map_size(teacher.cfg)
    a_vlm = torch.zeros(len(hist), mh, mw)
    cols = torch.randint(0, 3, (len(hist),), generator=g)
    for s, c in enumerate(cols.tolist()):  # one crowded frontier third per sample
        a_vlm[s, :, c * mw // 3 : (c + 1) * mw // 3] = 0.8
    return DistillSamples(
        ["rec-a", "rec-b"],
        images,
        torch.tensor(hist, dtype=torch.int64),
        a_vlm,
        np.array(rec, dtype=np.int64),
        np.arange(len(hist), dtype=np.int64) * 100_000_000,
        {"frames": n_frames, "recordings": 2, "samples": len(hist)},
    )


def preset() -> DistillPreset:
    student = StudentConfig(rank=4, alpha=8.0, dropout=0.0, attention="history", use_history=True)
    d = DistillConfig.model_validate(
        {
            "lambda_vlm": 0.5,
            "epochs": 2,
            "batch_size": 5,  # 13 training samples: batches of 5, 5, 3 (ranks get 3+2, 2+1)
            "lr": 5e-3,
            "warmup_steps": 1,
            "val_recordings": ["rec-b"],
            "seed": 0,
            "threads": 1,
        }
    )
    return DistillPreset(student=student, distill=d)


def main(out: Path, stop_after: int | None) -> None:
    """Train into `out`; `stop_after` = k: every rank stops after epoch k's checkpoint (raises
    `Stopped`)."""

    def stop(epoch: int, _row: dict[str, float]) -> None:
        if epoch == stop_after:
            raise Stopped(epoch)

    teacher = tiny_teacher()
    distill(preset(), teacher, samples(teacher), out, progress=False, on_epoch=stop)


@contextlib.contextmanager
def _one_process() -> Iterator[None]:
    """The block sees a world of one (`distill` then trains without the process group)."""
    world = os.environ.get("WORLD_SIZE")
    os.environ["WORLD_SIZE"] = "1"
    try:
        yield
    finally:
        if world is not None:
            os.environ["WORLD_SIZE"] = world


def main_many(specs: list[str]) -> None:
    """Train the runs `specs` names (`OUT`, `alone=OUT`, `pretrain=OUT`, each maybe `@K`) in
    order, in this launch."""
    torch.set_num_threads(1)  # the distillation preset's `threads`; pretraining's too
    # joined here once for several runs; a single run leaves it to `distill` (joins, leaves)
    group = int(os.environ.get("WORLD_SIZE", "1")) > 1 and len(specs) > 1
    if group:
        dist.init_process_group("gloo")
    try:
        for spec in specs:
            kind, _, rest = spec.rpartition("=")
            out, _, k = rest.partition("@")
            stop_after = int(k) if k else None
            try:
                if kind == "pretrain":
                    ddp_pretrain.main(Path(out), stop_after)
                elif kind != "alone":
                    main(Path(out), stop_after)
                elif os.environ.get("RANK", "0") == "0":
                    with _one_process():
                        main(Path(out), stop_after)
            except Stopped:
                pass  # every rank stopped after the same epoch's checkpoint: on to the next run
            if group:
                dist.barrier()  # e.g. the other ranks wait for rank 0's run `alone=`
    finally:
        if group:
            dist.destroy_process_group()


if __name__ == "__main__":
    main_many(sys.argv[1:])
