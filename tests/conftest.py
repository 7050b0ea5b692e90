"""Shared fixtures: where the real recordings live, and a CLI runner that returns (rc, out, err)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def realbags_dir() -> Path:
    return Path(os.environ.get("VILAM_REALBAGS", ROOT.parent / "shared" / "realbags"))


@pytest.fixture(scope="session")
def realbags() -> Path:
    """The folder of real recordings; skipped outside CI when absent, required under CI."""
    d = realbags_dir()
    if not (d / "MANIFEST.md").exists():
        if os.environ.get("VILAM_REQUIRE_REALBAGS"):
            pytest.fail(f"real recordings folder missing: {d}")
        pytest.skip(f"real recordings folder not found: {d} (set VILAM_REALBAGS)")
    return d


def run_cli(
    *args: str, cwd: Path | None = None, timeout: float = 600
) -> subprocess.CompletedProcess[str]:
    """Run `vilam-viz ARGS` in a subprocess, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "vilam_viz", *args],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        timeout=timeout,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture(autouse=True, scope="session")
def _int8_cache_in_tmp(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """The int8 models the tests quantize and the ONNX models they export are cached in the
    session's tmp folder (subprocesses inherit it), never in the user's cache
    (`models.runtime.int8_cache_dir`, `onnx_cache_dir`)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VILAM_INT8_CACHE", str(tmp_path_factory.mktemp("int8-cache")))
        mp.setenv("VILAM_ONNX_CACHE", str(tmp_path_factory.mktemp("onnx-cache")))
        yield


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Order and group the suite for `make test` (pytest-xdist, `--dist loadgroup`); no test is
    added, dropped or changed.

    The modules that hold `slow` tests run first, each module's tests in their own order, so
    the long tests start while every worker is busy and the run ends on many short tests the
    workers share out (before, the training tests came near the end and one worker finished
    them alone). The tests on the session's local Ray instance (fixture `ray_local`) form one
    xdist group, so one worker starts Ray once instead of each worker starting its own
    2-CPU instance on the same two cores. (Tests sharing an expensive module-scoped fixture
    carry their own xdist_group, set in their module, for the same reason: one build, not one
    per worker.) Serially (`-n 0`) only the order changes."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow)  # stable: modules stay in one piece
    for item in items:
        if "ray_local" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("ray"))
