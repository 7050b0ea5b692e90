"""A replay's run folder written as a whole or not at all (staged in `<out>.partial/`, kept as
`<out>.failed/` on a failure)."""

# A replay's run folder is written as a whole or not at all: the run is staged in `<out>.partial/`
# beside it and then moved into `<out>/` (complete, or stopped with Ctrl-C), kept as `<out>.failed/`
# holding only what helps to see the failure (a failure after the first frame), or removed (a
# failure before it). So `<out>/` never mixes two runs, and an earlier run there survives any failed
# or killed rerun.

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path

from vilam_viz.errors import ReplayError
from vilam_viz.rundirs import (
    CONFIG_NAME,
    FAILED_NAME,
    INCOMPLETE_RRD_NAME,
    REPLAY_RUN_FILES,
    pid_alive,
)

log = logging.getLogger(__name__)

OWNER_NAME = ".owner"  # the staging replay's process id
# what a failed run keeps: its resolved config, the frames logged before the failure, the error
KEPT_ON_FAILURE = (CONFIG_NAME, INCOMPLETE_RRD_NAME, FAILED_NAME)


def _beside(out: Path, suffix: str) -> Path:
    out = Path(os.path.abspath(out))
    return out.with_name(f"{out.name}{suffix}")


def staging_dir(out: Path) -> Path:
    """Where a replay into `out` writes until it ends: `<out>.partial/`."""
    return _beside(out, ".partial")


def failed_dir(out: Path) -> Path:
    """Where a replay into `out` that failed after its first frame is kept: `<out>.failed/`."""
    return _beside(out, ".failed")


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    elif p.exists() or p.is_symlink():
        p.unlink()


class StagedRun:
    """One replay's run folder: `open()` the staging folder, then `commit()` or `fail()`."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.stage = staging_dir(self.out)

    def open(self) -> Path:
        """Create the staging folder (removing one a killed replay left behind)."""
        if self.out.exists() and not self.out.is_dir():
            raise ReplayError(f"{self.out}: exists and is not a folder; choose another --out")
        try:
            return self._open()
        except OSError as err:
            raise ReplayError(
                f"{self.stage}: cannot create the run's staging folder ({err.strerror or err})"
            ) from err

    def _open(self) -> Path:
        if self.stage.exists():
            try:
                pid = int((self.stage / OWNER_NAME).read_text().strip())
            except (OSError, ValueError):
                pid = 0
            if pid and pid != os.getpid() and pid_alive(pid):
                raise ReplayError(
                    f"{self.out}: another replay (pid {pid}) is writing into it ({self.stage}); "
                    "wait for it, stop it, or choose another --out"
                )
            log.info("%s: removing what a killed replay left behind", self.stage)
            _remove(self.stage)
        self.stage.mkdir(parents=True)
        (self.stage / OWNER_NAME).write_text(f"{os.getpid()}\n")
        return self.stage

    def path_in_out(self, p: str) -> str:
        """A path reported inside the staging folder, as it is once committed."""
        try:
            return str(self.out / Path(p).relative_to(self.stage))
        except ValueError:
            return p

    def commit(self) -> None:
        """Move the staged run into `out`, replacing an earlier run's files (and only those)."""
        self.out.mkdir(parents=True, exist_ok=True)
        for name in REPLAY_RUN_FILES:
            _remove(self.out / name)
        for entry in self.stage.iterdir():
            if entry.name != OWNER_NAME:
                entry.rename(self.out / entry.name)
        _remove(self.stage)
        _remove(failed_dir(self.out))  # an earlier failed attempt is superseded

    def fail(self, error: BaseException, frames: int, recording: Path) -> Path | None:
        """Keep `<out>.failed/` (config, the partial .rrd, FAILED.txt) when frames were
        replayed, else remove everything; `out` is left as it was. Returns the kept folder."""
        if frames == 0:
            _remove(self.stage)
            return None
        for entry in self.stage.iterdir():
            if entry.name not in KEPT_ON_FAILURE:
                _remove(entry)
        when = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        rrd = self.stage / INCOMPLETE_RRD_NAME
        kept = (
            f"replay.incomplete.rrd holds the {frames} frames logged before the failure "
            "(open it with `rerun`); config.yaml is the run's resolved config."
            if rrd.exists()
            else "config.yaml is the run's resolved config (no .rrd was being written)."
        )
        (self.stage / FAILED_NAME).write_text(
            f"replay of {recording} into {self.out} FAILED after {frames} frames ({when}):\n"
            f"{error}\n{kept}\nNothing else of this run is kept; {self.out} is as it was "
            "before this run.\n",
            encoding="utf-8",
        )
        target = failed_dir(self.out)
        _remove(target)
        self.stage.rename(target)
        return target


def failed_run_reason(run_dir: Path) -> str | None:
    """Why `run_dir` is not a finished replay (a failed or unfinished one), else None."""
    run_dir = Path(run_dir)
    marker = run_dir / FAILED_NAME
    if marker.is_file():
        first = marker.read_text(encoding="utf-8", errors="replace").splitlines()[1:2]
        return f"a failed replay ({first[0] if first else 'see FAILED.txt'})"
    if (run_dir / OWNER_NAME).is_file():
        return "an unfinished replay (still running, or killed; its files are not a run)"
    metrics = run_dir / "metrics.json"
    if metrics.is_file():  # a folder written before runs were staged
        try:
            status = json.loads(metrics.read_text(encoding="utf-8")).get("status")
        except (OSError, ValueError, AttributeError):
            return None  # unreadable: the reader of the run says so in its own words
        if status == "failed":
            return "a failed replay (metrics.json has status 'failed')"
    return None


def require_finished(run_dir: Path, what: str) -> None:
    """ReplayError (one line, exit 2) when `run_dir` is a failed or unfinished replay."""
    why = failed_run_reason(run_dir)
    if why is not None:
        raise ReplayError(f"{run_dir}: {why}; {what}")
