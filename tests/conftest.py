"""Shared fixtures: where the real recordings live, and a CLI runner that returns (rc, out, err)."""

from __future__ import annotations

import os
import subprocess
import sys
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
