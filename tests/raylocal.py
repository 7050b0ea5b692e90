"""A local Ray instance for tests: 2 CPUs, no dashboard, its files and ~/.ray token in a temporary
folder, and the workers' TMPDIR (their scratch folders) in a folder the test can look into."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest


@dataclass
class LocalRay:
    ray: Any
    scratch: Path  # the workers' TMPDIR


@contextlib.contextmanager
def local_ray(env: dict[str, str] | None = None) -> Iterator[LocalRay]:
    """`ray.init(num_cpus=2, include_dashboard=False)` for the block (`env`: more environment
    variables for the workers); everything removed after."""
    ray = pytest.importorskip("ray", reason="the ray extra: pip install 'vilam-viz[ray]'")
    # short: Ray's socket paths under _temp_dir must stay below the 107-byte limit
    root = Path(tempfile.mkdtemp(prefix="vr", dir="/tmp"))
    scratch = root / "scratch"
    scratch.mkdir()
    home = os.environ.get("HOME")
    os.environ["HOME"] = str(root)  # Ray writes an auth token under ~/.ray on first use
    try:
        ray.init(
            num_cpus=2,
            include_dashboard=False,
            log_to_driver=False,
            _temp_dir=str(root / "t"),
            runtime_env={"env_vars": {"TMPDIR": str(scratch), **(env or {})}},
        )
        try:
            yield LocalRay(ray, scratch)
        finally:
            ray.shutdown()
    finally:
        if home is None:
            os.environ.pop("HOME", None)
        else:
            os.environ["HOME"] = home
        shutil.rmtree(root, ignore_errors=True)
