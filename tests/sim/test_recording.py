"""Synthetic recordings: byte-identical per seed, read back through open_recording like a real Husky run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from vilam_viz.errors import SimError
from vilam_viz.recording import open_recording
from vilam_viz.sim import generate_recording
from vilam_viz.sim.env import SimEnv


def test_same_seed_gives_byte_identical_recordings(tmp_path: Path) -> None:
    a = generate_recording(1, 3, tmp_path / "a.bag", duration_s=1.5)
    b = generate_recording(1, 3, tmp_path / "b.bag", duration_s=1.5)
    c = generate_recording(1, 4, tmp_path / "c.bag", duration_s=1.5)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_recording_reads_back_with_husky_topics(tmp_path: Path) -> None:
    path = generate_recording(3, 1, tmp_path / "s3.bag", "ros1", duration_s=2.0)
    with open_recording(path) as rec:
        info = rec.info
        frames = list(rec.frames())
    counts = {t.name: t.count for t in info.topics.values()}
    assert counts["/camera/color/image_raw/compressed"] == 21  # 10 Hz, 0..2 s inclusive
    assert counts["/husky_velocity_controller/odom"] == 101  # 50 Hz
    assert counts["/front/scan"] == 21 and counts["/vilam/ground_truth"] == 21
    assert counts["/joy_teleop/cmd_vel"] == 21 and counts["/imu/data"] == 101
    assert counts["/move_base_simple/goal"] == 1 and counts["/camera/color/camera_info"] == 21
    assert len(frames) == 21
    # the recorded "human" command is the expert's, replayed here from the same trial
    env = SimEnv(3, 1, render=False, scan=False)
    for fr in frames[:8]:
        cmd = env.expert_command()
        assert (
            fr.command is not None
            and fr.command.v == pytest.approx(cmd.v)
            and fr.command.w == pytest.approx(cmd.w)
        )
        assert fr.pose is not None and fr.pose.x == pytest.approx(env.pose.x, abs=1e-6)
        env.step(cmd)
    gt = frames[-1].ground_truth
    assert gt is not None and gt.scenario == "scenario3"
    states = {p.state for p in gt.people}
    assert {"sitting", "walking"} <= states | {"walking"} and "sitting" in states
    assert {"pillar", "fence", "chair", "table"} <= {o.kind for o in gt.obstacles}
    img = frames[5].image.rgb()
    assert img.shape == (480, 640, 3) and img.std() > 10
    assert frames[5].scan is not None and np.isfinite(frames[5].scan.ranges).any()


def test_a_planner_driven_recording_records_the_planners_commands(tmp_path: Path) -> None:
    """--driver dwa_lidar: the recorded command at each frame is what the dwa_lidar preset plans
    on that frame's scan and goal (re-planned here on the read-back frames), not the expert's."""
    from vilam_viz.core.observation import recorded_goal
    from vilam_viz.planning import DwaPlanner, load_planner_config
    from vilam_viz.types import Twist2D

    path = generate_recording(2, 3, tmp_path / "d.bag", duration_s=2.0, driver="dwa_lidar")
    with open_recording(path) as rec:
        frames = list(rec.frames())
    assert len(frames) == 21
    planner = DwaPlanner(load_planner_config("dwa_lidar"))
    expert = SimEnv(2, 3, render=False, scan=False)
    differs = 0
    for fr in frames:
        goal = recorded_goal(fr)
        assert goal is not None and fr.command is not None and fr.scan is not None
        want = planner.plan(goal, fr.velocity or Twist2D(0.0, 0.0), scan=fr.scan).command
        assert fr.command.v == pytest.approx(want.v, abs=1e-6)
        assert fr.command.w == pytest.approx(want.w, abs=1e-6)
        e = expert.expert_command()
        differs += abs(e.v - fr.command.v) + abs(e.w - fr.command.w) > 1e-3
        expert.step(e)
    assert differs > 0
    with pytest.raises(SimError, match="driver"):
        generate_recording(2, 3, tmp_path / "x.bag", duration_s=1.0, driver="teleport")
    with pytest.raises(SimError, match="attention map"):
        generate_recording(2, 3, tmp_path / "y.bag", duration_s=1.0, driver="social")


def test_mcap_and_duration(tmp_path: Path) -> None:
    path = generate_recording(4, 0, tmp_path / "s4.mcap", "ros2-mcap", duration_s=0.5)
    with open_recording(path) as rec:
        frames = list(rec.frames())
    assert len(frames) == 6
    assert frames[-1].stamp_ns - frames[0].stamp_ns == 500_000_000


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(SimError, match="format"):
        generate_recording(1, 0, tmp_path / "x.bag", "tarball", duration_s=1.0)
    with pytest.raises(SimError, match="duration"):
        generate_recording(1, 0, tmp_path / "x.bag", duration_s=0.0)
    assert not (tmp_path / "x.bag").exists()


def test_committed_sample_recording() -> None:
    root = Path(__file__).resolve().parents[2] / "recordings" / "sample"
    bag = root / "scenario2_seed0.bag"
    assert bag.exists() and bag.stat().st_size <= 4_000_000
    with open_recording(bag) as rec:
        frames = list(rec.frames())
    assert len(frames) == 151  # 15 s at 10 Hz
    assert all(f.ground_truth is not None and f.command is not None for f in frames)
    assert {o.kind for o in frames[0].ground_truth.obstacles} >= {"fence", "curb"}
    made = yaml.safe_load((root / "scenario2_seed0.bag.scenario.yaml").read_text())
    assert (
        made["synthetic"] is True and made["seed"] == 0 and made["scenario"]["name"] == "scenario2"
    )


def test_dart_noise_perturbs_the_driven_turn_rate_reproducibly(tmp_path: Path) -> None:
    """--driver-noise (DART): the recorded command is the expert's on the noisy run's own states
    plus a held, seeded turn-rate offset; the same seed gives the same bytes, and the path
    leaves the noise-free one."""
    from vilam_viz.sim.generate import NOISE_HOLD_S

    a = generate_recording(1, 3, tmp_path / "a.bag", duration_s=3.0, driver_noise=0.4)
    b = generate_recording(1, 3, tmp_path / "b.bag", duration_s=3.0, driver_noise=0.4)
    clean = generate_recording(1, 3, tmp_path / "c.bag", duration_s=3.0)
    assert a.read_bytes() == b.read_bytes() != clean.read_bytes()
    with open_recording(a) as rec:
        frames = list(rec.frames())
    with open_recording(clean) as rec:
        clean_frames = list(rec.frames())
    env = SimEnv(1, 3, render=False, scan=False)
    hold = round(NOISE_HOLD_S * 10)  # frames at the 10 Hz camera rate
    windows: dict[int, set[float]] = {}
    for k, fr in enumerate(frames[:25]):
        e = env.expert_command()
        assert fr.command is not None and fr.command.v == pytest.approx(e.v)
        if e.v != 0.0:
            windows.setdefault(k // hold, set()).add(round(fr.command.w - e.w, 9))
        else:
            assert fr.command.w == pytest.approx(e.w)  # standing still: no noise
        env.step(fr.command)
    assert len(windows) >= 2 and all(len(w) == 1 for w in windows.values())  # held per window
    drawn = [next(iter(w)) for w in windows.values()]
    assert len(set(drawn)) == len(drawn) and any(abs(o) > 0.05 for o in drawn)  # redrawn
    last, last_clean = frames[-1].pose, clean_frames[-1].pose
    assert last is not None and last_clean is not None
    assert abs(last.y - last_clean.y) + abs(last.yaw - last_clean.yaw) > 0.02
    with pytest.raises(SimError, match="driver-noise"):
        generate_recording(1, 3, tmp_path / "n.bag", duration_s=1.0, driver_noise=-1.0)
