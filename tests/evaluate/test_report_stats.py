"""The evaluation's tables carry their statistics: Wilson and bootstrap intervals, ViLAM paired
with every method by trial seed (exact McNemar, Holm), the marks and the paired counts; the
report rebuilt from the same records is the same byte for byte, in any order of the episodes."""

from __future__ import annotations

import csv
import io
import json
import random
from pathlib import Path

import pytest
from scipy import stats

from vilam_viz.evaluate import EpisodeSpec, EvaluateConfig
from vilam_viz.evaluate.episode import record_file, write_json
from vilam_viz.evaluate.report import (
    MARK_OTHER_BETTER,
    MARK_REFERENCE_BETTER,
    comparisons,
    table_rows,
    write_report,
)
from vilam_viz.metrics.stats import holm, mcnemar_exact

METHODS = ["dwa_lidar", "vanp", "vilam_no_history", "vilam"]
# success per (scenario, method) over 12 trial seeds: scenario 1 separates ViLAM from DWA and
# VANP, scenario 3 not; the ablation beats ViLAM in scenario 3
RATES = {
    (1, "dwa_lidar"): 2,
    (1, "vanp"): 3,
    (1, "vilam_no_history"): 9,
    (1, "vilam"): 12,
    (3, "dwa_lidar"): 9,
    (3, "vanp"): 10,
    (3, "vilam_no_history"): 12,
    (3, "vilam"): 1,
}
TRIALS, FIRST_SEED = 12, 40


def _record(spec: EpisodeSpec, success: bool, rng: random.Random) -> dict:
    duration = round(15 + 10 * rng.random(), 2)
    return {
        "id": spec.id,
        **spec.to_dict(),
        "status": "ok",
        "sim_outcome": "goal" if success else "collision:person",
        "metrics": {
            "outcome": "success" if success else "collision",
            "success": success,
            "time_to_goal_s": duration if success else None,
            "duration_s": duration,
            "frechet_to_expert": round(2 * rng.random(), 3),
            "collisions": {} if success else {"person": 1},
            "path_length": 10.0,
            "time_limit_s": 60.0,
        },
    }


def _grid(out: Path) -> tuple[EvaluateConfig, list[EpisodeSpec], list[dict]]:
    cfg = EvaluateConfig.model_validate(
        {
            "scenarios": [1, 3],
            "trials": TRIALS,
            "first_seed": FIRST_SEED,
            "methods": {"run": METHODS},
            "rerun": {"enabled": False},
            "figures": {"formats": ["png"], "all_trials": False},
        }
    )
    rng = random.Random(11)
    specs, recs = [], []
    for (sc, m), wins in RATES.items():
        winners = set(rng.sample(range(TRIALS), wins))  # which seeds succeed: not the first ones
        for t in range(TRIALS):
            spec = EpisodeSpec(sc, t, m, FIRST_SEED + t)
            rec = _record(spec, t in winners, rng)
            write_json(record_file(out, spec), rec)
            specs.append(spec)
            recs.append(rec)
    return cfg, specs, recs


@pytest.fixture
def grid(tmp_path: Path) -> tuple[Path, EvaluateConfig, list[EpisodeSpec], list[dict]]:
    out = tmp_path / "run"
    cfg, specs, recs = _grid(out)
    return out, cfg, specs, recs


def _by_seed(recs: list[dict], sc: int, m: str) -> dict[int, bool]:
    return {
        r["seed"]: r["metrics"]["success"] for r in recs if (r["scenario"], r["method"]) == (sc, m)
    }


def test_success_interval_is_wilsons_and_times_have_bootstrap_intervals(grid) -> None:
    out, cfg, specs, _ = grid
    write_report(cfg, out, specs)
    with open(out / "table.csv", newline="", encoding="utf-8") as fh:
        table = {(r["scenario"], r["method"]): r for r in csv.DictReader(fh)}
    for (sc, m), wins in RATES.items():
        row = table[(f"Scen. {sc}", m)]
        ci = stats.binomtest(wins, TRIALS).proportion_ci(method="wilson")
        assert float(row["success_rate_low"]) == pytest.approx(100 * ci.low, rel=1e-12)
        assert float(row["success_rate_high"]) == pytest.approx(100 * ci.high, rel=1e-12)
        for key in ("time_to_goal_s", "frechet"):
            assert float(row[f"{key}_low"]) < float(row[key]) < float(row[f"{key}_high"])
    md = (out / "table.md").read_text(encoding="utf-8")
    assert "| Scen. 1 | DWA (LiDAR only) | 17 [5, 45]" in md  # 2/12 with its Wilson interval
    assert "[low, high]: 95% intervals" in md and "seed 24" in md


def test_paired_by_seed_mcnemar_holm_and_the_marks(grid) -> None:
    out, cfg, specs, recs = grid
    write_report(cfg, out, specs)
    found = comparisons(recs, cfg.scenarios, METHODS)
    assert [(c.group, c.method, c.family) for c in found] == [
        (f"Scen. {sc}", m, "ablations" if m == "vilam_no_history" else "baselines")
        for sc in (1, 3)
        for m in METHODS[:3]
    ]
    for c in found:
        sc = int(c.group.split()[-1])
        vilam, other = _by_seed(recs, sc, "vilam"), _by_seed(recs, sc, c.method)
        assert c.counts.only_a == sum(vilam[s] and not other[s] for s in vilam)
        assert c.counts.only_b == sum(other[s] and not vilam[s] for s in vilam)
        assert c.counts.p_value == mcnemar_exact(c.counts.only_a, c.counts.only_b)
    base = [c for c in found if c.family == "baselines"]
    assert [c.p_holm for c in base] == holm([c.counts.p_value for c in base])
    rows = {(r["scenario"], r["method"]): r for r in table_rows(recs, cfg.scenarios, METHODS)}
    assert rows[("Scen. 1", "dwa_lidar")]["success_mark"] == MARK_REFERENCE_BETTER
    assert rows[("Scen. 3", "vanp")]["success_mark"] == MARK_OTHER_BETTER
    assert rows[("Scen. 1", "vilam")]["success_mark"] == ""
    md = (out / "table.md").read_text(encoding="utf-8")
    assert f"{MARK_REFERENCE_BETTER}: ViLAM succeeded significantly more often" in md
    # details.md: the paired counts per scenario and method, raw and Holm-adjusted p
    details = (out / "details.md").read_text(encoding="utf-8")
    c = found[0]
    line = next(
        x for x in details.splitlines() if x.startswith("| Scen. 1 | DWA (LiDAR only) | 12 |")
    )
    cells = [x.strip() for x in line.strip("|").split("|")]
    assert cells[2:7] == [
        str(v) for v in (12, c.counts.both, c.counts.only_a, c.counts.only_b, c.counts.neither)
    ]
    assert (
        cells[7] == f"{c.counts.p_value:.3g}"
        and cells[8] == f"{c.p_holm:.3g}{MARK_REFERENCE_BETTER}"
    )
    paired = list(
        csv.DictReader(io.StringIO((out / "details_paired.csv").read_text(encoding="utf-8")))
    )
    assert float(paired[0]["p_holm"]) == c.p_holm
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["comparisons"][0]["only_a"] == c.counts.only_a


def test_report_is_the_same_byte_for_byte_in_any_order(grid) -> None:
    out, cfg, specs, recs = grid
    names = [
        "table.md",
        "table.csv",
        "table.tex",
        "details.md",
        "details.csv",
        "details_paired.csv",
    ]
    write_report(cfg, out, specs)
    first = {n: (out / n).read_bytes() for n in names}
    shuffled = specs[:]
    random.Random(3).shuffle(shuffled)
    write_report(cfg, out, shuffled)
    assert {n: (out / n).read_bytes() for n in names} == first
    # and the records in another order give the same rows
    assert table_rows(list(reversed(recs)), cfg.scenarios, METHODS) == table_rows(
        recs, cfg.scenarios, METHODS
    )


def test_pairing_ignores_a_trial_one_method_did_not_finish(grid) -> None:
    *_, recs = grid
    crashed = next(r for r in recs if (r["scenario"], r["method"], r["trial"]) == (1, "vanp", 0))
    crashed["status"] = "crashed"
    (c,) = [x for x in comparisons(recs, [1], METHODS) if x.method == "vanp"]
    assert c.counts.n_pairs == TRIALS - 1 and c.counts.unpaired == 1
