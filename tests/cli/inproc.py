"""`vilam-viz ARGS` run in this process (no interpreter start per call, for the many-run tests):
exit code, stdout and stderr; an exception escaping the entry point fails the test (that is what
a user would see as a traceback)."""

from __future__ import annotations

import contextlib
import io
import traceback
from dataclasses import dataclass

import pytest

from vilam_viz.cli import main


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
