"""MkDocs hook: generate the CLI reference from the commands' own `--help`, and the API pages.

Nothing here is a hand copy: `cli.md` is every subcommand's `--help` as the installed typer app
prints it, and each `api/<stage>.md` is a mkdocstrings directive per public module found in the
package at build time, so a new command or module appears in the manual without an edit.
"""

from __future__ import annotations

import pkgutil
import re
from pathlib import Path
from typing import Any

from mkdocs.structure.files import File, Files

import vilam_viz

ROOT = Path(vilam_viz.__file__).resolve().parent.parent  # the package, wherever the docs are built

# Data-flow order of the subcommands (unknown ones follow, alphabetically).
CLI_ORDER = [
    "config",
    "inspect",
    "simulate",
    "pretrain",
    "annotate",
    "distill",
    "replay",
    "compare",
    "export",
    "demo",
    "evaluate",
]

# api/<page>.md -> (title, packages). "shared" collects everything that is not a stage below.
API_PAGES = {
    "recording": ("Recordings", ["vilam_viz.recording"]),
    "sim": ("Simulator", ["vilam_viz.sim"]),
    "models": ("Attention models", ["vilam_viz.models"]),
    "vlm": ("VLM target", ["vilam_viz.vlm"]),
    "planning": ("Planner", ["vilam_viz.planning"]),
    "train": ("Training: pretraining and distillation", ["vilam_viz.train"]),
    "metrics": ("Metrics", ["vilam_viz.metrics"]),
    "replay": ("Replay", ["vilam_viz.replay"]),
    "evaluate": ("Closed-loop evaluation", ["vilam_viz.evaluate"]),
    "viz": ("Visualisation (Rerun)", ["vilam_viz.viz"]),
    "figures": ("Figures and tables", ["vilam_viz.figures"]),
}
NOT_API = {"vilam_viz.cli"}  # the command line is documented by cli.md


def cli_help(args: list[str], width: int = 100) -> str:
    """The text `vilam-viz ARGS` prints (run in-process through typer's test runner)."""
    from typer.testing import CliRunner

    from vilam_viz.cli import app

    env = {"TERMINAL_WIDTH": str(width), "COLUMNS": str(width), "NO_COLOR": "1"}
    result = CliRunner().invoke(app, args, prog_name="vilam-viz", env=env)
    if result.exit_code != 0:
        raise RuntimeError(f"vilam-viz {' '.join(args)} exited {result.exit_code}: {result.output}")
    return "\n".join(line.rstrip() for line in result.output.strip("\n").splitlines())


def subcommands() -> list[str]:
    """Names of the `vilam-viz` subcommands, in data-flow order."""
    import typer

    from vilam_viz.cli import app

    names = list(typer.main.get_command(app).commands)  # type: ignore[attr-defined]
    known = [n for n in CLI_ORDER if n in names]
    return known + sorted(n for n in names if n not in CLI_ORDER)


def cli_markdown() -> str:
    """The CLI reference page."""
    import typer

    from vilam_viz.cli import app

    group = typer.main.get_command(app)
    parts = [
        "# CLI reference",
        "",
        "Generated when the docs are built, from each command's own `--help` (nothing here is",
        "copied by hand). What each command is for, with examples, is on its stage's page.",
        "",
        "| command | what it does |",
        "|---|---|",
    ]
    for name in subcommands():
        short = group.commands[name].get_short_help_str(limit=120)  # type: ignore[attr-defined]
        short = short.replace("|", "\\|")  # a literal | inside a Markdown table cell
        parts.append(f"| [`vilam-viz {name}`](#vilam-viz-{name}) | {short} |")
    parts += [
        "",
        "## `vilam-viz`",
        "",
        "```text",
        cli_help(["--help"]),
        "```",
    ]
    for name in subcommands():
        parts += ["", f"## `vilam-viz {name}`", "", "```text", cli_help([name, "--help"]), "```"]
    return "\n".join(parts) + "\n"


def _public_modules(package: str) -> list[str]:
    """`package` itself when it declares `__all__`, else each public module under it."""
    path = ROOT / package.replace(".", "/")
    init = path / "__init__.py"
    if re.search(r"^__all__\s*=", init.read_text(encoding="utf-8"), re.MULTILINE):
        return [package]
    mods = []
    for info in pkgutil.iter_modules([str(path)]):
        if not info.name.startswith("_"):
            mods += (
                _public_modules(f"{package}.{info.name}")
                if info.ispkg
                else [f"{package}.{info.name}"]
            )
    return mods


def _shared_modules() -> list[str]:
    """Top-level modules and packages of vilam_viz that are not a stage page (camera, config, ...)."""
    staged = {p for _, pkgs in API_PAGES.values() for p in pkgs} | NOT_API
    mods = []
    for info in pkgutil.iter_modules([str(ROOT / "vilam_viz")]):
        name = f"vilam_viz.{info.name}"
        if info.name.startswith("_") or name in staged:
            continue
        mods += _public_modules(name) if info.ispkg else [name]
    return mods


def api_markdown(page: str) -> str:
    """One API page: a mkdocstrings directive per public module of its packages."""
    if page == "shared":
        title, mods = "Shared modules", _shared_modules()
    else:
        title, pkgs = API_PAGES[page]
        mods = [m for p in pkgs for m in _public_modules(p)]
    parts = [f"# {title}", "", "Generated from the docstrings when the docs are built.", ""]
    for mod in mods:
        parts += [f"::: {mod}", ""]
    return "\n".join(parts)


def api_index() -> str:
    """The API landing page."""
    lines = [
        "# Python API",
        "",
        "Generated from the docstrings (mkdocstrings) when the docs are built; one page per",
        "stage of the data flow. A package that declares `__all__` is documented as that public",
        "surface; otherwise each of its public modules is.",
        "",
    ]
    for page, (title, _) in API_PAGES.items():
        lines.append(f"- [{title}]({page}.md)")
    lines.append("- [Shared modules](shared.md): camera model, configuration, errors, types")
    return "\n".join(lines) + "\n"


def on_files(files: Files, config: Any) -> Files:
    """Add the generated pages to the site (they exist only in the build, never in git)."""
    generated = {"cli.md": cli_markdown(), "api/index.md": api_index()}
    generated |= {f"api/{page}.md": api_markdown(page) for page in [*API_PAGES, "shared"]}
    for src, content in generated.items():
        files.append(File.generated(config, src, content=content))
    return files
