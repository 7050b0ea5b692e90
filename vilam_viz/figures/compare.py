"""Rows for `vilam-viz compare` and `export`: each run's per-method summary, attention agreement,
and the ablation rows (ViLAM vs its people-only-target and no-history ablations)."""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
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
from vilam_viz.figures.tables import MetricColumn, MetricsTable, latex_escape
from vilam_viz.replay.describe import read_run_config, run_facets

if TYPE_CHECKING:
    from rich.table import Table

__all__ = [
    "ABLATIONS",
    "ABLATION_COLUMNS",
    "COMPARE_TITLES",
    "HISTORY_COLUMNS",
    "LABEL_WIDTH",
    "RunsTable",
    "ablation_rows",
    "agreement_rows",
    "compare_tables",
    "history_rows",
    "rich_table",
    "run_label",
    "run_rows",
    "runs_table",
    "short_labels",
]

# the longest run label the tables use: with it the means table fits an 80-column terminal
LABEL_WIDTH = 12


def run_label(run_dir: Path, metrics: dict[str, Any]) -> str:
    """'<folder> (<frames> frames[, status])': a run as the runs table names it."""
    status = metrics.get("status", "?")
    extra = "" if status == "complete" else f", {status}"
    return f"{Path(run_dir).name} ({metrics.get('frames', 0)} frames{extra})"


def _folder_names(run_dirs: Sequence[Path]) -> list[str]:
    """Each run's folder name, with its parent where two folders share a name."""
    names = [Path(d).name for d in run_dirs]
    return [
        f"{Path(d).parent.name}/{n}" if names.count(n) > 1 else n
        for d, n in zip(run_dirs, names, strict=True)
    ]


def _trim(names: list[str]) -> list[str]:
    """The names less the word-wise prefix and suffix they all share (words split at _ - . /)."""
    words = [re.split(r"(?<=[_\-./])", n) for n in names]
    head = 0
    while all(len(w) > head + 1 for w in words) and len({w[head] for w in words}) == 1:
        head += 1
    tail = 0
    while all(len(w) > head + tail + 1 for w in words) and len({w[-1 - tail] for w in words}) == 1:
        tail += 1
    out = ["".join(w[head : len(w) - tail]) for w in words]
    return [o.strip("_-./") or o for o in out]


def short_labels(run_dirs: Sequence[Path], width: int = LABEL_WIDTH) -> list[str]:
    """A label per run that fits `width` characters: the folder names when they fit, else the
    part that tells them apart (their shared word-wise prefix and suffix removed: run_sample_
    full, run_sample_nohist -> full, nohist), else numbers #1, #2, ... The runs table says which
    run each label is."""
    names = _folder_names(run_dirs)
    for cand in (names, _trim(names) if len(names) > 1 else names):
        if len(set(cand)) == len(cand) and all(0 < len(c) <= width for c in cand):
            return cand
    return [f"#{i + 1}" for i in range(len(names))]


def _labelled(run_dirs: Sequence[Path]) -> list[tuple[Path, str, dict[str, Any]]]:
    return [
        (Path(d), lab, load_metrics(d))
        for d, lab in zip(run_dirs, short_labels(run_dirs), strict=True)
    ]


def run_rows(run_dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """One row per (run, method), keyed like `export.TABLE_COLUMNS`; 'run' is its short label."""
    out = []
    for _, label, m in _labelled(run_dirs):
        out += [{"run": label, **row} for row in metrics_rows(m)]
    return out


def agreement_rows(run_dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """One row per (run, map pair): mean cosine, SSIM and missed mass."""
    out = []
    for _, label, m in _labelled(run_dirs):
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
    for d, label, m in _labelled(run_dirs):
        out += run_ablation_rows(d, m, group_prefix=f"{label} · ")
    return out


def history_rows(run_dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """`ablation.run_history_rows` of every run, each row naming its run."""
    out = []
    for d, label, m in _labelled(run_dirs):
        out += [{"run": label, **r} for r in run_history_rows(d, m)]
    return out


@dataclass
class RunsTable:
    """Text columns, one row per run: its label, its folder and what differs between the runs
    (the same interface as `MetricsTable` where `compare` prints it; no best values)."""

    columns: list[tuple[str, str]]  # (key, header)
    rows: list[dict[str, str]] = field(default_factory=list)

    def to_markdown(self) -> str:
        """The table as Markdown."""
        lines = [
            "| " + " | ".join(h for _, h in self.columns) + " |",
            "|" + "|".join("---" for _ in self.columns) + "|",
        ]
        for r in self.rows:
            cells = [r.get(k, "").replace("|", "\\|") for k, _ in self.columns]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """The table as CSV (one column per key)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow([k for k, _ in self.columns])
        for r in self.rows:
            w.writerow([r.get(k, "") for k, _ in self.columns])
        return buf.getvalue()

    def to_latex(self, caption: str | None = None) -> str:
        """A `tabular` of the runs (wrapped in a table environment when a caption is given)."""
        spec = "|" + "|".join("l" for _ in self.columns) + "|"
        lines = [
            rf"\begin{{tabular}}{{{spec}}}",
            r"\hline",
            " & ".join(rf"\textbf{{{latex_escape(h)}}}" for _, h in self.columns) + r" \\",
            r"\hline",
        ]
        for r in self.rows:
            lines.append(" & ".join(latex_escape(r.get(k, "")) for k, _ in self.columns) + r" \\")
        lines += [r"\hline", r"\end{tabular}"]
        body = "\n".join(lines)
        if caption is None:
            return body + "\n"
        cap = rf"\caption{{{latex_escape(caption)}}}"
        return "\n".join([r"\begin{table}[t]", r"\centering", body, cap, r"\end{table}"]) + "\n"


# the config keys the named columns already show (or that never tell runs apart)
_COVERED = (
    "name",
    "models.",
    "methods.",
    "vlm.source",
    "vlm.model",
    "vlm.annotations",
    "vlm.prompt_version",
    "vlm.oracle.model",
    "rerun.",
    "pipeline.",
    "max_frames",
)


def _flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{key}."))
        else:
            out[key] = str(v)
    return out


def _differing(values: Sequence[Mapping[str, str]]) -> list[str]:
    keys: list[str] = []
    for v in values:
        keys += [k for k in v if k not in keys]
    return [k for k in keys if len({v.get(k, "–") for v in values}) > 1]


def runs_table(run_dirs: Sequence[Path]) -> RunsTable:
    """Which run each label is (its folder, frames, status) and, as columns, every setting that
    differs between the runs: recording, human, teacher, each student, VLM target, methods,
    variants, the planners' differing parameters, and any other differing config key (from each
    run's resolved config.yaml and its metrics.json notes). A setting all runs share is left
    out: the table shows what tells them apart."""
    runs = _labelled(run_dirs)
    cfgs = [read_run_config(d) for d, _, _ in runs]
    facets = [run_facets(m, c) for (_, _, m), c in zip(runs, cfgs, strict=True)]
    named = [{k: v for k, v in f.items() if not k.startswith("planner ")} for f in facets]
    planner = [
        {k[len("planner ") :]: v for k, v in f.items() if k.startswith("planner ")} for f in facets
    ]
    planner_leaves = [
        {
            f"{m} {kv.split('=', 1)[0]}": kv.split("=", 1)[1]
            for m, text in p.items()
            for kv in text.split(" ")
            if "=" in kv
        }
        for p in planner
    ]
    other = [{k: v for k, v in _flat(c).items() if not k.startswith(_COVERED)} for c in cfgs]
    columns = [("label", "Label"), ("run", "Run")]
    rows: list[dict[str, str]] = [{"label": label, "run": run_label(d, m)} for d, label, m in runs]
    if len(runs) > 1:
        for key in _differing(named):
            columns.append((key, key))
            for r, n in zip(rows, named, strict=True):
                r[key] = n.get(key, "–")
        diff = _differing(planner_leaves)
        if diff:
            columns.append(("planner", "planner"))
            for r, p in zip(rows, planner_leaves, strict=True):
                r["planner"] = ", ".join(f"{k}={p.get(k, '–')}" for k in diff)
        diff = _differing(other)
        if diff:
            columns.append(("settings", "other settings"))
            for r, o in zip(rows, other, strict=True):
                r["settings"] = ", ".join(f"{k}={o.get(k, '–')}" for k in diff)
    return RunsTable(columns, rows)


# the `compare` tables by key, with their titles, in the order they are shown
COMPARE_TITLES = {
    "runs": "Runs: which run each label is, and what differs between them",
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


def compare_tables(run_dirs: Sequence[Path]) -> dict[str, MetricsTable | RunsTable]:
    """The `vilam-viz compare` tables of `run_dirs` by `COMPARE_TITLES` key: the runs (labels
    and what differs), per-method means, attention agreement, ablation rows and history
    dependence. Every table names a run by its short label (`short_labels`)."""
    cols = [MetricColumn(k, label, hib, f) for k, label, hib, f in TABLE_COLUMNS]
    return {
        "runs": runs_table(run_dirs),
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


def rich_table(table: MetricsTable | RunsTable, title: str) -> Table:
    """A MetricsTable as a rich Table for the terminal (best values bold), or the runs table."""
    from rich.table import Table

    if isinstance(table, RunsTable):
        t = Table(title=title)
        for _, header in table.columns:
            t.add_column(header, overflow="fold")
        for r in table.rows:
            t.add_row(*(r.get(k, "") for k, _ in table.columns))
        return t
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
    legend, table, agree = tables["runs"], tables["means"], tables["agreement"]
    md = legend.to_markdown() + "\n" + table.to_markdown()
    md += "\n" + agree.to_markdown() if agree.rows else ""
    atomic_write_text(out / "compare.md", md)
    atomic_write_text(out / "compare.csv", table.to_csv())
    return {"compare": str(out / "compare.md")}
