"""Distillation under torchrun: two gloo processes on the CPU, each training on its share of
every batch, give the one-process run with the same global batch (to float tolerance); only
rank 0 writes the run; a two-process run stopped after an epoch resumes to the uninterrupted run. Real torch
models, real `torch.distributed.run` processes (the run itself: tests/train/ddp_distill.py)."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from tests.conftest import ROOT

SCRIPT = Path(__file__).with_name("ddp_distill.py")
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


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


@pytest.mark.slow
def test_two_gloo_ranks_equal_one_process_and_resume_exactly(tmp_path: Path) -> None:
    """Three runs from scratch in one launch (a launch's processes cost ~7 s of imports each):
    `one` trained by rank 0 alone as a one-process run, `two` on both ranks, `part` on both
    ranks stopped after epoch 1 (which ends the launch); then a fresh launch resumes `part`."""
    one, two, part = tmp_path / "one", tmp_path / "two", tmp_path / "part"
    stopped = _run(f"alone={one}", two, f"{part}@1")
    assert stopped.returncode != 0 and re.search(r"exitcode\s*:\s*3\b", stopped.stderr), (
        stopped.stderr  # ended by the stop (exit code 3), not by an error before it
    )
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
    assert not (part / "checkpoints" / "epoch-0002").exists()
    resumed = _run(part)
    assert resumed.returncode == 0, resumed.stderr
    _close(_adapters(part, 1), _adapters(two, 1), atol=0)  # the checkpoint it resumed from
    # bit for bit, as one process (tests/train/test_resume.py); before the student's frozen
    # attention weights were pinned (peft's merge/unmerge moved them) it was ~1e-8 off
    _close(_adapters(part, 2), _adapters(two, 2), atol=0)
    for a, b in zip(_steps(part), s2, strict=True):
        assert a["step"] == b["step"] and a["loss"] == b["loss"]


@pytest.mark.slow
def test_pretraining_on_two_gloo_ranks_writes_once_and_resumes(tmp_path: Path) -> None:
    """VANP pretraining under torchrun (VICReg over the gathered batch): rank 0 alone writes
    the run, and a run stopped after epoch 1 resumes to the uninterrupted one."""
    script = SCRIPT.with_name("ddp_pretrain.py")
    launcher = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2"]

    def run(*runs: str | Path) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [*launcher, str(script), *map(str, runs)],
            cwd=ROOT, capture_output=True, text=True, timeout=300, env=ENV,
        )  # fmt: skip

    whole, part = tmp_path / "whole", tmp_path / "part"
    # both from scratch in one launch (its processes cost seconds of imports each); `part`
    # stops every rank after epoch 1, which ends the launch
    p = run(whole, f"{part}@1")
    assert p.returncode != 0 and re.search(r"exitcode\s*:\s*3\b", p.stderr), p.stderr
    steps = _steps(whole)
    assert [int(r["epoch"]) for r in steps] == [1] * 4 + [2] * 4  # 32 samples, batches of 8
    assert all(torch.isfinite(torch.tensor(r["loss"])) for r in steps)
    assert sorted(q.name for q in (whole / "checkpoints").iterdir()) == ["epoch-0001", "epoch-0002"]
    assert (whole / "model" / "model.safetensors").is_file() and not list(whole.rglob("*.tmp"))
    assert not (part / "checkpoints" / "epoch-0002").exists()
    p = run(part)
    assert p.returncode == 0, p.stderr
    a = load_file(str(whole / "model" / "model.safetensors"))
    b = load_file(str(part / "model" / "model.safetensors"))
    _close(a, b, atol=0)
    for x, y in zip(_steps(part), steps, strict=True):
        assert x["step"] == y["step"] and x["loss"] == y["loss"]
