"""`python tests/train/cli_runs.py ARGS [--then ARGS ...]`: several `vilam-viz` commands one after
another in one process, each through the CLI's own entry point (`vilam_viz.cli.main`, as
`python -m vilam_viz ARGS` runs it). A fresh process pays seconds of imports (torch, peft) before
it trains, so the training tests run the uninterrupted runs they compare in one process; kills
and resumes stay processes of their own. Stops at the first command that fails, with its code."""

from __future__ import annotations

import sys

from vilam_viz.cli import main

THEN = "--then"


def commands(argv: list[str]) -> list[list[str]]:
    """`argv` split at each `--then`."""
    out: list[list[str]] = [[]]
    for arg in argv:
        if arg == THEN:
            out.append([])
        else:
            out[-1].append(arg)
    return out


def run_all(argv: list[str]) -> int:
    """Run each command; the first non-zero exit code, or 0."""
    for args in commands(argv):
        try:
            main(args)
        except SystemExit as stop:
            code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
            if code:
                return code
    return 0


if __name__ == "__main__":
    sys.exit(run_all(sys.argv[1:]))
