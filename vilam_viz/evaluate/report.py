"""The evaluation's outputs (table, details, summary, figures), rebuilt from the per-episode records
each time."""

# The evaluation's outputs, rebuilt from the per-episode records each time: `episodes.jsonl`,
# `table.{md,csv,tex}` (the paper's layout: scenario rows × method, best bold), `details.{md,csv,
# tex}` (collisions by kind, path length, proxemics, jerk), `summary.json`, a trajectory figure per
# scenario (all methods and the expert "human" path) and one `.rbl` layout per trial.
#
# Every number comes from `metrics.aggregate_episodes` over the records, so the table recomputes
# from `episodes.jsonl` alone (the tests do exactly that). How sure each number is comes from
# `metrics.stats`: a 95 % Wilson interval for every success rate, a seeded 95 % bootstrap interval
# for time to goal and Fréchet, and ViLAM against every other method of a scenario paired by trial
# seed (exact McNemar, Holm-adjusted within a family: the baselines, the ablations, the rest), the
# success cell marked where that is significant at 0.05; `details.md` lists the paired counts.

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vilam_viz.config import atomic_write_bytes, atomic_write_text
from vilam_viz.evaluate.config import EvaluateConfig
from vilam_viz.evaluate.episode import (
    STATUS_OK,
    EpisodeSpec,
    expert_file,
    load_record,
    record_file,
)
from vilam_viz.figures.style import TABLE_ROW_LABELS
from vilam_viz.figures.tables import MetricColumn, MetricsTable
from vilam_viz.groundtruth import ObstacleGT
from vilam_viz.metrics import EpisodeMetrics, aggregate_episodes
from vilam_viz.metrics.episode import time_to_goal_samples
from vilam_viz.metrics.stats import (
    ALPHA,
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    CONFIDENCE,
    Comparison,
    Interval,
    bootstrap_mean_interval,
    compare_to_reference,
    wilson_interval,
)

__all__ = [
    "COMPARISON_COLUMNS",
    "COMPARISON_FAMILIES",
    "DETAIL_COLUMNS",
    "MARK_OTHER_BETTER",
    "MARK_REFERENCE_BETTER",
    "REFERENCE",
    "TABLE_COLUMNS",
    "comparison_rows",
    "comparisons",
    "family_of",
    "read_jsonl",
    "table_rows",
    "write_report",
]

log = logging.getLogger(__name__)


# The method every other one is tested against, and the families Holm corrects within (each over
# scenarios × its methods): the baselines are the pre-registered comparisons (docs/evaluation.md,
# "How many trials": 4 scenarios × 2 baselines = 8), the ablations ViLAM's own rows; any other
# method (the online-VLM oracle) is a family of its own.
REFERENCE = "vilam"
COMPARISON_FAMILIES: dict[str, tuple[str, ...]] = {
    "baselines": ("dwa_lidar", "vanp"),
    "ablations": ("vilam_no_history", "vilam_people_only", "vilam_paper_soc"),
}
MARK_REFERENCE_BETTER = "†"  # ViLAM succeeds significantly more often than this row
MARK_OTHER_BETTER = "‡"  # this row succeeds significantly more often than ViLAM


def _bounds(key: str) -> tuple[str, str]:
    return f"{key}_low", f"{key}_high"


# The paper's three columns, each with its 95 % interval, success marked against ViLAM.
TABLE_COLUMNS: tuple[MetricColumn, ...] = (
    MetricColumn(
        "success_rate",
        "Success Rate (%) ↑",
        True,
        "{:.0f}",
        interval=_bounds("success_rate"),
        mark="success_mark",
    ),
    MetricColumn(
        "time_to_goal_s", "Time to Goal (s) ↓", False, "{:.1f}", interval=_bounds("time_to_goal_s")
    ),
    MetricColumn("frechet", "Fréchet Distance (m) ↓", False, "{:.3f}", interval=_bounds("frechet")),
)

DETAIL_COLUMNS: tuple[MetricColumn, ...] = (
    MetricColumn("collisions_person", "Coll. person ↓", False, "{:.0f}"),
    MetricColumn("collisions_obstacle", "Coll. obstacle ↓", False, "{:.0f}"),
    MetricColumn("collisions_curb", "Coll. curb ↓", False, "{:.0f}"),
    MetricColumn("frozen", "Frozen ↓", False, "{:.0f}"),
    MetricColumn("timeout", "Timeout ↓", False, "{:.0f}"),
    MetricColumn(
        "time_to_goal_successful_s",
        "TTG succ. (s) ↓",
        False,
        "{:.1f}",
        interval=_bounds("time_to_goal_successful_s"),
    ),
    MetricColumn("path_length", "Path (m)", False, "{:.1f}"),
    MetricColumn("min_person_distance", "Min dist. person (m) ↑", True, "{:.2f}"),
    MetricColumn("time_in_personal_s", "t < 1.2 m (s) ↓", False, "{:.1f}"),
    MetricColumn("time_in_intimate_s", "t < 0.45 m (s) ↓", False, "{:.1f}"),
    MetricColumn("jerk_linear", "Jerk v (m/s³) ↓", False, "{:.2f}"),
)

# The paired comparisons in details.md: counts and p-values, none of them bold.
COMPARISON_COLUMNS: tuple[MetricColumn, ...] = (
    MetricColumn("n_pairs", "Pairs", True, "{:.0f}", judged=False),
    MetricColumn("both", "Both succeed", True, "{:.0f}", judged=False),
    MetricColumn("only_reference", "Only ViLAM", True, "{:.0f}", judged=False),
    MetricColumn("only_method", "Only this method", True, "{:.0f}", judged=False),
    MetricColumn("neither", "Neither", True, "{:.0f}", judged=False),
    MetricColumn("p_value", "p (exact McNemar)", False, "{:.3g}", judged=False),
    MetricColumn("p_holm", "p (Holm)", False, "{:.3g}", mark="mark", judged=False),
)

_JSONL_DROP = ("path", "traceback", "notes")


def family_of(method: str) -> str:
    """The Holm family a method's comparison with ViLAM belongs to (`COMPARISON_FAMILIES`, else
    'other')."""
    return next((f for f, ms in COMPARISON_FAMILIES.items() if method in ms), "other")


def scenario_label(sc: int) -> str:
    """The row label of scenario `sc` in the tables ('Scen. N')."""
    return f"Scen. {sc}"


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The records of an `episodes.jsonl`."""
    with open(path, encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]


def table_rows(
    records: Sequence[dict[str, Any]],
    scenarios: Sequence[int],
    methods: Sequence[str],
    *,
    failed_time: str = "duration",
) -> list[dict[str, Any]]:
    """One row per (scenario, method): the aggregate of its finished trials (all of them, as the
    paper averages), with `trials` finished and `runs_failed` crashed or killed episodes."""
    rows = []
    for sc in scenarios:
        for m in methods:
            mine = [r for r in records if r["scenario"] == sc and r["method"] == m]
            # by trial seed, so the averages do not depend on the records' order either
            ok = sorted((r for r in mine if r.get("status") == STATUS_OK), key=lambda r: r["seed"])
            row: dict[str, Any] = {
                "scenario": scenario_label(sc),
                "method": m,
                "trials": len(ok),
                "runs_failed": len(mine) - len(ok),
            }
            if ok:
                eps = [EpisodeMetrics.from_dict(r["metrics"]) for r in ok]
                agg = aggregate_episodes(eps, failed_time=failed_time)  # type: ignore[arg-type]
                for kind, n in agg.pop("collisions").items():
                    row[f"collisions_{kind}"] = n
                row.update(agg.pop("outcomes"))
                row.update(agg)
                row.update(_intervals(eps, failed_time))
            rows.append(row)
    marks = {
        (c.group, c.method): MARK_REFERENCE_BETTER if c.winner == c.reference else MARK_OTHER_BETTER
        for c in comparisons(records, scenarios, methods)
        if c.significant
    }
    for row in rows:
        row["success_mark"] = marks.get((row["scenario"], row["method"]), "")
    return rows


def _interval_fields(key: str, ci: Interval | None, scale: float = 1.0) -> dict[str, Any]:
    low, high = _bounds(key)
    if ci is None:
        return {low: None, high: None}
    return {low: scale * ci.low, high: scale * ci.high}


def _finite(values: Sequence[float | None]) -> list[float]:
    return [float(v) for v in values if v is not None and np.isfinite(v)]


def _intervals(eps: Sequence[EpisodeMetrics], failed_time: str) -> dict[str, Any]:
    """The 95 % intervals of a row: Wilson for success (in percent), seeded bootstrap of the mean
    for time to goal (the same sample the mean averages), its successful-trials-only mean and
    Fréchet; None where a figure has fewer than two values."""
    wins = sum(e.success for e in eps)
    ttg = time_to_goal_samples(eps, failed_time=failed_time)  # type: ignore[arg-type]
    return {
        "n_success": wins,
        **_interval_fields("success_rate", wilson_interval(wins, len(eps)), 100.0),
        **_interval_fields("time_to_goal_s", bootstrap_mean_interval(_finite(ttg))),
        **_interval_fields(
            "time_to_goal_successful_s",
            bootstrap_mean_interval(_finite([e.time_to_goal_s for e in eps if e.success])),
        ),
        **_interval_fields(
            "frechet", bootstrap_mean_interval(_finite([e.frechet_to_expert for e in eps]))
        ),
    }


def comparisons(
    records: Sequence[dict[str, Any]], scenarios: Sequence[int], methods: Sequence[str]
) -> list[Comparison]:
    """ViLAM against every other method of `methods` in every scenario, over the trials both
    finished, paired by (scenario, trial seed) (never by the records' order): exact McNemar on
    the discordant pairs, Holm-adjusted within each `family_of` family."""
    outcomes: dict[str, dict[str, dict[int, bool]]] = {}
    for sc in scenarios:
        by_method: dict[str, dict[int, bool]] = {}
        for m in methods:
            trials: dict[int, bool] = {}
            for r in records:
                if r["scenario"] == sc and r["method"] == m and r.get("status") == STATUS_OK:
                    if r["seed"] in trials:
                        raise ValueError(f"two records of scenario {sc}, {m}, seed {r['seed']}")
                    trials[int(r["seed"])] = bool(r["metrics"]["success"])
            by_method[m] = trials
        outcomes[scenario_label(sc)] = by_method
    return compare_to_reference(outcomes, REFERENCE, family_of)


def comparison_rows(found: Sequence[Comparison]) -> list[dict[str, Any]]:
    """The rows of details.md's paired table (keys of `COMPARISON_COLUMNS`), one per comparison."""
    return [
        {
            "scenario": c.group,
            "method": c.method,
            "family": c.family,
            "n_pairs": c.counts.n_pairs,
            "both": c.counts.both,
            "only_reference": c.counts.only_a,
            "only_method": c.counts.only_b,
            "neither": c.counts.neither,
            "unpaired": c.counts.unpaired,
            "p_value": c.counts.p_value,
            "p_holm": c.p_holm,
            "mark": (
                ""
                if c.winner is None
                else MARK_REFERENCE_BETTER
                if c.winner == c.reference
                else MARK_OTHER_BETTER
            ),
        }
        for c in found
    ]


def _write_table(
    rows: list[dict[str, Any]],
    columns: Sequence[MetricColumn],
    base: Path,
    caption: str,
    notes: Sequence[str],
    *,
    paired: list[dict[str, Any]] | None = None,
) -> list[Path]:
    """`base`.md/.csv/.tex; with `paired`, the paired comparisons follow in the .md (their own
    `<base>_paired.csv` and `.tex` beside it)."""
    table = MetricsTable(rows, columns, labels=TABLE_ROW_LABELS)
    md = table.to_markdown()
    if paired is not None:
        md += (
            f"\n**{REFERENCE_LABEL} against each method, paired by trial seed**\n\n"
            + _paired_table(paired).to_markdown()
        )
    md += "\n" + "\n".join(f"- {n}" for n in notes) + "\n" if notes else ""
    files = [("md", md), ("csv", table.to_csv()), ("tex", table.to_latex(caption))]
    if paired is not None:
        t = _paired_table(paired)
        files += [("paired.csv", t.to_csv()), ("paired.tex", t.to_latex(_PAIRED_CAPTION))]
    out = []
    for ext, text in files:
        p = base.with_name(f"{base.name}{'_' if ext.startswith('paired') else '.'}{ext}")
        atomic_write_text(p, text)
        out.append(p)
    return out


REFERENCE_LABEL = TABLE_ROW_LABELS[REFERENCE]
_PAIRED_CAPTION = (
    "ViLAM against each method, paired by trial seed: trials both finished, both / only ViLAM / "
    "only the other / neither succeeded, the exact McNemar p-value and the Holm-adjusted one."
)


def _paired_table(paired: list[dict[str, Any]]) -> MetricsTable:
    return MetricsTable(paired, COMPARISON_COLUMNS, labels=TABLE_ROW_LABELS)


def _legend(cfg: EvaluateConfig, paired: list[dict[str, Any]]) -> str:
    fams = ", ".join(
        f"{f} ({', '.join(m for m in ms if m in cfg.methods.run)})"
        for f, ms in COMPARISON_FAMILIES.items()
        if any(m in cfg.methods.run for m in ms)
    )
    compared = (
        f"{MARK_REFERENCE_BETTER}: {REFERENCE_LABEL} succeeded significantly more often than "
        f"this row, {MARK_OTHER_BETTER}: this row significantly more often than "
        f"{REFERENCE_LABEL}, in that scenario: the two paired by trial seed, an exact McNemar "
        f"test on the discordant pairs, Holm-adjusted p < {ALPHA:g} within each family "
        f"({fams or 'none'}; any other method a family of its own), over scenarios × its methods; "
        "details.md lists the paired counts and p-values."
        if paired
        else f"No paired comparison: {REFERENCE} did not run or shares no finished trial."
    )
    return (
        f"[low, high]: {CONFIDENCE:.0%} intervals: Wilson for the success rate, a bootstrap of "
        f"the mean (BCa, {BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}, so the table "
        "reproduces) for time to goal and Fréchet; none with fewer than two trials. " + compared
    )


def _notes(cfg: EvaluateConfig, rows: list[dict[str, Any]]) -> list[str]:
    notes = [
        f"{cfg.run_label()} grid: scenarios {cfg.scenarios} × {cfg.trials} trials × "
        f"{len(cfg.methods.run)} methods; simulated (synthetic world). Averages over all "
        "finished trials, failed ones included (the paper's caption); a failed trial's time "
        f"to goal is {_failed_time_text(cfg.metrics.failed_time)}. Fréchet: to the expert "
        "driver's path of the same trial (the stand-in for the human teleoperator).",
        f"vlm_online: the VLM target from the ground-truth ORACLE (not a VLM), queried every "
        f"{cfg.vlm_online.query_period_s:g} s with {cfg.vlm_online.latency_s:g} s latency.",
    ]
    if cfg.world is not None:
        notes.append(
            f"world: {cfg.world} (presets {', '.join(cfg.scenario_preset(sc).name for sc in cfg.scenarios)}, "
            f"digest {cfg.world_digest()}), not the v1-v4 tables' scenario<N>.yaml"
        )
    for r in rows:
        if r["trials"] < cfg.trials:
            notes.append(
                f"{r['scenario']} {r['method']}: {r['trials']} of {cfg.trials} trials finished "
                f"({r['runs_failed']} crashed or killed, the rest not run yet)"
            )
    return notes


def _failed_time_text(mode: str) -> str:
    return {
        "duration": "its duration until it ended",
        "time_limit": "the time limit",
        "exclude": "left out (successful trials only)",
    }[mode]


def _figures(
    cfg: EvaluateConfig, out: Path, recs: dict[str, dict[str, Any]], specs: list[EpisodeSpec]
) -> list[Path]:
    from vilam_viz.figures.plots import trajectory_figure

    written: list[Path] = []
    trials = sorted({s.trial for s in specs})
    for sc in cfg.scenarios:
        shown = cfg.figures.trial if cfg.figures.trial is not None else trials[0]
        for t in trials if cfg.figures.all_trials else [shown]:
            expert = load_record(expert_file(out, sc, t))
            if expert is None:
                continue
            paths = {}
            for s in specs:
                if s.scenario == sc and s.trial == t:
                    r = recs.get(s.id)
                    if r is not None and r.get("status") == STATUS_OK and r.get("path"):
                        paths[s.method] = np.asarray(r["path"])
            obstacles = _inside(
                [
                    ObstacleGT(**{**o, "polygon": [tuple(v) for v in o["polygon"]]})
                    for o in expert["obstacles"]
                ],
                expert.get("bounds"),
            )
            people = {k: np.asarray(v) for k, v in expert.get("people", {}).items() if len(v) > 1}
            outcome = ", ".join(
                f"{m}: {recs[f's{sc}_t{t:02d}_{m}']['metrics']['outcome']}"
                for m in paths
                if f"s{sc}_t{t:02d}_{m}" in recs
            )
            kw: dict[str, Any] = {
                "human": np.asarray(expert["path"]),
                "obstacles": obstacles,
                "people": people,
                "goal": expert["goal"],
                "title": f"Scenario {sc}, trial {t} (simulated; people as in the expert's "
                "run)\n" + outcome,
                "human_label": "human (sim expert driver)",
            }
            shown_png = None
            if t == shown:
                shown_figs = trajectory_figure(
                    paths, out / "figures" / f"scenario{sc}", formats=cfg.figures.formats, **kw
                )
                written += shown_figs
                shown_png = next((p for p in shown_figs if p.suffix == ".png"), None)
            if cfg.figures.all_trials:
                base = out / "figures" / "trials" / f"scenario{sc}_trial{t:02d}"
                if shown_png is not None:
                    # the shown trial's figure is the scenario's, drawn just above from the same
                    # data: its bytes, not a second drawing of the same figure
                    trial_png = base.with_name(f"{base.name}.png")
                    atomic_write_bytes(trial_png, shown_png.read_bytes())
                    written.append(trial_png)
                else:
                    written += trajectory_figure(paths, base, formats=["png"], **kw)
    return written


def _inside(obstacles: list[ObstacleGT], bounds: Sequence[float] | None) -> list[ObstacleGT]:
    """Obstacles touching the scenario's bounds (x0, x1, y0, y1): the far scenery would zoom the
    figure out to the buildings."""
    if bounds is None:
        return obstacles
    x0, x1, y0, y1 = bounds
    keep = []
    for o in obstacles:
        p = np.asarray(o.polygon)
        if (
            p[:, 0].max() >= x0
            and p[:, 0].min() <= x1
            and p[:, 1].max() >= y0
            and p[:, 1].min() <= y1
        ):
            keep.append(o)
    return keep


def write_report(cfg: EvaluateConfig, out: Path, specs: list[EpisodeSpec]) -> dict[str, str]:
    """Rebuild every output from the per-episode records of `specs`; returns name -> path."""
    out = Path(out)
    recs: dict[str, dict[str, Any]] = {}
    for s in specs:
        r = load_record(record_file(out, s))
        if r is not None:
            recs[s.id] = r
    lines = [
        json.dumps({k: v for k, v in r.items() if k not in _JSONL_DROP}, separators=(",", ":"))
        for r in recs.values()
    ]
    atomic_write_text(out / "episodes.jsonl", "\n".join(lines) + ("\n" if lines else ""))
    rows = table_rows(
        list(recs.values()), cfg.scenarios, cfg.methods.run, failed_time=cfg.metrics.failed_time
    )
    found = comparisons(list(recs.values()), cfg.scenarios, cfg.methods.run)
    paired = comparison_rows(found)
    notes = _notes(cfg, rows)
    notes.insert(2, _legend(cfg, paired))
    caption = (
        f"Closed-loop results on the simulated scenarios ({cfg.trials} trials each; averages over "
        "successful and unsuccessful trials; human path = the simulator's expert driver; VLM "
        "online = ground-truth oracle standing in for an online VLM)."
    )
    paths: dict[str, str] = {"episodes": str(out / "episodes.jsonl")}
    for p in _write_table(rows, TABLE_COLUMNS, out / "table", caption, notes):
        paths[f"table.{p.suffix[1:]}"] = str(p)
    head = notes[: 4 if cfg.world is not None else 3]  # the grid, vlm_online, the legend, the world
    for p in _write_table(rows, DETAIL_COLUMNS, out / "details", caption, head, paired=paired):
        paths[p.name] = str(p)
    summary = {
        "name": cfg.name,
        "world": cfg.world,
        "grid": cfg.run_label(),
        "scenarios": cfg.scenarios,
        "trials": cfg.trials,
        "methods": cfg.methods.run,
        "episodes_planned": len(specs),
        "episodes_ok": sum(r.get("status") == STATUS_OK for r in recs.values()),
        "episodes_crashed": sorted(i for i, r in recs.items() if r.get("status") == "crashed"),
        "episodes_killed": sorted(i for i, r in recs.items() if r.get("status") == "killed"),
        "rows": rows,
        "comparisons": [c.to_dict() for c in found],
        "notes": notes,
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, default=str) + "\n")
    paths["summary"] = str(out / "summary.json")
    try:
        figs = _figures(cfg, out, recs, specs)
    except Exception as err:  # a figure must not cost the table
        log.error("trajectory figures failed: %s", err)
        figs = []
    if figs:
        paths["figures"] = str(out / "figures")
    if cfg.rerun.enabled:
        from vilam_viz.viz import trial_blueprint

        for sc in cfg.scenarios:
            for t in sorted({s.trial for s in specs}):
                expert = load_record(expert_file(out, sc, t))
                if expert is not None:
                    trial_blueprint(
                        cfg.methods.run,
                        expert["start"],
                        expert["goal"],
                        out / "rrd" / f"s{sc}_t{t:02d}.rbl",
                    )
        paths["rrd"] = str(out / "rrd")
    return paths
