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
    """Print each run's per-method means (|Δv|, |Δω|, Fréchet, admissible share), attention
    agreement and the ablation rows (ViLAM vs its people-only target, vs no image history, with
    the history-dependence figures), best value per group in bold."""
    from vilam_viz.figures.tables import MetricColumn, MetricsTable
    from vilam_viz.replay.compare import (
        ABLATION_COLUMNS,
        HISTORY_COLUMNS,
        ablation_rows,
        agreement_rows,
        history_rows,
        run_rows,
    )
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
    ablation = MetricsTable(
        ablation_rows(run_dirs),
        ABLATION_COLUMNS,
        row_key="row",
        group_key="group",
        row_header="Method",
        group_header="Run · ablation",
    )
    history = MetricsTable(
        history_rows(run_dirs),
        HISTORY_COLUMNS,
        row_key="row",
        group_key="run",
        row_header="Student",
        group_header="Run",
    )
    titles = [
        "Open-loop errors against the human (means per frame)",
        "Attention agreement (means per frame)",
        "Ablations: ViLAM vs its people-only target and vs no image history (means per frame)",
        "History dependence of ViLAM's map",
    ]
    shown = [(t, x) for t, x in zip(titles, (table, atable, ablation, history), strict=True)]
    shown = [(t, x) for i, (t, x) in enumerate(shown) if i == 0 or x.rows]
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

        from vilam_viz.replay.compare import rich_table

        console = Console()
        for t, x in shown:
            console.print(rich_table(x, t))
