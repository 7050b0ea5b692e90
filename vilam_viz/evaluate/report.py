"""The evaluation's outputs (table, details, summary, figures), rebuilt from the per-episode records
each time."""

# The evaluation's outputs, rebuilt from the per-episode records each time: `episodes.jsonl`,
# `table.{md,csv,tex}` (the paper's layout: scenario rows × method, best bold), `details.{md,csv,
# tex}` (collisions by kind, path length, proxemics, jerk), `summary.json`, a trajectory figure per
# scenario (all methods and the expert "human" path) and one `.rbl` layout per trial.
#
# Every number comes from `metrics.aggregate_episodes` over the records, so the table recomputes
# from `episodes.jsonl` alone (the tests do exactly that).

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vilam_viz.config import atomic_write_text
from vilam_viz.evaluate.config import EvaluateConfig
from vilam_viz.evaluate.episode import (
    STATUS_OK,
    EpisodeSpec,
    expert_file,
    load_record,
    record_file,
)
from vilam_viz.figures.tables import PAPER_COLUMNS, MetricColumn, MetricsTable
from vilam_viz.groundtruth import ObstacleGT
from vilam_viz.metrics import EpisodeMetrics, aggregate_episodes

__all__ = [
    "DETAIL_COLUMNS",
    "METHOD_LABELS",
    "read_jsonl",
    "table_rows",
    "write_report",
]

log = logging.getLogger(__name__)

# Labels in the tables say what each method is here (the oracle is not a VLM).
METHOD_LABELS = {
    "dwa_lidar": "DWA (LiDAR only)",
    "vlm_online": "VLM online (GT oracle, CoNVOI stand-in)",
    "vanp": "VANP (teacher map)",
    "vilam_no_history": "ViLAM w/o image history",
    "vilam": "ViLAM",
    "vilam_people_only": "ViLAM, people-only target (ablation)",
    "vilam_paper_soc": "ViLAM, paper's soc = max (ablation)",
}

DETAIL_COLUMNS: tuple[MetricColumn, ...] = (
    MetricColumn("collisions_person", "Coll. person ↓", False, "{:.0f}"),
    MetricColumn("collisions_obstacle", "Coll. obstacle ↓", False, "{:.0f}"),
    MetricColumn("collisions_curb", "Coll. curb ↓", False, "{:.0f}"),
    MetricColumn("frozen", "Frozen ↓", False, "{:.0f}"),
    MetricColumn("timeout", "Timeout ↓", False, "{:.0f}"),
    MetricColumn("time_to_goal_successful_s", "TTG succ. (s) ↓", False, "{:.1f}"),
    MetricColumn("path_length", "Path (m)", False, "{:.1f}"),
    MetricColumn("min_person_distance", "Min dist. person (m) ↑", True, "{:.2f}"),
    MetricColumn("time_in_personal_s", "t < 1.2 m (s) ↓", False, "{:.1f}"),
    MetricColumn("time_in_intimate_s", "t < 0.45 m (s) ↓", False, "{:.1f}"),
    MetricColumn("jerk_linear", "Jerk v (m/s³) ↓", False, "{:.2f}"),
)

_JSONL_DROP = ("path", "traceback", "notes")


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
            ok = [r for r in mine if r.get("status") == STATUS_OK]
            row: dict[str, Any] = {
                "scenario": scenario_label(sc),
                "method": m,
                "trials": len(ok),
                "runs_failed": len(mine) - len(ok),
            }
            if ok:
                agg = aggregate_episodes(
                    [EpisodeMetrics.from_dict(r["metrics"]) for r in ok],
                    failed_time=failed_time,  # type: ignore[arg-type]
                )
                for kind, n in agg.pop("collisions").items():
                    row[f"collisions_{kind}"] = n
                row.update(agg.pop("outcomes"))
                row.update(agg)
            rows.append(row)
    return rows


def _write_table(
    rows: list[dict[str, Any]],
    columns: Sequence[MetricColumn],
    base: Path,
    caption: str,
    notes: Sequence[str],
) -> list[Path]:
    table = MetricsTable(rows, columns, labels=METHOD_LABELS)
    md = table.to_markdown() + ("\n" + "\n".join(f"- {n}" for n in notes) + "\n" if notes else "")
    out = []
    for ext, text in (("md", md), ("csv", table.to_csv()), ("tex", table.to_latex(caption))):
        p = base.with_name(f"{base.name}.{ext}")
        atomic_write_text(p, text)
        out.append(p)
    return out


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
            if t == shown:
                written += trajectory_figure(
                    paths, out / "figures" / f"scenario{sc}", formats=cfg.figures.formats, **kw
                )
            if cfg.figures.all_trials:
                written += trajectory_figure(
                    paths,
                    out / "figures" / "trials" / f"scenario{sc}_trial{t:02d}",
                    formats=["png"],
                    **kw,
                )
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
    notes = _notes(cfg, rows)
    caption = (
        f"Closed-loop results on the simulated scenarios ({cfg.trials} trials each; averages over "
        "successful and unsuccessful trials; human path = the simulator's expert driver; VLM "
        "online = ground-truth oracle standing in for an online VLM)."
    )
    paths: dict[str, str] = {"episodes": str(out / "episodes.jsonl")}
    for p in _write_table(rows, PAPER_COLUMNS, out / "table", caption, notes):
        paths[f"table.{p.suffix[1:]}"] = str(p)
    head = notes[: 3 if cfg.world is not None else 2]  # the grid, vlm_online, the world
    for p in _write_table(rows, DETAIL_COLUMNS, out / "details", caption, head):
        paths[f"details.{p.suffix[1:]}"] = str(p)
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
