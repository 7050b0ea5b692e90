"""A training run directory: epoch checkpoints written whole or not at all, resume from the newest,
curves as CSV."""

# A training run directory, shared by pretraining and distillation: epoch checkpoints written whole
# or not at all, the newest complete one found for resume, the last few kept, and the per-epoch and
# per-step curves as CSV. Under torchrun only rank 0 calls the writers.

from __future__ import annotations

import csv
import io
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from pydantic import BaseModel

from vilam_viz.config import atomic_folder, atomic_target, atomic_write_text, read_yaml
from vilam_viz.errors import TrainError
from vilam_viz.rundirs import CONFIG_NAME

__all__ = [
    "atomic_torch_save",
    "check_resumable",
    "epoch_dir",
    "latest_checkpoint",
    "read_rows",
    "refuse_fresh_over",
    "write_csv",
    "write_epoch",
]


def check_resumable(run_dir: Path, section: str, current: BaseModel, *, missing_ok: bool) -> None:
    """Refuse to resume a run started with another `section` of its config (e.g. 'model');
    other training settings (more epochs) may change. `missing_ok`: no stored config is fine."""
    stored_path = Path(run_dir) / CONFIG_NAME
    if missing_ok and not stored_path.is_file():
        return
    stored = read_yaml(stored_path) if stored_path.is_file() else {}
    if stored.get(section) != current.model_dump(mode="json"):
        raise TrainError(
            f"{stored_path}: the run was started with another {section} config; use a new --out "
            f"or the same {section} settings to resume"
        )


def epoch_dir(run_dir: Path, epoch: int) -> Path:
    """The folder of epoch `epoch`'s checkpoint (`checkpoints/epoch-NNNN`)."""
    return Path(run_dir) / "checkpoints" / f"epoch-{epoch:04d}"


def latest_checkpoint(run_dir: Path) -> tuple[int, Path] | None:
    """(epoch, dir) of the newest complete epoch checkpoint in a run directory."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return None
    done = []
    for d in root.iterdir():
        if d.is_dir() and d.name.startswith("epoch-") and (d / "state.json").is_file():
            try:
                done.append((int(d.name.removeprefix("epoch-")), d))
            except ValueError:
                continue
    return max(done) if done else None


def refuse_fresh_over(run_dir: Path, resume: bool) -> tuple[int, Path] | None:
    """The checkpoint to resume from; a TrainError when there is one and `resume` is off."""
    last = latest_checkpoint(run_dir)
    if last is not None and not resume:
        raise TrainError(
            f"{run_dir}: already holds checkpoints (epoch {last[0]}); resume it or choose another --out"
        )
    return last


def write_csv(path: Path, rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> None:
    """Write `rows` (the `keys` columns) as CSV, atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(keys), extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def read_rows(path: Path) -> list[dict[str, float]]:
    """The rows of a CSV of numbers (empty when the file is missing)."""
    if not Path(path).is_file():
        return []
    with Path(path).open(encoding="utf-8") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def atomic_torch_save(obj: Any, path: Path) -> None:
    """`torch.save` under a temporary name, renamed when complete."""
    with atomic_target(Path(path)) as tmp:
        torch.save(obj, tmp)


def write_epoch(run_dir: Path, epoch: int, fill: Callable[[Path], None], keep: int) -> Path:
    """`fill(folder)` writes an epoch's files (ending with state.json) into a temporary folder,
    which is then renamed to `checkpoints/epoch-NNNN`; all but the newest `keep` are removed."""
    ckpt = epoch_dir(run_dir, epoch)
    with atomic_folder(ckpt) as tmp:  # the epoch appears complete or not at all
        fill(tmp)
    done = sorted(
        int(d.name.removeprefix("epoch-"))
        for d in ckpt.parent.iterdir()
        if d.name.startswith("epoch-")
    )
    for old in done[:-keep]:
        shutil.rmtree(epoch_dir(run_dir, old), ignore_errors=True)
    return ckpt
