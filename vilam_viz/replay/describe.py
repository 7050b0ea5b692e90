"""What a finished run is, read back from its config.yaml and metrics.json: whose path the human
is (expert or teleoperator), where the VLM target came from, and the settings `compare` shows."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import yaml

from vilam_viz.rundirs import CONFIG_NAME

__all__ = [
    "HumanKind",
    "human_command_label",
    "human_kind",
    "human_path_label",
    "read_run_config",
    "run_facets",
    "vlm_target_source",
]

log = logging.getLogger(__name__)

HumanKind = Literal["expert", "teleoperator", "derived", "none", "unknown"]


def read_run_config(run_dir: Path) -> dict[str, Any]:
    """The run's resolved config.yaml as a dict ({} when it is missing or unreadable: the
    figures and tables then say less, they do not fail)."""
    path = Path(run_dir) / CONFIG_NAME
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, yaml.YAMLError) as err:
        log.warning("%s: unreadable (%s); the run's settings are not shown", path, err)
        return {}
    return data if isinstance(data, dict) else {}


def _note(metrics: Mapping[str, Any], prefix: str) -> str | None:
    for n in metrics.get("notes") or []:
        if isinstance(n, str) and n.startswith(prefix):
            return n[len(prefix) :].strip()
    return None


def human_kind(metrics: Mapping[str, Any]) -> HumanKind:
    """Who 'the human' of a run is, from its `human:` note: the simulator's expert driver
    (synthetic runs), a teleoperator's recorded command, one derived from the odometry twist,
    none, or unknown (a run written before the note existed)."""
    note = _note(metrics, "human:")
    if note is None:
        return "unknown"
    if "EXPERT" in note:
        return "expert"
    if note.startswith("NONE"):
        return "none"
    if note.startswith("DERIVED"):
        return "derived"
    return "teleoperator"


def human_path_label(kind: HumanKind) -> str:
    """The legend entry of the driven path a run compares against."""
    return {
        "expert": "expert's path (the simulator's driver)",
        "teleoperator": "teleoperator's path (recorded odometry)",
        "derived": "teleoperator's path (recorded odometry)",
        "none": "recorded path (odometry)",
        "unknown": "human (recorded)",
    }[kind]


def human_command_label(kind: HumanKind) -> str:
    """The legend entry of the command a run compares against."""
    return {
        "expert": "expert's command (the simulator's driver)",
        "teleoperator": "teleoperator's command (recorded)",
        "derived": "teleoperator (from the odometry twist)",
        "none": "human command",
        "unknown": "human (recorded)",
    }[kind]


def _get(cfg: Mapping[str, Any], dotted: str) -> Any:
    cur: Any = cfg
    for part in dotted.split("."):
        if not isinstance(cur, Mapping) or part not in cur:
            return None
        cur = cur[part]
    return cur


def vlm_target_source(
    metrics: Mapping[str, Any], cfg: Mapping[str, Any] | None = None
) -> str | None:
    """Where a run's VLM target came from, short: '<name> (oracle)' (the ground-truth stand-in),
    'VLM <model>' (an annotation file of a real VLM's answers; the model named in the config,
    else the one the file holds for this recording), or None (no VLM target)."""
    source = metrics.get("vlm_source")
    cfg = cfg or {}
    if source == "oracle":
        name = _get(cfg, "vlm.oracle.model")
        return f"{name} (oracle)" if name else "oracle"
    if source != "cache":
        return None
    model, prompt = _get(cfg, "vlm.model"), _get(cfg, "vlm.prompt_version")
    annotations = _get(cfg, "vlm.annotations")
    if model is None and annotations:
        from vilam_viz.errors import VilamError
        from vilam_viz.vlm.cache import AnnotationStore

        try:
            found = AnnotationStore.load(Path(annotations)).sources(
                str(metrics.get("recording_id"))
            )
        except (OSError, VilamError):
            found = []
        if len(found) == 1:
            model, prompt = found[0]
    if model is None:
        return f"VLM annotations {Path(str(annotations)).name}" if annotations else "VLM"
    return f"VLM {model}" + (f" ({prompt})" if prompt else "")


def _model_note(metrics: Mapping[str, Any], name: str) -> str | None:
    return _note(metrics, f"{name}:")


def run_facets(metrics: Mapping[str, Any], cfg: Mapping[str, Any]) -> dict[str, str]:
    """The settings of a run that `compare` may show, by column name: recording, human, teacher,
    each student (its note: adapters, checkpoint or stand-in), VLM target, methods, variants and
    the settings of each planner preset its methods use (resolved, flattened to `key=value`)."""
    out: dict[str, str] = {}
    rec = metrics.get("recording")
    out["recording"] = Path(str(rec)).name if rec else "?"
    out["human"] = human_kind(metrics)
    out["teacher"] = _model_note(metrics, "teacher") or str(
        _get(cfg, "models.teacher.checkpoint") or "?"
    )
    for s in metrics.get("maps") or []:
        if s in ("teacher", "vlm"):
            continue
        out[f"student {s}"] = _model_note(metrics, s) or "?"
    out["VLM target"] = vlm_target_source(metrics, cfg) or "none"
    out["methods"] = ",".join(metrics.get("methods") or [])
    variants = metrics.get("variants") or {}
    out["variants"] = ",".join(variants) if variants else "-"
    specs = _get(cfg, "methods.specs") or {}
    planners = _get(cfg, "methods.planners") or {}
    used = [(specs.get(m) or {}).get("planner") for m in metrics.get("methods") or []]
    for preset in dict.fromkeys(p for p in used if p is not None):  # each preset once
        flat = _flatten(planners.get(preset) or {})
        out[f"planner {preset}"] = " ".join(f"{k}={v}" for k, v in flat.items())
    return out


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{key}."))
        else:
            out[key] = v
    return out
