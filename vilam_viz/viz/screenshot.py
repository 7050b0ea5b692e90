"""Optional: a PNG of the Rerun viewer on a chosen frame of a run's `.rrd` (headless, rerun-sdk's
experimental `ViewerClient`); needs a Vulkan driver (apt-get install mesa-vulkan-drivers)."""

from __future__ import annotations

import os
import shutil
import socket
import stat
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from vilam_viz.errors import ReplayError

__all__ = ["runtime_dir_usable", "viewer_environment", "viewer_screenshot"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def runtime_dir_usable(path: str | None) -> bool:
    """Whether `path` is a usable XDG_RUNTIME_DIR: a directory of this user with mode 0700."""
    if not path:
        return False
    try:
        st = os.stat(path)
    except OSError:
        return False
    return stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and st.st_mode & 0o077 == 0


@contextmanager
def viewer_environment() -> Iterator[dict[str, str]]:
    """The environment the viewer subprocess inherits while it starts: the interpreter's folder
    first on PATH (the viewer binary sits beside it) and, when XDG_RUNTIME_DIR is unset or not
    a 0700 folder of this user, a private temporary one (else the viewer's windowing libraries
    print `Error: XDG_RUNTIME_DIR is invalid` although the headless screenshot works). Yields
    the changed variables; restores them, and removes the temporary folder, on exit."""
    # os.environ is changed (not a copy passed along) because rerun's spawn takes no env: the
    # viewer is started by the Rust bindings, which inherit this process's environment.
    saved = {k: os.environ.get(k) for k in ("PATH", "XDG_RUNTIME_DIR")}
    changed = {"PATH": os.path.dirname(sys.executable) + os.pathsep + (saved["PATH"] or "")}
    private = None
    if not runtime_dir_usable(saved["XDG_RUNTIME_DIR"]):
        private = tempfile.mkdtemp(prefix="vilam-xdg-")  # mode 0700, this user's
        changed["XDG_RUNTIME_DIR"] = private
    os.environ.update(changed)
    try:
        yield changed
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if private is not None:
            shutil.rmtree(private, ignore_errors=True)


def viewer_screenshot(
    rrd: Path, png: Path, frame: int, *, settle_s: float = 3.0, max_size: int = 1920
) -> Path:
    """Open `rrd` in a headless viewer, go to `frame` on the frame timeline, save `png`."""
    from vilam_viz.config import atomic_write_bytes

    try:
        from rerun.experimental import ViewerClient
    except ImportError as err:  # pragma: no cover - rerun-sdk without the experimental API
        raise ReplayError(f"rerun-sdk has no ViewerClient ({err}); no screenshot") from err
    rrd = Path(rrd).resolve()
    if not rrd.is_file():
        raise ReplayError(f"{rrd}: no such recording")
    try:
        with (
            viewer_environment(),
            ViewerClient.spawn(headless=True, port=_free_port(), hide_welcome_screen=True) as v,
        ):
            v.open(str(rrd))
            time.sleep(settle_s)
            v.set_time("frame", sequence=int(frame), play_state="paused")
            time.sleep(1.0)
            data = v.take_screenshot(max_size=max_size)
    except Exception as err:  # the viewer reports a missing GPU/Vulkan driver in many ways
        raise ReplayError(
            f"{rrd}: the headless Rerun viewer did not start or render ({type(err).__name__}: "
            f"{str(err).splitlines()[0] if str(err) else ''}); a Vulkan driver is needed "
            "(apt-get install mesa-vulkan-drivers libvulkan1)"
        ) from err
    atomic_write_bytes(Path(png), data)
    return Path(png)
