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
    """Print each run's per-method means (|Δv|, |Δω|, Fréchet, admissible share) and attention
    agreement, best value per run in bold."""
    from vilam_viz.figures.tables import MetricColumn, MetricsTable
    from vilam_viz.replay.compare import agreement_rows, run_rows
    from vilam_viz.replay.export import TABLE_COLUMNS
    from vilam_viz.replay.staging import require_finished

    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r}: choose one of {', '.join(FORMATS)}")
    if config is not None or set_:
        raise ConfigError("compare reads finished runs; --config/--set do not apply")
    for d in run_dirs:
        require_finished(d, "compare reads finished runs")
    rows = run_rows(run_dirs)
    cols = [MetricColumn(k, label, hib, f) for k, label, hib, f in TABLE_COLUMNS]
    table = MetricsTable(rows, cols, group_key="run", group_header="Run")
    agree = agreement_rows(run_dirs)
    acols = [
        MetricColumn("cosine", "cosine ↑", True, "{:.3f}"),
        MetricColumn("ssim", "SSIM ↑", True, "{:.3f}"),
        MetricColumn("missed", "missed mass ↓", False, "{:.3f}"),
    ]
    atable = MetricsTable(
        agree, acols, row_key="pair", group_key="run", row_header="Maps", group_header="Run"
    )
    if fmt == "markdown":
        typer.echo(table.to_markdown())
        if agree:
            typer.echo(atable.to_markdown())
    elif fmt == "csv":
        typer.echo(table.to_csv(), nl=False)
        if agree:
            typer.echo(atable.to_csv(), nl=False)
    elif fmt == "latex":
        typer.echo(table.to_latex())
        if agree:
            typer.echo(atable.to_latex())
    else:
        from rich.console import Console

        from vilam_viz.replay.compare import rich_table

        console = Console()
        console.print(rich_table(table, "Open-loop errors against the human (means per frame)"))
        if agree:
            console.print(rich_table(atable, "Attention agreement (means per frame)"))
