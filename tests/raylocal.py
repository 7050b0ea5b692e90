"""One local Ray instance for the whole test session: 2 CPUs, no dashboard, its files and the
~/.ray token in a temporary folder, the workers' TMPDIR (their scratch folders) in a folder the
tests can look into. Started by the first test that asks, stopped when the session ends
(starting Ray once saves several seconds per module, and on a loaded machine a second start in
one process can time out)."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

# a fake key for the annotation tests' loopback server; the tests check it is never written
TEST_API_KEY = "sk-loopback-SECRET-ray-4242"


@dataclass
class LocalRay:
    ray: Any
    scratch: Path  # the workers' TMPDIR


_SESSION: list[LocalRay] = []


def local_ray() -> LocalRay:
    """The session's local Ray instance (`ray.init(num_cpus=2, include_dashboard=False)`)."""
    ray = pytest.importorskip("ray", reason="the ray extra: pip install 'vilam-viz[ray]'")
    if _SESSION:
        return _SESSION[0]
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
            runtime_env={"env_vars": {"TMPDIR": str(scratch), "OPENAI_API_KEY": TEST_API_KEY}},
        )
    finally:
        if home is None:
            os.environ.pop("HOME", None)
        else:
            os.environ["HOME"] = home

    def stop() -> None:
        ray.shutdown()
        shutil.rmtree(root, ignore_errors=True)

    atexit.register(stop)
    _SESSION.append(LocalRay(ray, scratch))
    return _SESSION[0]
