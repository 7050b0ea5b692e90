"""ViLAM distillation training speed on this CPU: samples/s for the sample configuration.

Runs `train.distill.distill` itself (the real loop: student forward from the cached frozen
stages, loss, backward, AdamW, per-epoch checkpoint) on synthetic samples (random frames and
A_vlm maps: speed does not depend on their content) with the sample teacher
(recordings/models/sample_teacher when present, else a random vanp_small teacher) and the
vilam_small / vilam_no_history presets. Baseline: `distill.cache_frozen=false`, which runs the
whole student backbone on the images every step. Epoch 1 is warm-up; the figure is the mean
of the later epochs. The machine may be shared with other jobs: figures are then depressed.

    .venv/bin/python benchmarks/distill.py [--samples 256] [--epochs 3] [--threads 1,2]
"""

from __future__ import annotations

import os

# OpenMP threads spin while waiting; on a shared machine that costs several-fold, so sleep unless
# the caller set a policy (OMP_WAIT_POLICY=ACTIVE ... to compare). Before torch loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from vilam_viz.config import load_config
from vilam_viz.models import SMALL_PRESET, build_model, load_checkpoint, load_preset
from vilam_viz.models.modeling_vanp import VanpModel, map_size, native_map_size
from vilam_viz.models.modeling_vilam import student_model_config
from vilam_viz.train.distill import distill
from vilam_viz.train.distill_config import NO_HISTORY_PRESET, DistillPreset
from vilam_viz.train.distill_config import SMALL_PRESET as VILAM_SMALL
from vilam_viz.train.distill_data import DistillSamples

ROOT = Path(__file__).resolve().parent.parent
SAMPLE_TEACHER = ROOT / "recordings" / "models" / "sample_teacher"


def teacher_model() -> tuple[VanpModel, str]:
    if (SAMPLE_TEACHER / "model.safetensors").is_file():
        return load_checkpoint(SAMPLE_TEACHER)[0], f"sample teacher ({SAMPLE_TEACHER})"
    cfg = load_preset(preset=SMALL_PRESET).model
    return build_model(cfg).eval(), "random vanp_small teacher (no sample teacher committed)"


def synthetic_samples(teacher: VanpModel, n: int, recordings: int = 4) -> DistillSamples:
    """n samples over `recordings` recordings; each sample's n-frame history is consecutive."""
    g = torch.Generator().manual_seed(0)
    obs = teacher.cfg.obs_len
    h, w = teacher.cfg.image_size
    frames = n + obs  # histories overlap as they do at 4 Hz annotation / 4 Hz history
    images = torch.randint(0, 256, (frames, h, w, 3), generator=g, dtype=torch.uint8)
    history = torch.arange(n)[:, None] + torch.arange(obs)[None, :]
    a_vlm = torch.rand(n, *native_map_size(teacher.cfg), generator=g)
    rec = np.repeat(np.arange(recordings), -(-n // recordings))[:n]
    return DistillSamples(
        [f"synthetic-{i}" for i in range(recordings)],
        images,
        history,
        a_vlm,
        rec,
        np.arange(n, dtype=np.int64),
        {"samples": n},
    )


def run(
    teacher: VanpModel, samples: DistillSamples, preset_path: Path, sets: list[str], epochs: int
) -> tuple[float, float, int]:
    """(train samples/s after warm-up, seconds from start to the first step, train samples)."""
    preset = load_config(
        DistillPreset,
        preset_path,
        [
            f"distill.epochs={epochs}",
            "distill.val_fraction=0",
            "distill.keep_checkpoints=1",
            *sets,
        ],
    )
    size = map_size(student_model_config(teacher.cfg, preset.student))
    # a finer student map (motion_upscale) needs A_vlm at its grid
    if tuple(samples.a_vlm.shape[1:]) != size:
        g = torch.Generator().manual_seed(0)
        samples = dataclasses.replace(samples, a_vlm=torch.rand(len(samples), *size, generator=g))
    stamps: list[float] = []
    t0 = time.perf_counter()

    def on_epoch(_epoch: int, _row: dict[str, float]) -> None:
        stamps.append(time.perf_counter())

    with tempfile.TemporaryDirectory() as tmp:
        result = distill(preset, teacher, samples, Path(tmp), progress=False, on_epoch=on_epoch)
    n = result.samples["train"]
    per_epoch = np.diff(stamps)  # epochs 2.. (epoch 1 includes warm-up)
    first = stamps[0] - t0
    return n / float(per_epoch.mean()), first, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--threads", default="1,2", help="torch thread counts to try, e.g. 1,2")
    args = ap.parse_args()
    teacher, what = teacher_model()
    samples = synthetic_samples(teacher, args.samples)
    cfg = teacher.cfg
    print(
        f"teacher: {what}; ResNet-{cfg.backbone.depth} width {cfg.backbone.width}, "
        f"{cfg.image_height}x{cfg.image_width}, n = {cfg.obs_len}; {args.samples} synthetic "
        f"samples, batch from the preset; OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}, "
        f"{os.cpu_count()} CPUs (shared machine: figures may be "
        "depressed by other jobs)"
    )
    rows = [
        ("vilam_small, frozen stages cached", VILAM_SMALL, []),
        (
            "vilam_small, whole student every step (baseline)",
            VILAM_SMALL,
            ["distill.cache_frozen=false"],
        ),
        ("vilam_no_history, frozen stages cached", NO_HISTORY_PRESET, []),
    ]
    for threads in (int(t) for t in args.threads.split(",")):
        results = {}
        for name, path, sets in rows:
            rate, first, n = run(
                teacher, samples, path, [*sets, f"distill.threads={threads}"], args.epochs
            )
            results[name] = rate
            print(
                f"threads {threads}  {name:50s} {rate:8.1f} samples/s  "
                f"(epoch 1 incl. set-up {first:.1f} s, {n} samples)"
            )
        base = results[rows[1][0]]
        print(
            f"threads {threads}  cache speed-up over the baseline: {results[rows[0][0]] / base:.1f}x"
        )


if __name__ == "__main__":
    main()
