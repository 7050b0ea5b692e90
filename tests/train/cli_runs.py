"""`python tests/train/cli_runs.py [--each DIR] ARGS [--then ARGS ...]`: several `vilam-viz`
commands one after another in one process, each through the CLI's own entry point
(`vilam_viz.cli.main`, as `python -m vilam_viz ARGS` runs it). A fresh process pays seconds of
imports (torch; peft, transformers behind it) before it trains, so the training tests run the
independent runs they check in one process; a resumed run is a fresh process's first command,
a killed one its process's last (SIGKILLed for real).

Without `--each` it stops at the first command that fails, with its exit code. With `--each DIR`
every command runs whatever the others did: command k's stderr goes to DIR/k.stderr (file
descriptor 2 itself, so every writer's lines land there) and its exit code to DIR/k.rc."""

from __future__ import annotations

import os
import sys
import traceback
from pathlib import Path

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


def run_one(args: list[str]) -> int:
    """`vilam-viz ARGS` in this process; its exit code."""
    from vilam_viz.cli import main

    try:
        main(args)
    except SystemExit as stop:
        return stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    return 0


def run_each(argv: list[str], out: Path) -> None:
    """Every command of `argv`, its stderr and exit code written under `out` (0.stderr, 0.rc...)."""
    saved = os.dup(2)
    try:
        for k, args in enumerate(commands(argv)):
            sys.stderr.flush()
            with (out / f"{k}.stderr").open("wb") as err:
                os.dup2(err.fileno(), 2)
                try:
                    code = run_one(args)
                except Exception:  # as the interpreter reports it, and on to the next
                    traceback.print_exc()
                    code = 1
                sys.stderr.flush()
            os.dup2(saved, 2)
            (out / f"{k}.rc").write_text(str(code))
    finally:
        os.dup2(saved, 2)


def run_all(argv: list[str]) -> int:
    """Run each command up to the first that fails; its exit code, or 0."""
    for args in commands(argv):
        code = run_one(args)
        if code:
            return code
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--each"]:
        run_each(sys.argv[3:], Path(sys.argv[2]))
    else:
        sys.exit(run_all(sys.argv[1:]))
