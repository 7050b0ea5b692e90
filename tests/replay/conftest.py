"""Session fixtures for the replay tests: one short recording, replayed once per configuration."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import torch

from tests.replay.fixtures import short_recording, tiny_config
from vilam_viz.core.records import FrameResult, RunSummary
from vilam_viz.replay.run import replay_recording
from vilam_viz.viz import replay_sinks


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Tiny models gain nothing from a second thread on a shared 2-core machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_recording(tmp_path_factory.getbasetemp())


@dataclass
class Run:
    """A finished replay: its directory, summary, and every FrameResult the sinks saw."""

    out: Path
    summary: RunSummary
    results: list[FrameResult] = field(default_factory=list)


def _run(recording: Path, out: Path, **over: object) -> Run:
    cfg = tiny_config(out.parent, **over)
    run = Run(out, None)  # type: ignore[arg-type]
    run.summary = replay_recording(
        recording, cfg, out, make_sinks=replay_sinks, on_frame=run.results.append
    )
    return run


@pytest.fixture(scope="session")
def single_run(recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Run:
    """The default methods, no variants, Rerun on."""
    return _run(recording, tmp_path_factory.mktemp("single") / "run")


@pytest.fixture(scope="session")
def variant_run(recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Run:
    """The two ablation variants on one timeline."""
    return _run(
        recording,
        tmp_path_factory.mktemp("variants") / "run",
        run_variants=["full", "no_history"],
        max_frames=12,
    )
