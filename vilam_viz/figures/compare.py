"""Rows for `vilam-viz compare` and `export`: each run's per-method summary, attention agreement,
and the ablation rows (ViLAM vs its people-only-target and no-history ablations)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vilam_viz.config import atomic_write_text
from vilam_viz.figures.ablation import (
    ABLATION_COLUMNS,
    ABLATIONS,
    HISTORY_COLUMNS,
    run_ablation_rows,
    run_history_rows,
)
from vilam_viz.figures.export import TABLE_COLUMNS, load_metrics, metrics_rows
from vilam_viz.figures.tables import MetricColumn, MetricsTable

if TYPE_CHECKING:
    from rich.table import Table

__all__ = [
    "ABLATIONS",
    "ABLATION_COLUMNS",
    "COMPARE_TITLES",
    "HISTORY_COLUMNS",
    "ablation_rows",
    "agreement_rows",
    "compare_tables",
    "history_rows",
    "rich_table",
    "run_label",
    "run_rows",
]


def run_label(run_dir: Path, metrics: dict[str, Any]) -> str:
    """'<folder> (<frames> frames[, status])' for a table row."""
    status = metrics.get("status", "?")
    extra = "" if status == "complete" else f", {status}"
    return f"{Path(run_dir).name} ({metrics.get('frames', 0)} frames{extra})"


def run_rows(run_dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """One row per (run, method), keyed like `export.TABLE_COLUMNS`."""
    out = []
    for d in run_dirs:
        m = load_metrics(d)
        label = run_label(d, m)
        out += [{"run": label, **row} for row in metrics_rows(m)]
    return out


def agreement_rows(run_dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """One row per (run, map pair): mean cosine, SSIM and missed mass."""
    out = []
    for d in run_dirs:
        m = load_metrics(d)
        label = run_label(d, m)
        pairs: dict[str, dict[str, Any]] = {}
        for key, s in m["summary"].items():
            parts = key.split("/")
            if len(parts) == 3 and parts[0] == "agreement":
                pairs.setdefault(parts[1], {"run": label, "pair": parts[1]})[parts[2]] = s.get(
                    "mean"
                )
        out += list(pairs.values())
    return out


def ablation_rows(run_dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """`ablation.run_ablation_rows` of every run, its group named after the run."""
    out = []
    for d in run_dirs:
        m = load_metrics(d)
        out += run_ablation_rows(d, m, group_prefix=f"{run_label(d, m)} · ")
    return out


def history_rows(run_dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """`ablation.run_history_rows` of every run, each row naming its run."""
    out = []
    for d in run_dirs:
        m = load_metrics(d)
        out += [{"run": run_label(d, m), **r} for r in run_history_rows(d, m)]
    return out


# the `compare` tables by key, with their titles, in the order they are shown
COMPARE_TITLES = {
    "means": "Open-loop errors against the human (means per frame)",
    "agreement": "Attention agreement (means per frame)",
    "ablation": "Ablations: ViLAM vs its people-only target and vs no image history (means per frame)",
    "history": "History dependence of ViLAM's map",
}
AGREEMENT_COLUMNS = (
    MetricColumn("cosine", "cosine ↑", True, "{:.3f}"),
    MetricColumn("ssim", "SSIM ↑", True, "{:.3f}"),
    MetricColumn("missed", "missed mass ↓", False, "{:.3f}"),
)


def compare_tables(run_dirs: Sequence[Path]) -> dict[str, MetricsTable]:
    """The `vilam-viz compare` tables of `run_dirs` by `COMPARE_TITLES` key: per-method means,
    attention agreement, ablation rows and history dependence."""
    cols = [MetricColumn(k, label, hib, f) for k, label, hib, f in TABLE_COLUMNS]
    return {
        "means": MetricsTable(run_rows(run_dirs), cols, group_key="run", group_header="Run"),
        "agreement": MetricsTable(
            agreement_rows(run_dirs),
            AGREEMENT_COLUMNS,
            row_key="pair",
            group_key="run",
            row_header="Maps",
            group_header="Run",
        ),
        "ablation": MetricsTable(
            ablation_rows(run_dirs),
            ABLATION_COLUMNS,
            row_key="row",
            group_key="group",
            row_header="Method",
            group_header="Run · ablation",
        ),
        "history": MetricsTable(
            history_rows(run_dirs),
            HISTORY_COLUMNS,
            row_key="row",
            group_key="run",
            row_header="Student",
            group_header="Run",
        ),
    }


def _rich_bold(text: str) -> str:
    return f"[bold]{text}[/bold]"


def rich_table(table: MetricsTable, title: str) -> Table:
    """A MetricsTable as a rich Table for the terminal (best values bold)."""
    from rich.table import Table

    best = table.best()
    t = Table(title=title)
    if table.group_key:
        t.add_column(table.group_header)
    t.add_column(table.row_header)
    for c in table.columns:
        t.add_column(c.label, justify="right")
    last = None
    for i, r in enumerate(table.rows):
        cells = []
        if table.group_key:
            g = str(r.get(table.group_key, ""))
            cells.append(g if g != last else "")
            last = g
        cells.append(table.label(r))
        for c in table.columns:  # value, interval and mark as in the Markdown; the value bold
            cells.append(table.cell(r, c, _rich_bold if (i, c.key) in best else None))
        t.add_row(*cells)
    return t


def write_compare_tables(out: Path, runs: Sequence[Path]) -> dict[str, str]:
    """Write the compare tables of `runs` as `out/compare.md` and `.csv` (a batch's summary)."""
    tables = compare_tables(list(runs))
    table, agree = tables["means"], tables["agreement"]
    md = table.to_markdown() + ("\n" + agree.to_markdown() if agree.rows else "")
    atomic_write_text(out / "compare.md", md)
    atomic_write_text(out / "compare.csv", table.to_csv())
    return {"compare": str(out / "compare.md")}
