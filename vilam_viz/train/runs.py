"""A training run directory: epoch checkpoints written whole or not at all, resume from the newest,
curves as CSV."""

# A training run directory, shared by pretraining and distillation: epoch checkpoints written whole
# or not at all, the newest complete one found for resume, the last few kept, and the per-epoch and
# per-step curves as CSV. Under torchrun only rank 0 calls the writers.
#
# Resume is bit-exact (docs/reliability.md, "Resume after a kill"): a checkpoint holds the weights
# (safetensors), the optimizer and scheduler states, and `train_state.pt` with the random streams
# (torch CPU and CUDA, numpy's global, Python's `random`) and the sampler (the finished epoch's
# seed, order and position); `torch.save` of tensors, ints, floats, lists and dicts only, so it
# loads with `weights_only=True`. Training itself draws its sample order, dropout and augmentation
# from streams seeded by (seed, epoch, rank) at each epoch's start, so what runs between epochs
# (validation, checkpointing, a resume) cannot shift them; the saved streams restore everything else
# that draws from the global generators.

from __future__ import annotations

import csv
import io
import logging
import random
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import BaseModel

from vilam_viz.config import atomic_folder, atomic_target, atomic_write_text, read_yaml
from vilam_viz.errors import TrainError
from vilam_viz.rundirs import CONFIG_NAME

__all__ = [
    "TRAIN_STATE_NAME",
    "atomic_torch_save",
    "check_resumable",
    "epoch_dir",
    "epoch_order",
    "latest_checkpoint",
    "load_train_state",
    "read_rows",
    "refuse_fresh_over",
    "restore_rng",
    "rng_state",
    "sampler_state",
    "train_state",
    "write_csv",
    "write_epoch",
]

TRAIN_STATE_NAME = "train_state.pt"
TRAIN_STATE_FORMAT = "vilam-viz/train-state-1"
log = logging.getLogger(__name__)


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


def epoch_order(seed: int, epoch: int, n: int) -> np.ndarray:
    """The sample order of `epoch`: a permutation of range(n) drawn from its own stream
    (seed·1000 + epoch), the same on every rank and in a resumed run."""
    return np.random.default_rng(seed * 1000 + epoch).permutation(n)


def rng_state() -> dict[str, Any]:
    """The global random streams as tensors, ints, floats and lists (`weights_only` loadable):
    torch's CPU generator, each initialised CUDA device's, numpy's legacy global, Python's."""
    _name, key, pos, has_gauss, gauss = np.random.get_state()
    version, internal, py_gauss = random.getstate()
    cuda = torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else []
    return {
        "torch": torch.get_rng_state(),
        "cuda": list(cuda),
        "numpy": {
            "key": torch.from_numpy(np.asarray(key, dtype=np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        },
        "python": {"version": int(version), "state": list(internal), "gauss": py_gauss},
    }


def restore_rng(state: dict[str, Any]) -> None:
    """Put back the streams `rng_state` saved (CUDA ones only where CUDA is in use)."""
    torch.set_rng_state(state["torch"])
    if state["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    key = n["key"].numpy().astype(np.uint32)
    np.random.set_state(("MT19937", key, n["pos"], n["has_gauss"], n["gauss"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss"]))


def sampler_state(seed: int, epoch: int, order: np.ndarray, position: int) -> dict[str, Any]:
    """Where the sampler stands: the epoch's stream seed, its order and the samples consumed."""
    return {
        "seed": seed * 1000 + epoch,
        "epoch": epoch,
        "order": torch.from_numpy(np.asarray(order, dtype=np.int64)),
        "position": int(position),
    }


def load_train_state(ckpt: Path, order_now: np.ndarray | None = None) -> dict[str, Any] | None:
    """`train_state.pt` of a checkpoint (None for one written before it existed), its random
    streams restored. With `order_now` (the checkpointed epoch's order recomputed on today's
    data) a warning says when the data differ, as the resumed run then cannot equal the
    uninterrupted one."""
    path = Path(ckpt) / TRAIN_STATE_NAME
    if not path.is_file():
        log.warning("%s: no %s (an older checkpoint); resuming without it", ckpt, TRAIN_STATE_NAME)
        return None
    try:
        state: dict[str, Any] = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # damaged, or not only tensors and plain values: one line
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise TrainError(f"{path}: unreadable training state ({first})") from err
    if not isinstance(state, dict) or state.get("format") != TRAIN_STATE_FORMAT:
        raise TrainError(f"{path}: not a {TRAIN_STATE_FORMAT} file")
    restore_rng(state["rng"])
    sampler = state["sampler"]
    if order_now is not None and not torch.equal(
        sampler["order"], torch.from_numpy(np.asarray(order_now, dtype=np.int64))
    ):
        log.warning(
            "%s: the training samples differ from the run's (another sample order for epoch "
            "%d): the resumed run will not equal an uninterrupted one",
            ckpt,
            sampler["epoch"],
        )
    return state


def train_state(sampler: dict[str, Any], **extra: Any) -> dict[str, Any]:
    """What `train_state.pt` holds: the format, the random streams now, the sampler, `extra`."""
    return {"format": TRAIN_STATE_FORMAT, "rng": rng_state(), "sampler": sampler, **extra}
