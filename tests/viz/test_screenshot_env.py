"""The viewer subprocess of `export --screenshot` gets a usable XDG_RUNTIME_DIR (a private 0700
folder when the user's is unset or invalid), so its windowing libraries do not print
`Error: XDG_RUNTIME_DIR is invalid`; the user's environment is restored afterwards.

The headless viewer needs Vulkan; where there is none (this workspace: llvmpipe over GL only) the
CLI test still runs the screenshot path (the viewer starts, then fails to render, and export says
so in a note) and checks its output, and the environment itself is checked in a real child."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from tests.replay.fixtures import short_recording, tiny_config
from vilam_viz.viz.screenshot import runtime_dir_usable, viewer_environment

CHILD = (
    "import json, os, stat; p = os.environ.get('XDG_RUNTIME_DIR'); st = os.stat(p); "
    "print(json.dumps([p, stat.S_IMODE(st.st_mode), st.st_uid, stat.S_ISDIR(st.st_mode), "
    "os.environ['PATH'].split(os.pathsep)[0]]))"
)


@pytest.mark.parametrize("given", [None, "/nonexistent/xdg", "world-readable"])
def test_an_unusable_runtime_dir_is_replaced_for_the_child_and_restored(
    given: str | None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    if given == "world-readable":
        given = str(tmp_path / "open")
        os.mkdir(given, 0o755)
        os.chmod(given, 0o755)
    if given is None:
        monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    else:
        monkeypatch.setenv("XDG_RUNTIME_DIR", given)
    assert not runtime_dir_usable(given)
    path_before = os.environ.get("PATH")
    with viewer_environment() as changed:
        seen = json.loads(
            subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True).stdout
        )
        private = changed["XDG_RUNTIME_DIR"]
    assert seen == [private, 0o700, os.getuid(), True, os.path.dirname(sys.executable)]
    assert not os.path.exists(private)  # removed once the viewer is gone
    assert os.environ.get("XDG_RUNTIME_DIR") == given and os.environ.get("PATH") == path_before


def test_a_usable_runtime_dir_is_kept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    own = tmp_path / "xdg"
    own.mkdir(mode=0o700)
    os.chmod(own, 0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(own))
    with viewer_environment() as changed:
        assert "XDG_RUNTIME_DIR" not in changed and os.environ["XDG_RUNTIME_DIR"] == str(own)
    assert own.is_dir() and stat.S_IMODE(own.stat().st_mode) == 0o700


@pytest.mark.slow
def test_export_screenshot_prints_no_runtime_dir_error(tmp_path: Path) -> None:
    from vilam_viz.replay.run import replay_recording
    from vilam_viz.viz import replay_sinks

    run = tmp_path / "run"
    replay_recording(
        short_recording(tmp_path), tiny_config(tmp_path, max_frames=3), run, make_sinks=replay_sinks
    )
    env = {**os.environ, "MPLBACKEND": "Agg", "XDG_RUNTIME_DIR": str(tmp_path / "missing")}
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "vilam_viz",
            "export",
            str(run),
            "--screenshot",
            "1",
            "--set",
            "formats=[png]",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert r.returncode == 0, r.stderr
    assert "XDG_RUNTIME_DIR" not in r.stderr + r.stdout
    shot = run / "figures" / "viewer_frame_1.png"
    # rendered where there is Vulkan; else the one note saying why, and no file
    assert shot.is_file() or "note: screenshot skipped" in r.stderr
