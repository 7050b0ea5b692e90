"""The `vilam-viz` typer application, its shared options, and the error boundary."""

# Subcommands live one per module in this package and register on `app`; heavy imports (torch, peft,
# rerun) happen inside the command functions so `--help` stays fast.

from __future__ import annotations

import logging
import os
import sys
import traceback
from pathlib import Path
from typing import Annotated, Any

import typer

try:  # typer >= 0.20 vendors click; older releases use the click package
    from typer._click import exceptions as _cx
except ImportError:  # pragma: no cover
    from click import exceptions as _cx  # type: ignore[no-redef]

from vilam_viz.errors import VilamError

app = typer.Typer(
    name="vilam-viz",
    help="ViLAM attention maps for social navigation: inspect, simulate, train, replay, evaluate.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

_state = {"debug": bool(os.environ.get("VILAM_DEBUG"))}

ConfigOpt = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="YAML config file (layered over the command's preset)."),
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set", "-s", help="Override one value, e.g. --set planner.v_max=0.8 (repeatable)."
    ),
]


def executor_opt(scope: str = "", default: str = "local") -> Any:
    """The `--executor` option of a command that runs tasks (`scope`: when it applies)."""
    return typer.Option(
        "--executor",
        help=f"{scope}local | processes | ray (default: {default}; ray needs the optional extra "
        "vilam-viz\\[ray]).",
    )


def workers_opt(help: str) -> Any:
    """The `--workers`/`-j` option (`help`: what runs in parallel)."""
    return typer.Option("--workers", "-j", help=help)


def ray_address_opt(scope: str = "") -> Any:
    """The `--ray-address` option (`scope`: when it applies)."""
    return typer.Option(
        "--ray-address",
        help=f"{scope}Ray cluster for --executor ray (HEAD:6379; default: env RAY_ADDRESS, else "
        "a local instance with --workers CPUs).",
    )


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks for errors.")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Log at INFO level.")] = False,
) -> None:
    """ViLAM attention maps for social navigation: inspect, simulate, train, replay, evaluate."""
    _state["debug"] = _state["debug"] or debug
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )


_COMMAND: dict[tuple[int, ...], Any] = {}


def _command() -> Any:
    """The click command typer builds from `app`, built once per set of registered commands:
    building it costs ~15 ms, which every in-process call of `main` (tests, a driver calling
    the CLI) paid again. Calling it is what `app(...)` does, less typer's pretty-traceback hook,
    which `pretty_exceptions_enable=False` leaves printing Python's own traceback anyway."""
    key = (len(app.registered_commands), len(app.registered_groups), id(app.registered_callback))
    if key not in _COMMAND:
        _COMMAND.clear()
        _COMMAND[key] = typer.main.get_command(app)
    return _COMMAND[key]


def main(argv: list[str] | None = None) -> None:
    """Console entry point: one line and exit code 2 for any VilamError (traceback with --debug)."""
    args = sys.argv[1:] if argv is None else argv
    if "--debug" in args:
        _state["debug"] = True
    try:
        rc = _command()(args=args, standalone_mode=False, prog_name="vilam-viz")
    except VilamError as err:
        if _state["debug"]:
            traceback.print_exc()
        print(f"vilam-viz: error: {err}", file=sys.stderr)
        sys.exit(2)
    except typer.Abort:
        print("vilam-viz: interrupted", file=sys.stderr)
        sys.exit(130)
    except _cx.ClickException as err:  # usage errors: click's own message, exit 2
        err.show()
        sys.exit(0 if isinstance(err, _cx.NoArgsIsHelpError) else err.exit_code)
    except KeyboardInterrupt:
        print("vilam-viz: interrupted", file=sys.stderr)
        sys.exit(130)
    sys.exit(rc if isinstance(rc, int) else 0)
