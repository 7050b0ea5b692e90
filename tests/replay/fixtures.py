"""Inputs shared by the replay and CLI tests: a short synthetic recording and tiny models.

The recording is generated once per test process (pytest worker) by the project's own simulator
and RecordingWriter, and copied byte for byte into each folder that asks for it; the models are a tiny VANP (random weights) with
untrained students, so a replay of the whole recording takes a few seconds.
"""

from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from vilam_viz.config import validate_config
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.staging import staging_dir
from vilam_viz.sim import generate_recording
from vilam_viz.sim.config import ScenarioConfig

DURATION_S = 4.0  # 41 frames at 10 Hz

TINY_MODEL = {
    "model": {
        "backbone": {"depth": 18, "width": 8, "zero_init_residual": False},
        "feature_size": 32,
        "history": {"nhead": 2, "dim_feedforward": 64, "num_layers": 1, "dropout": 0.0},
        "action": {"d_model": 16, "nhead": 2, "dim_feedforward": 32, "num_layers": 1},
        "projector": {"hidden_dim": 32, "out_dim": 32},
        "inference": {"precision": "float32", "channels_last": False},
    }
}


def crossing_world() -> ScenarioConfig:
    """A paved square: the robot at the origin facing +x, the goal 10 m ahead, a crate beside
    the path and one person crossing 5 m ahead from the left right away."""
    return ScenarioConfig.model_validate(
        {
            "name": "replaytest",
            "bounds": (-3.0, 14.0, -6.0, 6.0),
            "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
            "goal": {"x": 10.0, "y": 0.0},
            "ground_default": "paving",
            "obstacles": [{"kind": "box", "x": 4.0, "y": -1.6}],
            "people": [
                {
                    "state": "walking",
                    "path": [{"x": 5.0, "y": 3.5}, {"x": 5.0, "y": -5.0}],
                    "speed": 1.0,
                    "start_delay_s": 0.0,
                }
            ],
            "lidar": {"noise_std": 0.0},
        }
    )


_PRISTINE: list[Path] = []  # this process's generated recording, which no test is handed


def short_recording(base: Path) -> Path:
    """The 4 s crossing recording (ROS 1 bag) as `base`/replay_crossing.bag. It is generated
    once per process into a private folder and copied from there (the simulator is seeded, so
    a second generation writes the same bytes; a copy saves its 0.6 s of CPU)."""
    path = Path(base) / "replay_crossing.bag"
    if not path.exists():
        if not _PRISTINE:
            folder = Path(tempfile.mkdtemp(prefix="vilam-crossing-"))
            atexit.register(shutil.rmtree, folder, ignore_errors=True)
            _PRISTINE.append(
                generate_recording(
                    crossing_world(), 0, folder / path.name, "ros1", duration_s=DURATION_S
                )
            )
        shutil.copyfile(_PRISTINE[0], path)
    return path


def tiny_preset(base: Path) -> Path:
    path = Path(base) / "tiny_models.yaml"
    if not path.exists():
        path.write_text(yaml.safe_dump(TINY_MODEL), encoding="utf-8")
    return path


def tiny_config(base: Path, **over: Any) -> ReplayConfig:
    """A ReplayConfig with the tiny random teacher and untrained students (stand-ins)."""
    data: dict[str, Any] = {
        "name": "test",
        "models": {"teacher": {"preset": str(tiny_preset(base))}},
        "vlm": {"source": "oracle", "every_s": 0.25, "max_age_s": 0.15},
    }
    for k, v in over.items():
        data[k] = v
    return validate_config(ReplayConfig, data, "test config")


def tiny_config_file(base: Path, **over: Any) -> Path:
    """The same as a YAML file for the CLI."""
    path = Path(base) / "tiny_replay.yaml"
    path.write_text(
        yaml.safe_dump(tiny_config(base, **over).model_dump(mode="json")), encoding="utf-8"
    )
    return path


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """`vilam-viz ARGS` in a subprocess, as a user runs it (one torch thread: tiny models)."""
    env = {**os.environ, "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "vilam_viz", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=Path(__file__).resolve().parents[2],
    )


def replaying(out: Path, *args: str, env: dict[str, str]) -> subprocess.Popen[bytes]:
    """`vilam-viz replay ARGS --out OUT` started in a child process, returned once it is
    replaying frames (a keyframe in its staging folder; killed if it never gets there)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "vilam_viz", "replay", *args, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        cwd=Path(__file__).resolve().parents[2],
    )
    stage = staging_dir(out)
    try:
        deadline = time.monotonic() + 240
        while not any((stage / "keyframes").glob("*.jpg")):
            assert proc.poll() is None and time.monotonic() < deadline, "replay did not start"
            time.sleep(0.2)
    except BaseException:
        proc.kill()
        proc.wait(30)
        raise
    return proc


def children_of(pid: int) -> list[int]:
    """The process ids of `pid`'s children (Linux: /proc/PID/task/*/children)."""
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(x) for x in (task / "children").read_text().split()]
    return found


def alive(pid: int) -> bool:
    """Whether process `pid` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def spawned(pid: int) -> bool:
    """A multiprocessing spawn child (not its resource tracker)."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except FileNotFoundError:
        return False
    return "multiprocessing.spawn" in cmd and "resource_tracker" not in cmd


def kill_replay_and_outlive_children(out: Path, recording: Path, config: Path, what: str) -> None:
    """`vilam-viz replay` with `config` killed (SIGKILL) once replaying: its spawned children
    (`what`, for the messages) end within 30 s and `out` is never made."""
    import signal

    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    proc = replaying(out, str(recording), "--config", str(config), env=env)
    try:
        kids = [k for k in children_of(proc.pid) if spawned(k)]
        assert kids, f"no {what}"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(30)
    deadline = time.monotonic() + 30
    while any(alive(k) for k in kids):  # a child watches its parent (1 s) and exits
        assert time.monotonic() < deadline, f"the {what} outlived the replay"
        time.sleep(0.2)
    assert not out.exists()
