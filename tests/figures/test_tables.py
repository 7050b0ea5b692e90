"""The metrics table: paper layout, best value bold per scenario, three formats with the same numbers."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest

from vilam_viz.figures.tables import PAPER_COLUMNS, MetricColumn, MetricsTable, write_tables

# The paper's Table 2, scenarios 1 and 2 (success %, time to goal s, Fréchet).
PAPER = {
    "Scen. 1": [
        ("dwa_lidar", 80, 13.6, 1.631),
        ("vlm_online", 80, 21.4, 0.537),
        ("vanp", 70, 16.3, 1.321),
        ("vilam_no_history", 80, 14.1, 0.643),
        ("vilam", 100, 12.2, 0.431),
    ],
    "Scen. 2": [
        ("dwa_lidar", 20, 14.2, 1.219),
        ("vlm_online", 60, 21.4, 0.755),
        ("vanp", 40, 17.9, 1.446),
        ("vilam_no_history", 60, 18.3, 1.256),
        ("vilam", 90, 15.5, 0.732),
    ],
}


def paper_rows() -> list[dict]:
    return [
        {"scenario": s, "method": m, "success_rate": sr, "time_to_goal_s": t, "frechet": f}
        for s, rows in PAPER.items()
        for m, sr, t, f in rows
    ]


def test_best_values_match_the_papers_bolding() -> None:
    table = MetricsTable(paper_rows())
    best = table.best()
    # the paper bolds ViLAM everywhere in scenario 1, and DWA's time to goal in scenario 2
    assert {(i, k) for i, k in best if i < 5} == {
        (4, "success_rate"),
        (4, "time_to_goal_s"),
        (4, "frechet"),
    }
    assert {(i, k) for i, k in best if i >= 5} == {
        (9, "success_rate"),
        (5, "time_to_goal_s"),
        (9, "frechet"),
    }


def test_markdown() -> None:
    md = MetricsTable(paper_rows()).to_markdown()
    lines = md.splitlines()
    assert (
        lines[0]
        == "| Scenario | Method | Success Rate (%) ↑ | Time to Goal (s) ↓ | Fréchet Distance (m) ↓ |"
    )
    assert lines[2] == "| Scen. 1 | DWA (LiDAR) | 80 | 13.6 | 1.631 |"
    # the group is named on its first row only
    assert lines[6] == "|  | ViLAM | **100** | **12.2** | **0.431** |"
    assert "| Scen. 2 | DWA (LiDAR) | 20 | **14.2** | 1.219 |" in lines


def test_csv_has_the_numbers_and_the_best_keys() -> None:
    rows = list(csv.DictReader(io.StringIO(MetricsTable(paper_rows()).to_csv())))
    assert len(rows) == 10
    assert rows[4] == {
        "scenario": "Scen. 1",
        "method": "vilam",
        "success_rate": "100.0",
        "time_to_goal_s": "12.2",
        "frechet": "0.431",
        "best": "success_rate;time_to_goal_s;frechet",
    }
    assert rows[5]["best"] == "time_to_goal_s"
    for r, want in zip(rows, paper_rows(), strict=True):
        assert (
            float(r["frechet"]) == want["frechet"]
            and float(r["success_rate"]) == want["success_rate"]
        )


def test_latex() -> None:
    tex = MetricsTable(paper_rows()).to_latex(
        caption="Averaged over 10 trials, 100% synthetic", label="tab:sim"
    )
    assert r"\multirow{5}{*}{Scen. 1}" in tex
    assert r"ViLAM & \textbf{100} & \textbf{12.2} & \textbf{0.431} \\" in tex
    assert r"DWA (LiDAR) & 20 & \textbf{14.2} & 1.219 \\" in tex
    assert r"Success Rate (\%) $\uparrow$" in tex and r"100\% synthetic" in tex
    assert tex.count(r"\hline") == 4 and r"\label{tab:sim}" in tex
    assert r"ViLAM w/o history" in tex


def test_ties_missing_values_and_other_columns() -> None:
    cols = [
        MetricColumn("success_rate", "SR", True, "{:.0f}"),
        MetricColumn("jerk", "jerk", False, "{:.2f}"),
    ]
    rows = [
        {"method": "a", "success_rate": 80.2, "jerk": None},
        {"method": "b", "success_rate": 79.9, "jerk": float("nan")},
        {"method": "c", "success_rate": 10, "jerk": 1.234},
    ]
    t = MetricsTable(rows, cols, group_key=None)
    assert t.best() == {
        (0, "success_rate"),
        (1, "success_rate"),
        (2, "jerk"),
    }  # 80 and 80 as printed
    md = t.to_markdown()
    assert "| Method | SR | jerk |" in md and "| a | **80** | – |" in md
    assert list(csv.reader(io.StringIO(t.to_csv())))[2] == ["b", "79.9", "", "success_rate"]


def test_write_tables_atomically(tmp_path: Path) -> None:
    paths = write_tables(MetricsTable(paper_rows()), tmp_path / "out" / "table", caption="c")
    assert [p.name for p in paths] == ["table.md", "table.csv", "table.tex"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "table.csv",
        "table.md",
        "table.tex",
    ]
    assert "**0.732**" in paths[0].read_text()
    assert PAPER_COLUMNS[0].higher_is_better and not PAPER_COLUMNS[2].higher_is_better


@pytest.mark.parametrize("fmt", ["{:.1f} m"])
def test_formats_with_units(fmt: str) -> None:
    t = MetricsTable(
        [{"method": "a", "x": 1.0}, {"method": "b", "x": 2.0}],
        [MetricColumn("x", "x", False, fmt)],
        group_key=None,
    )
    assert "| a | **1.0 m** |" in t.to_markdown()


def _ci_rows() -> list[dict]:
    return [
        {"scenario": "S", "method": "vilam", "sr": 90.0, "lo": 59.6, "hi": 98.2, "m": ""},
        {"scenario": "S", "method": "dwa_lidar", "sr": 20.0, "lo": 5.7, "hi": 51.0, "m": "†"},
        {"scenario": "S", "method": "vanp", "sr": None, "lo": None, "hi": None, "m": "†"},
        {"scenario": "S", "method": "x", "sr": 50.0, "lo": None, "hi": None, "m": ""},
    ]


CI_COLUMN = MetricColumn("sr", "SR ↑", True, "{:.0f}", interval=("lo", "hi"), mark="m")


def test_intervals_and_marks_follow_the_value_and_only_the_value_is_bold() -> None:
    t = MetricsTable(_ci_rows(), [CI_COLUMN])
    md = t.to_markdown().splitlines()
    assert md[2] == "| S | ViLAM | **90** [60, 98] |"
    assert md[3] == "|  | DWA (LiDAR) | 20 [6, 51]† |"
    assert md[4] == "|  | VANP | – |"  # no value: no interval, no mark
    assert md[5] == "|  | x | 50 |"  # no interval without both bounds
    tex = t.to_latex()
    assert r"ViLAM & \textbf{90} [60, 98] \\" in tex
    assert r"DWA (LiDAR) & 20 [6, 51]$^{\dagger}$ \\" in tex
    rows = list(csv.DictReader(io.StringIO(t.to_csv())))
    assert list(rows[0]) == ["scenario", "method", "sr", "lo", "hi", "m", "best"]
    assert rows[1] == {
        "scenario": "S",
        "method": "dwa_lidar",
        "sr": "20.0",
        "lo": "5.7",
        "hi": "51.0",
        "m": "†",
        "best": "",
    }
    assert rows[0]["best"] == "sr"


def test_a_column_not_judged_is_never_bold() -> None:
    col = MetricColumn("n", "pairs", True, "{:.0f}", judged=False)
    t = MetricsTable([{"method": "a", "n": 3}, {"method": "b", "n": 5}], [col], group_key=None)
    assert t.best() == set()
    assert "**" not in t.to_markdown() and r"\textbf{5}" not in t.to_latex()


def test_the_terminal_table_shows_intervals_and_marks_too() -> None:
    from rich.console import Console

    from vilam_viz.figures.compare import rich_table

    console = Console(width=200, record=True, color_system=None)
    console.print(rich_table(MetricsTable(_ci_rows(), [CI_COLUMN]), "t"))
    text = console.export_text()
    assert "90 [60, 98]" in text and "20 [6, 51]†" in text
    assert "[bold]" not in text  # markup, not literal text
