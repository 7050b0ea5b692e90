"""What a run directory holds, by name, in one place (replay, evaluate, training and readers), and
writing its resolved config; a replay folder's staging on failure is `replay.staging`."""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import BaseModel

from vilam_viz.config import dump_config

__all__ = [
    "CONFIG_NAME",
    "FAILED_NAME",
    "FIGURES_DIR",
    "FRAMES_NAME",
    "INCOMPLETE_RRD_NAME",
    "KEYFRAMES_DIR",
    "METRICS_NAME",
    "REPLAY_RUN_FILES",
    "RRD_NAME",
    "WORLD_NAME",
    "pid_alive",
    "write_config",
]

CONFIG_NAME = "config.yaml"  # the fully resolved config of the run
METRICS_NAME = "metrics.json"  # summaries and bookmarks (replay)
FRAMES_NAME = "frames.jsonl"  # one line per frame (replay)
WORLD_NAME = "world.json"  # the scene's static ground truth (replay)
KEYFRAMES_DIR = "keyframes"  # image and maps every export.keyframe_every_s (replay)
FIGURES_DIR = "figures"  # PNG/PDF figures and tables (export, evaluate)
RRD_NAME = "replay.rrd"  # the Rerun recording of a replay
INCOMPLETE_RRD_NAME = "replay.incomplete.rrd"  # what a failed replay logged
FAILED_NAME = "FAILED.txt"  # why a replay failed

# Everything a replay writes into its folder (replaced as a set by the next complete run).
REPLAY_RUN_FILES = (
    CONFIG_NAME,
    METRICS_NAME,
    FRAMES_NAME,
    WORLD_NAME,
    RRD_NAME,
    INCOMPLETE_RRD_NAME,
    KEYFRAMES_DIR,
    FIGURES_DIR,
    FAILED_NAME,
)


def write_config(cfg: BaseModel, run_dir: Path) -> Path:
    """Write the run's fully resolved config to `run_dir/config.yaml` (atomically); returns it."""
    path = Path(run_dir) / CONFIG_NAME
    dump_config(cfg, path)
    return path


def pid_alive(pid: int) -> bool:
    """Whether process `pid` still runs (a run folder's owner or a started episode's worker)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True
