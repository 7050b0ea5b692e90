"""Bit-exact resume: `vilam-viz distill` and `vilam-viz pretrain` killed with SIGKILL right after
their epoch-1 checkpoint and run again end equal (torch.equal on every tensor) to uninterrupted
runs, which equal each other; the training state a checkpoint holds loads with weights_only and
restores the random streams. Real subprocesses, real generated recordings, tiny models."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from tests.conftest import ROOT
from vilam_viz.errors import TrainError
from vilam_viz.train.runs import (
    TRAIN_STATE_NAME,
    atomic_torch_save,
    load_train_state,
    sampler_state,
    train_state,
)

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}

# one xdist worker runs the module: both kill/resume tests read the processes of `runs`
pytestmark = pytest.mark.xdist_group("train-resume")

EPOCHS = 3  # killed after epoch 1; the third epoch leaves the kill an epoch of margin
SMALL_CAMERA = [
    "camera.width=160",
    "camera.height=120",
    "camera.fx=154",
    "camera.fy=154",
    "camera.cx=80",
    "camera.cy=60",
    "lidar.beams=31",
]
TINY_MODEL = """
  feature_size: 32
  backbone: {depth: 18, width: 8, zero_init_residual: false}
  history: {nhead: 2, dim_feedforward: 64, num_layers: 1, dropout: 0.1}
  action: {d_model: 16, nhead: 2, dim_feedforward: 32, num_layers: 1}
  projector: {hidden_dim: 32, out_dim: 32}
  inference: {precision: float32, channels_last: false}
"""


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "vilam_viz", *args]


def _in_one_process(each: Path, *commands: list[str]) -> list[str]:
    """The `vilam-viz` commands `commands` (each as `_cli` builds it) run one after another in
    one process (tests/train/cli_runs.py: a process pays seconds of imports before it trains),
    command k's stderr in `each`/k.stderr and its exit code in `each`/k.rc."""
    args: list[str] = []
    for cmd in commands:
        assert cmd[:3] == _cli()
        args += [*(["--then"] if args else []), *cmd[3:]]
    each.mkdir(parents=True, exist_ok=True)
    return [
        sys.executable,
        str(Path(__file__).with_name("cli_runs.py")),
        "--each",
        str(each),
        *args,
    ]


def _ended(each: Path, k: int) -> str:
    """Command k of an `_in_one_process` process ended with exit code 0; its stderr."""
    err = (each / f"{k}.stderr").read_text()
    assert (each / f"{k}.rc").read_text() == "0", err
    return err


def _run(cmd: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)


def _killed_after_epoch_1(cmd: list[str], run: Path) -> str:
    """Start `cmd`, SIGKILL it as soon as the epoch-1 checkpoint of `run` is complete (state.json
    is written last, inside a folder renamed into place whole); its stderr."""
    marker = run / "checkpoints" / "epoch-0001" / "state.json"
    err_file = run.with_name(f"{run.name}.stderr")  # a file: a full pipe would block it
    with err_file.open("w") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=err)
        deadline = time.monotonic() + 600
        while not marker.is_file():
            if proc.poll() is not None:
                pytest.fail(f"ended before its epoch-1 checkpoint: {err_file.read_text()}")
            if time.monotonic() > deadline:
                proc.kill()
                pytest.fail("no epoch-1 checkpoint within 600 s")
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not (run / "checkpoints" / f"epoch-{EPOCHS:04d}").exists()  # it did not finish
    return err_file.read_text()


def _resumed(cmd: list[str]) -> str:
    r = _run(cmd)
    assert r.returncode == 0, r.stderr
    return _says_resumed(r.stderr)


def _says_resumed(stderr: str) -> str:
    err = " ".join(stderr.split())
    assert "(after epoch 1)" in err or "(after epoch 2)" in err, err
    return err


def _equal_tensors(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys() and a
    unequal = [k for k in a if not torch.equal(a[k], b[k])]
    assert not unequal, unequal


def _equal_optimizers(a: Path, b: Path) -> None:
    oa, ob = (torch.load(p, weights_only=True) for p in (a, b))
    assert oa["state"].keys() == ob["state"].keys() and oa["state"]
    for k in oa["state"]:
        assert oa["state"][k].keys() == ob["state"][k].keys()
        for name, value in oa["state"][k].items():
            assert torch.equal(torch.as_tensor(value), torch.as_tensor(ob["state"][k][name]))


# --- distill ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def distill_data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path | list[Path]]:
    """Two short generated crowd recordings, their oracle annotations and a tiny teacher."""
    from vilam_viz.config import dump_config
    from vilam_viz.models.checkpoint import save_checkpoint
    from vilam_viz.models.configuration_vanp import VanpConfig, VanpPreset
    from vilam_viz.models.modeling_vanp import VanpModel
    from vilam_viz.sim import generate_recording
    from vilam_viz.vlm.annotate import annotate_recordings
    from vilam_viz.vlm.config import VlmConfig

    root = tmp_path_factory.mktemp("resume-distill")
    bags = [
        generate_recording(4, s, root / f"s4_{s}.bag", duration_s=4.0, sets=SMALL_CAMERA)
        for s in (0, 1)
    ]
    vlm = VlmConfig(every_s=0.15)  # the ground-truth oracle
    annotate_recordings(bags, vlm, root / "annotations.jsonl")
    dump_config(vlm, root / "annotations.config.yaml")
    import yaml

    cfg = VanpConfig.model_validate({**yaml.safe_load(TINY_MODEL), "seed": 3})
    teacher = VanpModel(cfg).eval()
    save_checkpoint(teacher, root / "teacher", preset=VanpPreset(model=cfg))
    return {"bags": bags, "ann": root / "annotations.jsonl", "teacher": root / "teacher"}


def _distill_cmd(data: dict[str, Path | list[Path]], out: Path) -> list[str]:
    # the sample preset (a motion student, LoRA dropout 0.05, LoRA on the history Transformer's
    # attention) on one thread; 27 training samples in batches of 4: 7 steps an epoch
    return _cli(
        "distill",
        "--config",
        "configs/models/vilam_small.yaml",
        "--teacher",
        str(data["teacher"]),
        "--annotations",
        str(data["ann"]),
        *[str(b) for b in data["bags"]],  # type: ignore[union-attr]
        "--out",
        str(out),
        "--no-merged",
        "--set",
        f"distill.epochs={EPOCHS}",
        "--set",
        "distill.batch_size=4",
        "--set",
        "distill.warmup_steps=2",
    )


def _adapters(run: Path, where: str) -> dict[str, torch.Tensor]:
    return load_file(str(run / where / "adapters.safetensors"))


# --- pretrain -----------------------------------------------------------------------------


def _pretrain_bag(path: Path) -> Path:
    """10 s of a robot driving a curve through a patterned world, camera and odometry at 8 Hz."""
    from vilam_viz.recording import write_frames
    from vilam_viz.recording.frame import Frame, LazyImage
    from vilam_viz.types import Pose2D

    hz, frames = 8.0, []
    x = y = yaw = 0.0
    cols = np.linspace(0.5, -0.5, 80)[None, :]
    rows = np.linspace(0.0, 1.0, 60)[:, None]
    for i in range(80):
        bearing = yaw + cols
        rgb = np.stack(
            np.broadcast_arrays(
                0.5 + 0.5 * np.sin(4 * bearing + 0.7 * x) + 0 * rows,
                0.5 + 0.5 * np.cos(3 * bearing - 0.9 * y + 4 * rows),
                rows * (0.6 + 0.4 * np.sin(x + y)) + 0 * cols,
            ),
            axis=-1,
        )
        image = LazyImage.from_rgb((rgb * 255).astype(np.uint8))
        frames.append(Frame(index=i, stamp_ns=10**9 + round(i * 1e9 / hz), image=image,
                            pose=Pose2D(x, y, yaw)))  # fmt: skip
        v, om = 0.8 + 0.3 * np.sin(0.06 * i), 0.6 * np.sin(0.05 * i + 1.0)
        x, y, yaw = x + v * np.cos(yaw) / hz, y + v * np.sin(yaw) / hz, yaw + om / hz
    return write_frames(path, frames, "ros1")


def _pretrain_cmd(bag: Path, cfg: Path, out: Path) -> list[str]:
    return _cli("pretrain", "--config", str(cfg), str(bag), "--out", str(out))


def _pretrain_config(path: Path) -> Path:
    # 15 samples in batches of 4: 3 steps an epoch, with augmentation and dropout 0.1
    path.write_text(
        f"model:\n  image_height: 56\n  image_width: 72\n{TINY_MODEL}"
        f"pretrain: {{epochs: {EPOCHS}, batch_size: 4}}\n"
    )
    return path


# --- the runs both kill/resume tests check ------------------------------------------------


@dataclass(frozen=True)
class Runs:
    """The runs of `runs`: distill and pretrain `a`, `b` (uninterrupted) and `c` (killed,
    resumed), the pretraining inputs, and the two processes' per-command stderr folders."""

    distill: dict[str, Path]
    pretrain: dict[str, Path]
    bag: Path
    cfg: Path
    first: Path
    second: Path


@pytest.fixture(scope="module")
def runs(
    distill_data: dict[str, Path | list[Path]], tmp_path_factory: pytest.TempPathFactory
) -> Runs:
    """Two processes of several commands each (tests/train/cli_runs.py: a process pays seconds
    of imports before it trains). The first trains distill `a`, `b` and pretrain `a`, `b` from
    scratch, then distill `c`, SIGKILLed after its epoch-1 checkpoint. The second, a fresh
    process, resumes distill `c` (its first command), then trains pretrain `c` from scratch,
    SIGKILLed after its epoch-1 checkpoint; the pretrain test resumes that in a third."""
    root = tmp_path_factory.mktemp("resume-runs")
    d = {n: root / f"distill-{n}" for n in "abc"}
    p = {n: root / f"pretrain-{n}" for n in "abc"}
    bag = _pretrain_bag(root / "drive.bag")
    cfg = _pretrain_config(root / "tiny.yaml")
    out = Runs(d, p, bag, cfg, root / "first", root / "second")
    first = [
        *(_distill_cmd(distill_data, d[n]) for n in "ab"),
        *(_pretrain_cmd(bag, cfg, p[n]) for n in "ab"),
        _distill_cmd(distill_data, d["c"]),
    ]
    _killed_after_epoch_1(_in_one_process(out.first, *first), d["c"])
    second = [_distill_cmd(distill_data, d["c"]), _pretrain_cmd(bag, cfg, p["c"])]
    _killed_after_epoch_1(_in_one_process(out.second, *second), p["c"])
    return out


@pytest.mark.slow
def test_distill_killed_after_epoch_1_resumes_to_the_uninterrupted_run(runs: Runs) -> None:
    """`a` and `b` from scratch, then `c` killed after epoch 1, in one process; `c` resumed in a
    fresh process (the first command of `runs`' second) ends equal to `a`, and `a` to `b`."""
    a, b, c = (runs.distill[n] for n in "abc")
    last = f"checkpoints/epoch-{EPOCHS:04d}"
    for k, run in enumerate((a, b)):  # finished before `c` started
        _ended(runs.first, k)
        assert (run / last / "state.json").is_file() and (run / "summary.json").is_file()
    _equal_tensors(_adapters(a, f"{last}/adapters"), _adapters(b, f"{last}/adapters"))
    _says_resumed(_ended(runs.second, 0))
    # (before the frozen attention weights were pinned, these were 2.2e-5 apart)
    _equal_tensors(_adapters(a, f"{last}/adapters"), _adapters(c, f"{last}/adapters"))
    _equal_tensors(_adapters(a, "best"), _adapters(c, "best"))
    _equal_optimizers(a / last / "optimizer.pt", c / last / "optimizer.pt")
    for name in ("steps.csv", "metrics.csv"):
        assert (a / name).read_text() == (c / name).read_text(), name
    state = torch.load(c / last / TRAIN_STATE_NAME, weights_only=True)
    assert state["sampler"]["epoch"] == EPOCHS and state["sampler"]["position"] == 27


@pytest.mark.slow
def test_pretrain_killed_after_epoch_1_resumes_to_the_uninterrupted_run(runs: Runs) -> None:
    """`a` and `b` from scratch in one process (after the distill runs), `c` from scratch in
    another, killed after epoch 1 (`runs`); `c` resumed in a fresh process here ends equal to
    `a`, and `a` to `b`."""
    a, b, c = (runs.pretrain[n] for n in "abc")
    for k in (2, 3):  # `a` and `b` ended
        assert "(from scratch) on 15 samples" in " ".join(_ended(runs.first, k).split())
    weights = "model/model.safetensors"
    _equal_tensors(load_file(str(a / weights)), load_file(str(b / weights)))
    _resumed(_pretrain_cmd(runs.bag, runs.cfg, c))
    last = f"checkpoints/epoch-{EPOCHS:04d}"
    _equal_tensors(load_file(str(a / weights)), load_file(str(c / weights)))
    _equal_tensors(
        load_file(str(a / last / "model.safetensors")),
        load_file(str(c / last / "model.safetensors")),
    )
    _equal_optimizers(a / last / "optimizer.pt", c / last / "optimizer.pt")
    for name in ("steps.csv", "metrics.csv", "metrics.json"):
        assert (a / name).read_text() == (c / name).read_text(), name


# --- the training state -------------------------------------------------------------------


def _draws() -> tuple[torch.Tensor, np.ndarray, float]:
    return torch.rand(5), np.random.rand(5), random.random()


def test_train_state_restores_every_stream_and_loads_weights_only(tmp_path: Path) -> None:
    torch.manual_seed(1)
    np.random.seed(2)
    random.seed(3)
    np.random.randn()  # numpy's cached Gaussian is part of its state
    order = np.array([4, 0, 3, 1, 2])
    saved = train_state(sampler_state(0, 1, order, 5), step=9)
    atomic_torch_save(saved, tmp_path / TRAIN_STATE_NAME)
    expected = _draws()
    _draws()  # the streams move on
    state = load_train_state(tmp_path, order)
    assert state is not None and state["step"] == 9 and state["sampler"]["position"] == 5
    got = _draws()
    assert torch.equal(got[0], expected[0])
    assert np.array_equal(got[1], expected[1]) and got[2] == expected[2]


def test_train_state_warns_on_other_data_and_refuses_a_damaged_file(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    atomic_torch_save(
        train_state(sampler_state(0, 1, np.arange(5), 5)), tmp_path / TRAIN_STATE_NAME
    )
    with caplog.at_level("WARNING"):
        load_train_state(tmp_path, np.arange(6))
    assert "the training samples differ from the run's" in caplog.text
    (tmp_path / TRAIN_STATE_NAME).write_bytes(b"not a torch file")
    with pytest.raises(TrainError, match="unreadable training state"):
        load_train_state(tmp_path, None)
    torch.save({"format": "something else"}, tmp_path / TRAIN_STATE_NAME)
    with pytest.raises(TrainError, match="not a vilam-viz/train-state-1 file"):
        load_train_state(tmp_path, None)
    torch.save({"format": Path("x")}, tmp_path / TRAIN_STATE_NAME)  # an arbitrary object
    with pytest.raises(TrainError, match="unreadable training state"):  # weights_only refuses
        load_train_state(tmp_path, None)
    (tmp_path / TRAIN_STATE_NAME).unlink()  # a checkpoint written before train_state.pt
    with caplog.at_level("WARNING"):
        assert load_train_state(tmp_path, None) is None
    assert "an older checkpoint" in caplog.text
