"""Distillation and pretraining under torchrun: two gloo processes on the CPU, each training on
its share of every batch, give the one-process run with the same global batch (to float
tolerance); only rank 0 writes the run; a two-process run stopped after an epoch resumes to the
uninterrupted run. Real torch models, real `torch.distributed.run` processes (the runs
themselves: tests/train/ddp_distill.py, tests/train/ddp_pretrain.py)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from tests.conftest import ROOT

SCRIPT = Path(__file__).with_name("ddp_distill.py")
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}

# one xdist worker runs the module: both tests read the runs of its two launches
pytestmark = pytest.mark.xdist_group("train-ddp")


def _run(*runs: str | Path) -> subprocess.CompletedProcess[str]:
    """One `torchrun` launch of two ranks training `runs` (see tests/train/ddp_distill.py)."""
    launcher = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2",
    ]  # fmt: skip
    return subprocess.run(
        [*launcher, str(SCRIPT), *map(str, runs)],
        cwd=ROOT, capture_output=True, text=True, timeout=300, env=ENV,
    )  # fmt: skip


def _steps(run: Path) -> list[dict[str, float]]:
    with (run / "steps.csv").open() as fh:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def _adapters(run: Path, epoch: int) -> dict[str, torch.Tensor]:
    return load_file(
        str(run / "checkpoints" / f"epoch-{epoch:04d}" / "adapters" / "adapters.safetensors")
    )


def _close(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], atol: float) -> None:
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=atol, rtol=0, msg=k)


@dataclass(frozen=True)
class Launches:
    """The module's two torchrun launches and the runs they trained (see `launches`)."""

    first: subprocess.CompletedProcess[str]
    resumed: subprocess.CompletedProcess[str]
    one: Path
    two: Path
    part: Path
    whole: Path
    pretrain_part: Path


@pytest.fixture(scope="module")
def launches(tmp_path_factory: pytest.TempPathFactory) -> Launches:
    """Five runs from scratch in one launch (a launch's processes cost ~7 s of imports each):
    distillation `one` trained by rank 0 alone as a one-process run, `two` on both ranks, `part`
    on both ranks stopped after epoch 1; pretraining `whole` on both ranks and `pretrain_part`
    stopped after epoch 1. Then a fresh launch resumes both stopped runs."""
    root = tmp_path_factory.mktemp("ddp")
    one, two, part = root / "one", root / "two", root / "part"
    whole, pretrain_part = root / "whole", root / "pretrain-part"
    first = _run(
        f"alone={one}", two, f"{part}@1", f"pretrain={whole}", f"pretrain={pretrain_part}@1"
    )
    assert first.returncode == 0, first.stderr
    # each stopped run stopped on every rank right after epoch 1's checkpoint
    for run in (part, pretrain_part):
        assert (run / "checkpoints" / "epoch-0001" / "state.json").is_file()
        assert not (run / "checkpoints" / "epoch-0002").exists()
    resumed = _run(part, f"pretrain={pretrain_part}")
    return Launches(first, resumed, one, two, part, whole, pretrain_part)


@pytest.mark.slow
def test_two_gloo_ranks_equal_one_process_and_resume_exactly(launches: Launches) -> None:
    """Distillation: `one` (rank 0 alone, a one-process run) equals `two` (both ranks) to float
    tolerance; `part` (both ranks, stopped after epoch 1, resumed by a fresh launch) equals
    `two` bit for bit. The runs are the module's launches' (`launches`)."""
    one, two, part = launches.one, launches.two, launches.part
    s1, s2 = _steps(one), _steps(two)
    assert len(s1) == len(s2) == 6  # 2 epochs of batches 5, 5, 3 (ranks: 3+2, 3+2, 2+1)
    for a, b in zip(s1, s2, strict=True):  # the whole batch's loss terms, step by step
        assert a["step"] == b["step"] and a["lr"] == b["lr"]
        for k in ("loss", "teacher", "vlm"):
            assert b[k] == pytest.approx(a[k], rel=1e-5, abs=1e-7), (a["step"], k)
    # the trained adapters: AdamW's first steps divide by |g|, so rounding differences in
    # the smallest gradients grow to ~1e-5; anything wrong in the sharding is ~1e-3
    _close(_adapters(one, 2), _adapters(two, 2), atol=1e-4)
    m1 = json.loads((one / "metrics.json").read_text())["epochs"]
    m2 = json.loads((two / "metrics.json").read_text())["epochs"]
    for a, b in zip(m1, m2, strict=True):
        assert b["val_loss"] == pytest.approx(a["val_loss"], rel=1e-5)
        assert b["cos_vilam_vlm"] == pytest.approx(a["cos_vilam_vlm"], rel=1e-5)
    # rank 0 alone wrote the run: one set of files, nothing half-written left
    assert sorted(p.name for p in (two / "checkpoints").iterdir()) == ["epoch-0001", "epoch-0002"]
    assert not list(two.rglob("*.tmp"))
    # stopped on both ranks after epoch 1's checkpoint, then run again: resumes to the same run
    assert launches.resumed.returncode == 0, launches.resumed.stderr
    _close(_adapters(part, 1), _adapters(two, 1), atol=0)  # the checkpoint it resumed from
    # bit for bit, as one process (tests/train/test_resume.py); before the student's frozen
    # attention weights were pinned (peft's merge/unmerge moved them) it was ~1e-8 off
    _close(_adapters(part, 2), _adapters(two, 2), atol=0)
    for a, b in zip(_steps(part), s2, strict=True):
        assert a["step"] == b["step"] and a["loss"] == b["loss"]


@pytest.mark.slow
def test_pretraining_on_two_gloo_ranks_writes_once_and_resumes(launches: Launches) -> None:
    """VANP pretraining under torchrun (VICReg over the gathered batch): rank 0 alone writes
    the run `whole`, and `pretrain_part`, stopped after epoch 1 and resumed by a fresh launch,
    ends equal to it. The runs are the module's launches' (`launches`)."""
    whole, part = launches.whole, launches.pretrain_part
    steps = _steps(whole)
    assert [int(r["epoch"]) for r in steps] == [1] * 4 + [2] * 4  # 32 samples, batches of 8
    assert all(torch.isfinite(torch.tensor(r["loss"])) for r in steps)
    assert sorted(q.name for q in (whole / "checkpoints").iterdir()) == ["epoch-0001", "epoch-0002"]
    assert (whole / "model" / "model.safetensors").is_file() and not list(whole.rglob("*.tmp"))
    assert launches.resumed.returncode == 0, launches.resumed.stderr
    a = load_file(str(whole / "model" / "model.safetensors"))
    b = load_file(str(part / "model" / "model.safetensors"))
    _close(a, b, atol=0)
    for x, y in zip(_steps(part), steps, strict=True):
        assert x["step"] == y["step"] and x["loss"] == y["loss"]
