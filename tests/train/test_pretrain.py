"""VANP pretext training: samples from frames, VICReg, a short run that learns, resume, CLI."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator

import numpy as np
import pytest
import torch

from tests.cli import inproc
from vilam_viz.errors import TrainError
from vilam_viz.geometry import to_robot_frames
from vilam_viz.models.checkpoint import load_checkpoint
from vilam_viz.models.configuration_vanp import PretrainConfig, VanpPreset
from vilam_viz.recording.frame import Frame, LazyImage
from vilam_viz.train.datasets import PretextSamples, RecordingFrames, frames_at_rate
from vilam_viz.train.pretrain import collapse_message, pretrain
from vilam_viz.train.vicreg import vicreg_loss
from vilam_viz.types import Pose2D

H, W = 98, 126
TRAIN_HW = (56, 72)


def _render(pose: tuple[float, float, float], h: int = H, w: int = W) -> np.ndarray:
    """A cheap view of a patterned world from `pose`: columns see bearings, rows see range."""
    x, y, yaw = pose
    bearing = yaw + np.linspace(0.5, -0.5, w)[None, :]  # (1, W) left to right
    rows = np.linspace(0.0, 1.0, h)[:, None]  # (H, 1)
    r = 0.5 + 0.5 * np.sin(4 * bearing + 0.7 * x) * np.ones_like(rows)
    g = 0.5 + 0.5 * np.cos(3 * bearing - 0.9 * y + 4 * rows)
    b = np.broadcast_to(rows * (0.6 + 0.4 * np.sin(x + y)), (h, w))
    return (np.stack([r, g, b], axis=-1) * 255).astype(np.uint8)


def _trajectory(n: int, hz: float, seed: int) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    x, y, yaw = rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi)
    out, dt = [], 1.0 / hz
    phase = rng.uniform(0, 6)
    for i in range(n):
        out.append((x, y, yaw))
        v, om = 0.8 + 0.3 * math.sin(0.5 * i * dt + phase), 0.6 * math.sin(0.4 * i * dt + phase)
        x, y, yaw = x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, yaw + om * dt
    return out


def _recording(n: int, seed: int, hw: tuple[int, int] = (H, W)) -> RecordingFrames:
    poses = _trajectory(n, 4.0, seed)
    return RecordingFrames(
        recording_id=f"synthetic-{seed}",
        source=f"synthetic-{seed}",
        images=torch.from_numpy(np.stack([_render(p, *hw) for p in poses])),
        poses=np.asarray(poses),
        stamps_ns=np.arange(n, dtype=np.int64) * 250_000_000,
    )


def _preset(tiny_config, **pretrain) -> VanpPreset:
    base = {"epochs": 2, "batch_size": 16, "lr": 2e-3, "augment": {"enabled": True}}
    base.update(pretrain)
    return VanpPreset(model=tiny_config, pretrain=PretrainConfig.model_validate(base))


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """One thread for these tiny models: on a shared 2-core machine OpenMP spin-waiting made
    two threads ~5x slower here (measured); restored afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def tiny_config():
    from vilam_viz.models.configuration_vanp import (
        ActionEncoderConfig,
        BackboneConfig,
        HistoryEncoderConfig,
        ProjectorConfig,
        VanpConfig,
    )

    return VanpConfig(
        image_height=TRAIN_HW[0],  # small images keep the training tests fast
        image_width=TRAIN_HW[1],
        backbone=BackboneConfig(depth=18, width=8),
        feature_size=32,
        history=HistoryEncoderConfig(nhead=2, dim_feedforward=64, num_layers=1, dropout=0.0),
        action=ActionEncoderConfig(
            d_model=16, nhead=2, dim_feedforward=32, num_layers=1, dropout=0.0
        ),
        projector=ProjectorConfig(hidden_dim=64, out_dim=64),
    )


def test_vicreg_terms_follow_vanps_formula() -> None:
    g = torch.Generator().manual_seed(0)
    z1, z2 = torch.randn(64, 8, generator=g), torch.randn(64, 8, generator=g)
    t = vicreg_loss(z1, z2, 25.0, 0.5, 25.0)
    c1, c2 = z1 - z1.mean(0), z2 - z2.mean(0)
    std = (
        torch.relu(1 - torch.sqrt(c1.var(0) + 1e-4)).mean()
        + torch.relu(1 - torch.sqrt(c2.var(0) + 1e-4)).mean()
    )
    cov1, cov2 = c1.T @ c1 / 63, c2.T @ c2 / 63
    off = ~torch.eye(8, dtype=torch.bool)
    cov = cov1[off].pow(2).sum() / 8 + cov2[off].pow(2).sum() / 8
    sim = ((z1 - z2) ** 2).mean()
    torch.testing.assert_close(t.total, 25 * sim + 0.5 * std + 25 * cov)
    torch.testing.assert_close(t.std, std)
    collapsed = vicreg_loss(torch.ones(16, 4), torch.ones(16, 4))
    assert collapsed.sim == 0 and collapsed.std == pytest.approx(2 * (1 - 0.01), abs=1e-6)


def test_future_positions_are_in_the_robot_frame() -> None:
    pose = np.array([1.0, 2.0, math.pi / 2])  # facing +y
    pts = np.array([[[1.0, 3.0], [0.0, 2.0]]])  # one metre ahead, one metre to the world's -x
    np.testing.assert_allclose(
        to_robot_frames(pts, pose[None]), [[[1.0, 0.0], [0.0, 1.0]]], atol=1e-12
    )


def test_samples_windows_goal_and_gaps() -> None:
    rec = _recording(40, seed=0)
    rec.stamps_ns[30:] += 2_000_000_000  # a 2 s camera gap after frame 29
    s = PretextSamples([rec], obs_len=6, pred_len=20, goal_future_index=12, rate_hz=4.0)
    assert list(s.now_index) == [5, 6, 7, 8, 9]  # windows of 26 frames that avoid the gap
    b = s.batch(np.array([0, 4]))
    assert (
        b.past.shape == (2, 6, 3, H, W)
        and b.goal.shape == (2, 3, H, W)
        and b.actions.shape == (2, 20, 2)
    )
    assert torch.equal(
        b.goal[0], rec.images[5 + 13].permute(2, 0, 1).float() / 255
    )  # future_frames[12]
    assert torch.equal(b.past[1, -1], rec.images[9].permute(2, 0, 1).float() / 255)
    want = to_robot_frames(rec.poses[10:30, :2][None], rec.poses[9][None])[0]
    np.testing.assert_allclose(b.actions[1].numpy(), want, rtol=1e-5, atol=1e-5)
    assert (b.actions[:, :, 0] > 0).all()  # driving forwards


def test_frames_at_rate_keeps_4hz_and_decodes_only_those() -> None:
    decoded = []

    class CountingImage(LazyImage):
        def rgb(self) -> np.ndarray:
            decoded.append(1)
            return super().rgb()

    poses = _trajectory(45, 15.0, seed=1)
    frames = [
        Frame(
            index=i,
            stamp_ns=5 * 10**9 + round(i * 1e9 / 15),
            image=CountingImage(format="raw", _rgb=_render(p, 120, 160)),
            pose=Pose2D(*p) if i != 3 else None,
            recording_id="cam15",
        )
        for i, p in enumerate(poses)
    ]
    rec = frames_at_rate(frames, 4.0, (H, W))
    assert rec.recording_id == "cam15" and rec.images.shape[1:] == (H, W, 3)
    assert len(decoded) == len(rec) == 12  # 3 s at 4 Hz, only kept frames decoded
    gaps = np.diff(rec.stamps_ns) / 1e9
    assert np.all((gaps >= 0.19) & (gaps < 0.32))  # 15 Hz frames: 3 or 4 apart


def test_short_pretraining_lowers_the_vicreg_loss(tmp_path, tiny_config) -> None:
    """With VICReg's own coefficients (the small preset's) the loss falls while the embeddings
    spread out; VANP's 25/0.5/25 also lower it, but by collapsing (see the next test)."""
    recs = [_recording(40, seed=s, hw=TRAIN_HW) for s in (1, 2)]
    coef = {"sim_coeff": 25.0, "std_coeff": 25.0, "cov_coeff": 1.0}
    preset = _preset(tiny_config, epochs=3, batch_size=10, lr=5e-3, **coef)
    samples = PretextSamples(recs, obs_len=6, pred_len=20, goal_future_index=12, rate_hz=4.0)
    fixed = samples.batch(np.arange(len(samples)))

    def terms_of(model) -> tuple[float, float]:
        model.train()  # batch statistics, as during training; dropout is 0 in this config
        with torch.no_grad():
            out = model.pretext(fixed.past, fixed.goal, fixed.actions)
            g = vicreg_loss(out.history_z, out.goal_z, **coef)
            a = vicreg_loss(out.history_z, out.action_z, **coef)
        return float(0.7 * g.total + 0.3 * a.total), float(g.std)

    from vilam_viz.models.modeling_vanp import VanpModel

    before, std_before = terms_of(VanpModel(tiny_config))
    steps: list[float] = []
    result = pretrain(
        preset,
        recs,
        tmp_path / "run",
        progress=False,
        on_step=lambda _s, t: steps.append(t["loss"]),
    )
    trained, _ = load_checkpoint(result.model_dir)
    after, std_after = terms_of(trained)
    assert after < 0.97 * before, (before, after)
    assert std_after < std_before  # more variance, not a collapse
    assert len(steps) == 3 * (len(samples) // 10) and np.mean(steps[-3:]) < np.mean(steps[:3])
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith(
        "epoch,step,loss,goal_vicreg,goal_sim,goal_std,goal_cov,action_vicreg"
    )
    assert len(rows) == 4
    assert len(json.loads((tmp_path / "run" / "metrics.json").read_text())["epochs"]) == 3
    ckpts = sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir())
    assert ckpts == ["epoch-0002", "epoch-0003"]  # keep_checkpoints = 2
    with torch.no_grad():  # the pretext loss never touches the map head: history map = VANP map
        maps = trained.eval().attention_maps(fixed.past[:2])
    assert torch.equal(maps.history, maps.vanp)


def test_collapse_is_reported() -> None:
    healthy = {"goal_std": 1.2, "action_std": 1.1}
    collapsed = {"goal_std": 1.96, "action_std": 1.95}
    assert collapse_message(healthy, 0.5) is None
    msg = collapse_message(collapsed, 0.5)
    assert msg is not None and "collapsed" in msg and "costs only 1.00" in msg


def test_resumed_run_equals_an_uninterrupted_one(tmp_path, tiny_config) -> None:
    recs = [_recording(32, seed=3, hw=TRAIN_HW)]  # 7 samples: one step of 6 per epoch
    straight = pretrain(
        _preset(tiny_config, epochs=2, batch_size=6), recs, tmp_path / "a", progress=False
    )
    pretrain(_preset(tiny_config, epochs=1, batch_size=6), recs, tmp_path / "b", progress=False)
    resumed = pretrain(
        _preset(tiny_config, epochs=2, batch_size=6), recs, tmp_path / "b", progress=False
    )
    assert resumed.resumed_from == 1 and [r["epoch"] for r in resumed.history] == [1, 2]
    a, _ = load_checkpoint(straight.model_dir)
    b, _ = load_checkpoint(resumed.model_dir)
    for key, value in a.state_dict().items():
        assert torch.equal(value, b.state_dict()[key]), key
    with pytest.raises(TrainError, match="already holds checkpoints"):
        pretrain(
            _preset(tiny_config, epochs=3, batch_size=6),
            recs,
            tmp_path / "b",
            resume=False,
            progress=False,
        )
    other = tiny_config.model_copy(update={"feature_size": 16})
    with pytest.raises(TrainError, match="another model config"):
        pretrain(
            VanpPreset(model=other, pretrain=PretrainConfig(epochs=3, batch_size=8)),
            recs,
            tmp_path / "b",
            progress=False,
        )


def test_too_few_frames_is_a_clear_error(tmp_path, tiny_config) -> None:
    with pytest.raises(
        TrainError, match=r"only 0 pretext samples from 1 recording\(s\) \(20 frames at 4 Hz\)"
    ):
        pretrain(
            _preset(tiny_config),
            [_recording(20, seed=0, hw=TRAIN_HW)],
            tmp_path / "r",
            progress=False,
        )


def _write_bag(path, seconds: float, hz: float, seed: int):
    from vilam_viz.recording import write_frames

    poses = _trajectory(int(seconds * hz), hz, seed)
    frames = [
        Frame(
            index=i,
            stamp_ns=10**9 + round(i * 1e9 / hz),
            image=LazyImage.from_rgb(_render(p, 60, 80)),
            pose=Pose2D(*p),
        )
        for i, p in enumerate(poses)
    ]
    return write_frames(path, frames, "ros1")


@pytest.mark.slow
def test_pretrain_cli_on_a_bag_then_resume(tmp_path, cli, monkeypatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    bag = _write_bag(tmp_path / "drive.bag", seconds=10.0, hz=8.0, seed=4)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(
        f"""
model:
  image_height: {TRAIN_HW[0]}
  image_width: {TRAIN_HW[1]}
  feature_size: 32
  backbone: {{depth: 18, width: 8}}
  history: {{nhead: 2, dim_feedforward: 64, num_layers: 1}}
  action: {{d_model: 16, nhead: 2, dim_feedforward: 32, num_layers: 1}}
  projector: {{hidden_dim: 64, out_dim: 64}}
pretrain: {{epochs: 1, batch_size: 8}}
"""
    )
    run = tmp_path / "run"
    bad = tmp_path / "broken.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 100)
    # the first run and the damaged bag in this process through the CLI's entry point
    # (tests/cli/inproc.py: a fresh process pays seconds of imports before it trains; one
    # torch thread, as this module's autouse fixture sets), each its own stderr and exit code;
    # the resume is a fresh `python -m vilam_viz` process
    first = inproc.run("pretrain", "--config", str(cfg), str(bag), "--out", str(run))
    fail = inproc.run("pretrain", "--config", str(cfg), str(bad), "--out", str(tmp_path / "r2"))
    assert first.rc == 0, first.err
    assert "pretrained 1 epochs (from scratch) on 15 samples from 1 recording(s)" in first.err
    assert (run / "model" / "model.safetensors").is_file() and (run / "config.yaml").is_file()
    assert len((run / "metrics.csv").read_text().splitlines()) == 2
    again = cli(
        "pretrain",
        "--config",
        str(cfg),
        "--set",
        "pretrain.epochs=2",
        str(bag),
        "--out",
        str(run),
        "--export",
        str(tmp_path / "export"),
        "--export-half",
    )
    assert again.returncode == 0, again.stderr
    assert "pretrained 2 epochs (after epoch 1)" in again.stderr
    exported, _ = load_checkpoint(tmp_path / "export")
    assert exported.cfg.image_size == TRAIN_HW
    assert fail.rc == 2
    lines = fail.err.strip().splitlines()
    assert lines[-1].startswith("vilam-viz: error: ") and "broken.bag" in lines[-1]
