"""`compare` says what differs: two real replays that differ in the student and a planner weight
get those columns in the runs table, and labels short enough for an 80-column terminal."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.replay.fixtures import short_recording, tiny_config
from vilam_viz.figures.compare import compare_tables, run_rows, runs_table, short_labels
from vilam_viz.replay.run import replay_recording

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """run_sample_full and run_sample_nohist: the same recording and teacher, the second with
    the no-history student and another social-cost weight (3 frames each, no .rrd)."""
    base = tmp_path_factory.mktemp("compare")
    rec = short_recording(base)
    common = {"max_frames": 3, "rerun": {"enabled": False}}
    a, b = base / "run_sample_full", base / "run_sample_nohist"
    replay_recording(rec, tiny_config(base, **common), a)
    cfg_b = tiny_config(base, **common)
    cfg_b.models.students["vilam"].use_history = False
    cfg_b.methods.planners["social"].weights.soc += 0.25
    replay_recording(rec, cfg_b, b)
    return a, b


def test_the_runs_table_has_a_column_for_each_setting_that_differs(
    two_runs: tuple[Path, Path],
) -> None:
    a, b = two_runs
    table = runs_table([a, b])
    keys = [k for k, _ in table.columns]
    assert keys[:2] == ["label", "run"]
    assert "student vilam" in keys and "planner" in keys
    # what both share is not a column
    assert not {"teacher", "VLM target", "recording", "human", "methods"} & set(keys)
    full, nohist = table.rows
    assert (full["label"], nohist["label"]) == ("full", "nohist")
    assert full["run"] == "run_sample_full (3 frames)"
    assert "current frame only" in nohist["student vilam"]  # its note: no image history
    assert full["student vilam"] != nohist["student vilam"]
    soc = yaml.safe_load((a / "config.yaml").read_text())["methods"]["planners"]["social"]
    soc = soc["weights"]["soc"]
    assert full["planner"] == f"social weights.soc={soc}"  # the preset its 3 methods share
    assert nohist["planner"] == f"social weights.soc={soc + 0.25}"
    # one run alone: nothing to tell apart, only its label and folder
    assert [k for k, _ in runs_table([a]).columns] == ["label", "run"]


def test_every_table_names_the_runs_by_their_short_label(two_runs: tuple[Path, Path]) -> None:
    a, b = two_runs
    assert {r["run"] for r in run_rows([a, b])} == {"full", "nohist"}
    tables = compare_tables([a, b])
    assert list(tables) == ["runs", "means", "agreement", "ablation", "history"]
    md = tables["runs"].to_markdown()
    assert md.startswith("| Label | Run | ") and "| nohist | run_sample_nohist (3 frames) |" in md
    csv_text = tables["runs"].to_csv()
    assert csv_text.splitlines()[0].startswith("label,run,") and len(csv_text.splitlines()) == 3
    tex = tables["runs"].to_latex()
    assert r"run\_sample\_nohist" in tex and r"\begin{tabular}" in tex


def test_short_labels() -> None:
    p = Path("/r")
    assert short_labels([p / "s2", p / "s3"]) == ["s2", "s3"]
    assert short_labels([p / "run_sample_full", p / "run_sample_nohist"]) == ["full", "nohist"]
    assert short_labels([p / "exp-2026-12-01-a.v1", p / "exp-2026-12-01-b.v1"]) == ["a", "b"]
    long = [p / "a_very_long_distinct_name_one", p / "another_very_long_name_two"]
    assert short_labels(long) == ["#1", "#2"]
    assert short_labels([Path("/x/run"), Path("/y/run")]) == ["x/run", "y/run"]
    assert short_labels([p / "only_one_run_with_a_long_name"]) == ["#1"]


def test_compare_fits_80_columns_and_says_what_differs(two_runs: tuple[Path, Path]) -> None:
    a, b = two_runs
    res = subprocess.run(
        [sys.executable, "-m", "vilam_viz", "compare", str(a), str(b)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "COLUMNS": "80", "PYTHONPATH": str(ROOT)},
    )
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert max(len(x) for x in lines) <= 80
    assert "student vilam" in res.stdout and "planner" in res.stdout
    assert "run_sam…" not in res.stdout
    body = [x for x in lines if x.startswith("│")]
    starts = {x.split("│")[1].strip() for x in body}
    assert {"full", "nohist"} <= starts  # each run's rows start with its whole label
