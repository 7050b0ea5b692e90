"""`vilam-viz compare RUN_DIR...`: the summaries of several replay runs side by side."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app
from vilam_viz.errors import ConfigError

FORMATS = ("table", "markdown", "csv", "latex")


@app.command("compare")
def compare_cmd(
    run_dirs: Annotated[list[Path], typer.Argument(help="Run directories (with metrics.json).")],
    fmt: Annotated[
        str, typer.Option("--format", "-f", help="table (terminal), markdown, csv or latex.")
    ] = "table",
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Print which run each label is and what differs between the runs (teacher, students,
    VLM target, planners, other settings), each run's per-method means (|Δv|, |Δω|, Fréchet, admissible share), attention
    agreement and the ablation rows (ViLAM vs its people-only target, vs no image history, with
    the history-dependence figures), best value per group in bold."""
    from vilam_viz.figures.compare import COMPARE_TITLES, compare_tables
    from vilam_viz.replay.staging import require_finished

    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r}: choose one of {', '.join(FORMATS)}")
    if config is not None or set_:
        raise ConfigError("compare reads finished runs; --config/--set do not apply")
    for d in run_dirs:
        require_finished(d, "compare reads finished runs")
    tables = compare_tables(run_dirs)
    # the runs and the means always; the other tables where the runs have rows for them
    shown = [(COMPARE_TITLES[k], x) for k, x in tables.items() if k in ("runs", "means") or x.rows]
    if fmt == "markdown":
        for _, x in shown:
            typer.echo(x.to_markdown())
    elif fmt == "csv":
        for _, x in shown:
            typer.echo(x.to_csv(), nl=False)
    elif fmt == "latex":
        for _, x in shown:
            typer.echo(x.to_latex())
    else:
        from rich.console import Console

        from vilam_viz.figures.compare import rich_table

        console = Console()
        for t, x in shown:
            console.print(rich_table(x, t))
