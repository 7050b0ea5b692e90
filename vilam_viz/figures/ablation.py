"""The ablation rows of a replay run: ViLAM against its people-only-target and no-history
ablations (means, agreement with A_vlm, attention probe) and the history-dependence figures."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vilam_viz.config import resolve_path
from vilam_viz.core.config import VLM_MAP
from vilam_viz.figures.tables import MetricColumn
from vilam_viz.metrics.attention import attention_cosine, pair_key
from vilam_viz.metrics.probe import PROBE_CLASSES
from vilam_viz.replay.results import keyframe_indices, read_keyframe
from vilam_viz.rundirs import CONFIG_NAME

__all__ = [
    "ABLATIONS",
    "ABLATION_COLUMNS",
    "HISTORY_COLUMNS",
    "keyframe_cosine",
    "run_ablation_rows",
    "run_history_rows",
]

log = logging.getLogger(__name__)

# (ablation, the full method, its ablation): shown where a run planned both methods.
ABLATIONS: tuple[tuple[str, str, str], ...] = (
    ("VLM target", "vilam", "vilam_people_only"),
    ("image history", "vilam", "vilam_no_history"),
)

ABLATION_COLUMNS: tuple[MetricColumn, ...] = (
    MetricColumn("frechet", "Fréchet (m) ↓", False, "{:.3f}"),
    MetricColumn("dv", "abs Δv (m/s) ↓", False, "{:.3f}"),
    MetricColumn("dw", "abs Δω (rad/s) ↓", False, "{:.3f}"),
    MetricColumn("cos_vlm", "cos to A_vlm ↑", True, "{:.3f}"),
    MetricColumn("probe_people", "probe people ↑", True, "{:.3f}"),
    MetricColumn("probe_static", "probe curbs/obstacles ↑", True, "{:.3f}"),
    MetricColumn("probe_elsewhere", "probe elsewhere ↓", False, "{:.3f}"),
)

HISTORY_COLUMNS: tuple[MetricColumn, ...] = (
    MetricColumn("heldout_history_vs_current", "held-out cos(history, current frame) ↓", False),
    MetricColumn("replay_map_cos", "cos(map, w/o-history map) on keyframes ↓", False),
    MetricColumn("keyframes", "keyframes", True, "{:.0f}"),
)


def _run_config(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / CONFIG_NAME
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        log.warning("%s: unreadable (%s); ablation rows without the students' training", path, err)
        return {}
    return data if isinstance(data, dict) else {}


def _map_of(cfg: dict[str, Any], method: str) -> str:
    spec = ((cfg.get("methods") or {}).get("specs") or {}).get(method) or {}
    return str(spec.get("map") or method)


def _student_record(cfg: dict[str, Any], key: str) -> dict[str, Any]:
    """What the student's adapter folder says of its training: target oracle, history, held-out
    figures (empty where the run names no adapters or the folder has no summary)."""
    spec = ((cfg.get("models") or {}).get("students") or {}).get(key) or {}
    folder = resolve_path(Path(spec["adapters"])) if spec.get("adapters") else None
    if folder is None:
        return {}
    out: dict[str, Any] = {"adapters": str(folder)}
    try:
        summary = json.loads((Path(folder) / "summary.json").read_text(encoding="utf-8"))
        student = yaml.safe_load((Path(folder) / "config.yaml").read_text(encoding="utf-8"))
    except (OSError, ValueError, yaml.YAMLError):
        return out
    sources = summary.get("annotation_sources") or []
    out["target"] = ", ".join(str(s[-1]) for s in sources) or None
    out["use_history"] = ((student or {}).get("student") or {}).get("use_history")
    best = summary.get("best") or {}
    out["heldout_history_vs_current"] = best.get("cos_history_vs_current")
    out["heldout_cos_vlm"] = best.get("cos_vilam_vlm")
    return out


def _summary_mean(summary: dict[str, Any], key: str) -> float | None:
    s = summary.get(key)
    return None if s is None else s.get("mean")


def keyframe_cosine(run_dir: Path, a: str, b: str) -> tuple[float | None, int]:
    """Mean cosine between maps `a` and `b` over the run's keyframes that hold both, and how
    many keyframes that was (None, 0 where none does)."""
    values = []
    for k in keyframe_indices(run_dir):
        _, maps, _ = read_keyframe(run_dir, k)
        if a in maps and b in maps:
            values.append(attention_cosine(maps[a], maps[b]))
    return (float(np.mean(values)) if values else None), len(values)


def run_ablation_rows(
    run_dir: Path, metrics: dict[str, Any], *, group_prefix: str = ""
) -> list[dict[str, Any]]:
    """Two rows per ablation in `ABLATIONS` whose methods both ran: the full ViLAM and its
    ablation, with the run's means, agreement with A_vlm and attention probe of each map."""
    out: list[dict[str, Any]] = []
    d, m = Path(run_dir), metrics
    methods = list(m.get("methods", []))
    cfg = _run_config(d)
    s = m["summary"]
    for ablation, full, ablated in ABLATIONS:
        if full not in methods or ablated not in methods:
            continue
        group = f"{group_prefix}{ablation}"
        for method in (full, ablated):
            key = _map_of(cfg, method)
            rec = _student_record(cfg, key)
            history = rec.get("use_history")
            if ablation == "VLM target":
                what = f"target {rec.get('target') or '?'}"
            elif history is None:
                what = "history ?"
            else:
                what = "image history" if history else "current frame only"
            out.append(
                {
                    "group": group,
                    "ablation": ablation,
                    "method": method,
                    "row": f"{method} ({what})",
                    **{k: _summary_mean(s, f"{method}/{k}") for k in ("frechet", "dv", "dw")},
                    "cos_vlm": _summary_mean(s, f"agreement/{pair_key(key, VLM_MAP)}/cosine"),
                    **{f"probe_{c}": _summary_mean(s, f"probe/{key}/{c}") for c in PROBE_CLASSES},
                }
            )
    return out


def run_history_rows(run_dir: Path, metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """The history-dependence figures of ViLAM where its no-history ablation ran too: its held-out
    cos(map from the real history, map from the current frame repeated) from its distillation,
    and on this replay the cosine of its map with the ablation's over the keyframes."""
    out: list[dict[str, Any]] = []
    methods = list(metrics.get("methods", []))
    cfg = _run_config(Path(run_dir))
    for _, full, ablated in ABLATIONS:
        if ablated != "vilam_no_history" or full not in methods or ablated not in methods:
            continue
        a, b = _map_of(cfg, full), _map_of(cfg, ablated)
        cos, n = keyframe_cosine(Path(run_dir), a, b)
        out.append(
            {
                "row": full,
                "heldout_history_vs_current": _student_record(cfg, a).get(
                    "heldout_history_vs_current"
                ),
                "replay_map_cos": cos,
                "keyframes": n,
            }
        )
    return out
