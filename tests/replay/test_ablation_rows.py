"""The ablation rows of `vilam-viz compare` and `export` on a real replay with the sample models:
ViLAM vs its people-only-target student and vs its no-history student, and the history figures."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.cli import inproc
from tests.conftest import ROOT
from vilam_viz.figures.compare import ablation_rows, history_rows
from vilam_viz.metrics.attention import attention_cosine

SAMPLE = ROOT / "recordings/sample/scenario2_seed0.bag"
MODELS = ROOT / "recordings/models"


# the tests on `ablation_run` share one xdist worker, so `make test` builds it once, not once per worker
ABLATION_RUN = pytest.mark.xdist_group("ablation_run")


@pytest.fixture(scope="module")
def ablation_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """30 frames (3 s) of the sample bag, replayed with the committed sample models and all three
    variants (full, no_history, people_only) on one timeline (A_vlm is empty at first). The
    replay runs in-process (`tests.cli.inproc.run`: the run folder is the point; replay keeps its
    subprocess test in tests/cli/test_replay_cli.py), sparing an interpreter start-up."""
    out = tmp_path_factory.mktemp("ablation") / "run"
    with inproc.like_run_cli():
        res = inproc.run(
            "replay",
            str(SAMPLE),
            "--variants",
            "full,no_history,people_only",
            "--max-frames",
            "30",
            "--no-rrd",
            "--out",
            str(out),
        )
    assert res.rc == 0, res.err[-2000:]
    return out


def _student_summary(name: str) -> dict:
    return json.loads((MODELS / name / "summary.json").read_text())


@ABLATION_RUN
def test_ablation_rows_name_each_students_target_and_history_and_carry_the_run_means(
    ablation_run: Path,
) -> None:
    metrics = json.loads((ablation_run / "metrics.json").read_text())
    assert {"vilam", "vilam_no_history", "vilam_people_only"} <= set(metrics["methods"])
    rows = ablation_rows([ablation_run])
    assert [(r["ablation"], r["method"]) for r in rows] == [
        ("VLM target", "vilam"),
        ("VLM target", "vilam_people_only"),
        ("image history", "vilam"),
        ("image history", "vilam_no_history"),
    ]
    # the targets come from the students' own training records, not from their names
    targets = {
        n: _student_summary(f"sample_student{s}")["annotation_sources"][0][-1]
        for n, s in (("vilam", ""), ("vilam_people_only", "_people_only"))
    }
    assert targets["vilam"] != targets["vilam_people_only"]
    assert rows[0]["row"] == f"vilam (target {targets['vilam']})"
    assert rows[1]["row"] == f"vilam_people_only (target {targets['vilam_people_only']})"
    assert rows[2]["row"] == "vilam (image history)"
    assert rows[3]["row"] == "vilam_no_history (current frame only)"
    s = metrics["summary"]
    for r in rows:
        m = r["method"]
        assert r["frechet"] == s[f"{m}/frechet"]["mean"]
        assert r["dv"] == s[f"{m}/dv"]["mean"]
        assert r["cos_vlm"] == s[f"agreement/{m}_vs_vlm/cosine"]["mean"]
        for c in ("people", "static", "elsewhere"):
            assert f"probe/{m}/{c}" in s  # the replay logged the probe, so None cannot pass
            assert r[f"probe_{c}"] == s[f"probe/{m}/{c}"]["mean"]
    # the scene students' maps differ: the people-only student is a different model
    assert rows[0]["cos_vlm"] != rows[1]["cos_vlm"]


@ABLATION_RUN
def test_history_figures_are_the_students_held_out_one_and_this_replays_keyframes(
    ablation_run: Path,
) -> None:
    (row,) = history_rows([ablation_run])
    held_out = _student_summary("sample_student")["best"]["cos_history_vs_current"]
    assert row["heldout_history_vs_current"] == held_out
    cos = []
    for p in sorted((ablation_run / "keyframes").glob("*.npz")):
        with np.load(p) as z:
            cos.append(attention_cosine(z["map_vilam"], z["map_vilam_no_history"]))
    assert row["keyframes"] == len(cos) >= 2
    assert row["replay_map_cos"] == pytest.approx(float(np.mean(cos)), abs=1e-12)
    assert 0.0 < row["replay_map_cos"] < 1.0  # two trained students: close, not equal


@ABLATION_RUN
def test_compare_and_export_show_the_ablation_rows(ablation_run: Path, tmp_path: Path) -> None:
    """`compare` and `export` in-process (`tests.cli.inproc.run`): what they print and write is
    the point, not the process (tests/cli/test_replay_cli.py runs both as subprocesses)."""

    def here(*args: str) -> str:
        res = inproc.run(*args)
        assert res.rc == 0, res.err[-2000:]
        return res.out

    md = here("compare", str(ablation_run), "--format", "markdown")
    assert "| Run · ablation | Method |" in md
    assert "vilam_people_only (target " in md and "vilam_no_history (current frame only)" in md
    assert "held-out cos(history, current frame)" in md
    printed = here("export", str(ablation_run), "--out", str(tmp_path), "--frames", "0")
    for base in ("ablation_table", "history_table"):
        for ext in ("md", "csv", "tex"):
            assert str(tmp_path / f"{base}.{ext}") in printed
            assert (tmp_path / f"{base}.{ext}").stat().st_size > 0
    table = list(csv.DictReader(io.StringIO((tmp_path / "ablation_table.csv").read_text())))
    expect = ablation_rows([ablation_run])
    assert [r["row"] for r in table] == [r["row"] for r in expect]
    for got, want in zip(table, expect, strict=True):
        assert float(got["cos_vlm"]) == pytest.approx(want["cos_vlm"], rel=1e-12)
        assert float(got["frechet"]) == pytest.approx(want["frechet"], rel=1e-12)


@ABLATION_RUN
def test_a_run_without_the_ablated_methods_has_no_ablation_rows(ablation_run: Path) -> None:
    cfg = yaml.safe_load((ablation_run / "config.yaml").read_text())
    assert cfg["variants"]["people_only"] == {"vilam": "vilam_people_only"}
    metrics = json.loads((ablation_run / "metrics.json").read_text())
    # the same run seen as if only the default methods had run: no ablation, no history row
    from vilam_viz.figures.ablation import run_ablation_rows, run_history_rows

    plain = {**metrics, "methods": ["dwa_lidar", "vlm_online", "vanp", "vilam"]}
    assert run_ablation_rows(ablation_run, plain) == []
    assert run_history_rows(ablation_run, plain) == []
