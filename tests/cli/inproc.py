"""`vilam-viz ARGS` run in this process (no interpreter start per call, for the many-run tests):
exit code, stdout and stderr; an exception escaping the entry point fails the test (that is what
a user would see as a traceback)."""

from __future__ import annotations

import contextlib
import io
import traceback
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from vilam_viz.cli import main
from vilam_viz.config import PROJECT_ROOT


@dataclass
class Result:
    rc: int
    out: str
    err: str


def run(*args: str) -> Result:
    out, err = io.StringIO(), io.StringIO()
    rc: int | str | None = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(list(args))
        except SystemExit as e:
            rc = e.code
        except BaseException:  # what a user would see as a traceback
            pytest.fail(f"vilam-viz {' '.join(args)} raised:\n{traceback.format_exc()}")
    assert isinstance(rc, int), rc
    return Result(rc, out.getvalue(), err.getvalue())


@contextlib.contextmanager
def like_run_cli() -> Iterator[None]:
    """What `tests.replay.fixtures.run_cli` gives its subprocess, for commands run here: the
    project root as the working folder (relative paths resolve the same) and one torch thread
    (tiny models on a shared 2-core machine); both restored after."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(PROJECT_ROOT)
            yield
    finally:
        torch.set_num_threads(threads)
