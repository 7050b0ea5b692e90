"""Optional: a PNG of the Rerun viewer on a chosen frame of a run's `.rrd` (headless, rerun-sdk's
experimental `ViewerClient`); needs a Vulkan driver (apt-get install mesa-vulkan-drivers)."""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path

from vilam_viz.errors import ReplayError

__all__ = ["viewer_screenshot"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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
    # the viewer binary sits beside the interpreter of the environment that holds rerun-sdk
    os.environ["PATH"] = os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")
    try:
        with ViewerClient.spawn(headless=True, port=_free_port(), hide_welcome_screen=True) as v:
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
