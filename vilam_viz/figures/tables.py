"""The metrics table in the paper's layout (group rows × methods, best value bold) as Markdown, CSV
and LaTeX."""

# The metrics table in the paper's layout (group rows × methods, best value bold) as Markdown, CSV
# and LaTeX, from plain row dicts (e.g. `metrics.aggregate_episodes` per scenario and method).
#
# "Best" is judged on the values as printed (rounded to the column's format), so two entries that
# read the same are both bold; missing values (None/NaN) print as a dash and are never best.
#
# A column may carry an interval and a mark from the same row: `interval` names the row keys of
# the bounds, printed after the value as "[low, high]" in the column's format, and `mark` names a
# row key holding a short text printed last (a significance mark such as † or ‡). Only the value
# is bold; the CSV gets the bounds and the mark as columns of their own.

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vilam_viz.figures.io import atomic_write_text
from vilam_viz.figures.style import method_label

__all__ = ["PAPER_COLUMNS", "MetricColumn", "MetricsTable", "latex_escape", "write_tables"]


@dataclass(frozen=True)
class MetricColumn:
    key: str  # key in the row dicts
    label: str  # header; ↑ / ↓ are turned into LaTeX arrows
    higher_is_better: bool
    fmt: str = "{:.3f}"
    interval: tuple[str, str] | None = None  # row keys of the bounds, shown "[low, high]"
    mark: str | None = None  # row key of a text shown after the cell (e.g. "†")
    judged: bool = True  # False: never bold (counts, p-values)


PAPER_COLUMNS: tuple[MetricColumn, ...] = (
    MetricColumn("success_rate", "Success Rate (%) ↑", True, "{:.0f}"),
    MetricColumn("time_to_goal_s", "Time to Goal (s) ↓", False, "{:.1f}"),
    MetricColumn("frechet", "Fréchet Distance (m) ↓", False, "{:.3f}"),
)

_LATEX_ESCAPES = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


def _latex(text: str) -> str:
    out = "".join(_LATEX_ESCAPES.get(c, c) for c in text)
    out = out.replace("↑", r"$\uparrow$").replace("↓", r"$\downarrow$")
    return out.replace("†", r"$^{\dagger}$").replace("‡", r"$^{\ddagger}$")


def latex_escape(text: str) -> str:
    """Text for a LaTeX table cell: special characters escaped, ↑ / ↓ as math arrows."""
    return _latex(text)


def _number(v: Any) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _shown_value(text: str, raw: Any) -> float:
    try:
        return float(text)
    except ValueError:  # a format with units or symbols: fall back to the raw value
        return float(raw)


class MetricsTable:
    """Rows of metrics, grouped (e.g. by scenario) with the best value of each group bold."""

    def __init__(
        self,
        rows: Sequence[Mapping[str, Any]],
        columns: Sequence[MetricColumn] = PAPER_COLUMNS,
        *,
        row_key: str = "method",
        group_key: str | None = "scenario",
        row_header: str = "Method",
        group_header: str = "Scenario",
        labels: Mapping[str, str] | None = None,
    ) -> None:
        self.rows = [dict(r) for r in rows]
        self.columns = list(columns)
        self.row_key, self.group_key = row_key, group_key
        self.row_header, self.group_header = row_header, group_header
        self.labels = dict(labels or {})
        self._groups: dict[Any, list[int]] = {}
        for i, r in enumerate(self.rows):
            self._groups.setdefault(r.get(group_key) if group_key else None, []).append(i)

    def label(self, row: Mapping[str, Any]) -> str:
        """A row's label (its `row_key` value)."""
        name = str(row.get(self.row_key, ""))
        return self.labels.get(name, method_label(name))

    def text(self, row: Mapping[str, Any], col: MetricColumn) -> str:
        """The value of `col` in `row`, formatted (what "best" is judged on)."""
        v = _number(row.get(col.key))
        return "–" if v is None else col.fmt.format(v)

    def cell(
        self, row: Mapping[str, Any], col: MetricColumn, bold: Callable[[str], str] | None = None
    ) -> str:
        """A cell as shown: the value (through `bold` when given), its interval "[low, high]"
        where the row has both bounds, and its mark."""
        value = self.text(row, col)
        out = bold(value) if bold is not None else value
        if value == "–":
            return out
        if col.interval is not None:
            low, high = (_number(row.get(k)) for k in col.interval)
            if low is not None and high is not None:
                out += f" [{col.fmt.format(low)}, {col.fmt.format(high)}]"
        if col.mark is not None and row.get(col.mark):
            out += str(row[col.mark])
        return out

    def best(self) -> set[tuple[int, str]]:
        """(row index, column key) of every best entry within its group."""
        out: set[tuple[int, str]] = set()
        for idx in self._groups.values():
            for col in self.columns:
                if not col.judged:
                    continue
                shown = {
                    i: self.text(self.rows[i], col)
                    for i in idx
                    if _number(self.rows[i].get(col.key)) is not None
                }
                if not shown:
                    continue
                values = {i: _shown_value(s, self.rows[i].get(col.key)) for i, s in shown.items()}
                target = max(values.values()) if col.higher_is_better else min(values.values())
                out |= {(i, col.key) for i, v in values.items() if v == target}
        return out

    def to_markdown(self) -> str:
        """The table as Markdown, the best value of each column bold."""
        best = self.best()
        head = (
            ([self.group_header] if self.group_key else [])
            + [self.row_header]
            + [c.label for c in self.columns]
        )
        lines = [
            "| " + " | ".join(head) + " |",
            "|"
            + "|".join(["---"] * (len(head) - len(self.columns)) + ["---:"] * len(self.columns))
            + "|",
        ]
        for group, idx in self._groups.items():
            for n, i in enumerate(idx):
                r = self.rows[i]
                cells = [str(group) if n == 0 else ""] if self.group_key else []
                cells.append(self.label(r))
                for c in self.columns:
                    cells.append(self.cell(r, c, _md_bold if (i, c.key) in best else None))
                lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """Plain numbers at full precision (no bold), each column followed by its interval's
        bounds and its mark where it has them; a `best` column lists the row's best keys."""
        best = self.best()
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        keys = ([self.group_key] if self.group_key else []) + [self.row_key]
        numeric: list[str] = []
        text: set[str] = set()
        for c in self.columns:
            for k in (c.key, *(c.interval or ())):
                if k not in numeric:
                    numeric.append(k)
            if c.mark is not None and c.mark not in numeric:
                numeric.append(c.mark)
                text.add(c.mark)
        w.writerow([*keys, *numeric, "best"])
        for i, r in enumerate(self.rows):
            vals = [
                str(r.get(k) or "") if k in text else _csv_number(_number(r.get(k)))
                for k in numeric
            ]
            w.writerow(
                [
                    *(r.get(k, "") for k in keys),
                    *vals,
                    ";".join(c.key for c in self.columns if (i, c.key) in best),
                ]
            )
        return buf.getvalue()

    def to_latex(self, caption: str | None = None, label: str | None = None) -> str:
        """A `tabular` like the paper's (needs `\\usepackage{multirow}`), wrapped in a table
        environment when a caption is given."""
        best = self.best()
        ncols = (1 if self.group_key else 0) + 1 + len(self.columns)
        spec = "|" + "|".join(["c"] * (ncols - len(self.columns)) + ["r"] * len(self.columns)) + "|"
        head = (
            ([self.group_header] if self.group_key else [])
            + [self.row_header]
            + [c.label for c in self.columns]
        )
        lines = [
            rf"\begin{{tabular}}{{{spec}}}",
            r"\hline",
            " & ".join(rf"\textbf{{{_latex(h)}}}" for h in head) + r" \\",
            r"\hline",
        ]
        for group, idx in self._groups.items():
            for n, i in enumerate(idx):
                r = self.rows[i]
                cells = []
                if self.group_key:
                    cells.append(
                        rf"\multirow{{{len(idx)}}}{{*}}{{{_latex(str(group))}}}" if n == 0 else ""
                    )
                cells.append(_latex(self.label(r)))
                for c in self.columns:
                    t = _latex(self.cell(r, c, _tex_bold if (i, c.key) in best else None))
                    cells.append(t.replace("\x00", r"\textbf{").replace("\x01", "}"))
                lines.append(" & ".join(cells) + r" \\")
            lines.append(r"\hline")
        lines.append(r"\end{tabular}")
        body = "\n".join(lines)
        if caption is None:
            return body + "\n"
        out = [r"\begin{table}[t]", r"\centering", body, rf"\caption{{{_latex(caption)}}}"]
        if label:
            out.append(rf"\label{{{label}}}")
        out.append(r"\end{table}")
        return "\n".join(out) + "\n"


def _md_bold(text: str) -> str:
    return f"**{text}**"


def _tex_bold(text: str) -> str:
    # placeholders that survive `_latex`'s escaping; `to_latex` turns them into \textbf{...}
    return f"\x00{text}\x01"


def _csv_number(v: float | None) -> str:
    return "" if v is None else repr(v)


def write_tables(table: MetricsTable, out_base: Path, *, caption: str | None = None) -> list[Path]:
    """`out_base.md`, `.csv` and `.tex`, each written atomically; returns the paths."""
    out_base = Path(out_base)
    paths = []
    for ext, text in (
        ("md", table.to_markdown()),
        ("csv", table.to_csv()),
        ("tex", table.to_latex(caption)),
    ):
        p = out_base.with_name(f"{out_base.name}.{ext}")
        atomic_write_text(p, text)
        paths.append(p)
    return paths
