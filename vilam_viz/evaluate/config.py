"""Configuration of a closed-loop evaluation: scenarios, trials, methods, how each episode runs and
is judged, and what its `.rrd` holds."""

# Configuration of a closed-loop evaluation: which scenarios, trials and methods, how each episode
# runs (control rate, time limit, the online-VLM stand-in's query rate and latency), how it is
# judged, and what its `.rrd` holds.
#
# It composes the replay's stage configs (`models`, `vlm`, `methods`) so a method is built exactly
# as in `vilam-viz replay`. Preset: `configs/evaluate.yaml`.

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from vilam_viz.config import CONFIGS_DIR, PROJECT_ROOT, StrictModel
from vilam_viz.core.config import MethodsConfig, ModelsConfig, VlmTargetConfig
from vilam_viz.errors import ConfigError
from vilam_viz.metrics.config import EpisodeMetricsConfig
from vilam_viz.sim.config import world_preset

__all__ = [
    "EVALUATE_PRESET",
    "PAPER_METHODS",
    "EvalFiguresConfig",
    "EvalRerunConfig",
    "EvaluateConfig",
    "VlmOnlineConfig",
]

EVALUATE_PRESET = CONFIGS_DIR / "evaluate.yaml"
PAPER_METHODS = ("dwa_lidar", "vlm_online", "vanp", "vilam_no_history", "vilam")

# Fields that only choose which episodes run or how the table is drawn; every other field can
# change an episode's result, so it goes into the hash that guards resuming.
_SELECTION_FIELDS = ("name", "scenarios", "trials", "workers", "figures", "record_frames")
# Options added after tables were made: at their default (today's behaviour) they are left out of
# the hash, so records made before they existed are still reused.
# Fields added after the v1-v4 tables, left out of the episode config at their defaults so its
# hash stays as before ("a.b" names a nested field).
_OPT_IN_FIELDS: dict[str, Any] = {
    "render_model_size": False,
    "rerun.candidates_reach_m": None,
    "models.precision": None,
}


class VlmOnlineConfig(StrictModel):
    """`vlm_online`: the VLM target used directly as the cost map, as an online VLM (CoNVOI)
    would give it. In simulation its scores come from the ground-truth ORACLE (a stand-in for
    the VLM, not a VLM); the query rate and the answer latency are what make it 'online'."""

    query_period_s: float = Field(
        2.0,
        gt=0,
        description="one VLM query per this period (CoNVOI-like: a GPT-4-class model queried "
        "over the internet, the next query once the previous answer is in), s",
    )
    latency_s: float = Field(
        2.0,
        ge=0,
        description="time from a query's frame until its answer can be used; until the first "
        "answer the robot waits (commands a stop), s",
    )


class EvalRerunConfig(StrictModel):
    """What each episode's `.rrd` holds (one file per episode; see `viz.episode_view`)."""

    enabled: bool = Field(True, description="write rrd/<episode>.rrd for every episode")
    image_every: int = Field(
        3,
        ge=1,
        description="log the camera image and attention map every n-th control step (the "
        "candidates, poses, people and plots every step)",
    )
    image_scale: float = Field(0.5, gt=0, le=1, description="logged image size vs the camera's")
    jpeg_quality: int = Field(60, ge=10, le=100, description="JPEG quality of logged images")
    render_blind: bool = Field(
        False,
        description="also render camera images for methods that do not look at them (dwa_lidar, "
        "vlm_online with the oracle): costs ~15 ms per logged frame",
    )
    max_candidates: int = Field(31, ge=2, description="candidates drawn per step (evenly spaced)")
    candidate_points: int = Field(8, ge=2, description="points per drawn candidate")
    scan_points: int = Field(180, ge=1, description="LiDAR returns drawn per step")
    trail_every: int = Field(5, ge=1, description="re-log the driven path every n steps")
    map_display_side: int = Field(
        48,
        ge=8,
        description="the method's map is logged at this long side (native maps upsampled "
        "bilinearly, as the planner looks them up; A_vlm area-averaged down)",
    )
    candidates_reach_m: float | None = Field(
        None,
        gt=0,
        description="display only, as replay's rerun.candidates_reach_m: a slow candidate is "
        "continued on its own arc until its path is this far past the first ground the camera "
        "sees (None: only the planned rollouts, as the v1-v4 tables drew them; make eval-table "
        "sets 1.0 for a versioned world)",
    )


class EvalFiguresConfig(StrictModel):
    """The trajectory figures (one per scenario; all methods and the expert 'human' path)."""

    formats: list[str] = Field(default_factory=lambda: ["png", "pdf"])
    trial: int | None = Field(
        None, ge=0, description="trial shown in figures/scenario<N>.*; None = the first trial"
    )
    all_trials: bool = Field(
        True, description="also draw figures/trials/scenario<N>_trial<K>.png for every trial"
    )


def _eval_methods() -> MethodsConfig:
    return MethodsConfig(run=list(PAPER_METHODS))


class EvaluateConfig(StrictModel):
    """Root of `configs/evaluate.yaml`: the closed-loop evaluation grid and how each cell runs."""

    name: str = Field("eval", description="run label (table caption, episode records)")
    scenarios: list[int] = Field(
        default_factory=lambda: [1, 2, 3, 4],
        description="scenario numbers (configs/scenarios/scenario<N>.yaml)",
    )
    world: str | None = Field(
        None,
        description="which presets the scenario numbers name: null = scenario<N>.yaml (the "
        "worlds of the v1-v4 tables), a version such as v2 = scenario<N>_v2.yaml (the "
        "calibrated worlds, docs/simulator.md), a folder = <folder>/scenario<N>.yaml",
    )
    trials: int = Field(10, ge=1, description="trials per scenario (the paper runs 10)")
    first_seed: int = Field(
        0,
        ge=0,
        description="trial k runs the scenario's seed first_seed + k (seeds 0-9: the "
        "scenario presets' ten trials)",
    )
    workers: int = Field(1, ge=1, description="episodes run in parallel processes")
    control_hz: float = Field(
        10.0,
        gt=0,
        description="planner rate; must divide the camera rate (10 Hz: one plan per camera frame, "
        "the fastest the maps can change); the planners' control_period_s is set to 1/control_hz",
    )
    time_limit_s: float | None = Field(
        None, gt=0, description="episode time limit; None = the scenario's timeout_s"
    )
    scenario_sets: list[str] = Field(
        default_factory=list,
        description="--set overrides applied to every scenario (e.g. 'goal.x=9.0'), for "
        "constructed situations",
    )
    record_frames: bool = Field(
        False,
        description="also write each episode's frames (image, odometry, scan, ground truth, the "
        "method's commands) to recordings/<episode>.bag: the states a method reaches, as "
        "training data (DAgger); an episode reused from an earlier run is not recorded again",
    )
    render_model_size: bool = Field(
        False,
        description="when an episode writes no .rrd and no recording, render its camera at the "
        "models' input size (twice it, area-averaged down) instead of the camera's 640x480 "
        "resized: rendering about 2x cheaper, the maps close to but not equal to the full-size "
        "path's (docs/evaluation.md), so episodes can end differently; off by default",
    )
    lockstep: int = Field(
        0,
        ge=0,
        description="0: each worker runs one episode at a time (the reference loop); K >= 1: a "
        "worker steps K episodes together, one batched model call per control step at batch "
        "lockstep_batch (a record does not depend on K, on which episodes share a batch or on "
        "--workers, but differs from the reference loop's by float rounding)",
    )
    lockstep_batch: int = Field(
        8,
        ge=1,
        description="rows of every lockstep model call (padded): a fixed shape, so results "
        "cannot depend on K; lockstep must not exceed it",
    )
    models: ModelsConfig = Field(default_factory=ModelsConfig)
    vlm: VlmTargetConfig = Field(
        default_factory=lambda: VlmTargetConfig(source="oracle"),
        description="the VLM target; in closed loop always the ground-truth oracle (a stand-in)",
    )
    vlm_online: VlmOnlineConfig = Field(default_factory=VlmOnlineConfig)
    methods: MethodsConfig = Field(
        default_factory=_eval_methods, description="methods.run = the methods evaluated"
    )
    metrics: EpisodeMetricsConfig = Field(default_factory=EpisodeMetricsConfig)
    rerun: EvalRerunConfig = Field(default_factory=EvalRerunConfig)
    figures: EvalFiguresConfig = Field(default_factory=EvalFiguresConfig)

    @model_validator(mode="before")
    @classmethod
    def _methods_default(cls, data: Any) -> Any:
        # MethodsConfig's own default `run` is the replay's four methods; evaluation runs five
        if isinstance(data, dict) and isinstance(data.get("methods"), dict):
            m = data["methods"]
            if "run" not in m:
                data = {**data, "methods": {**m, "run": list(PAPER_METHODS)}}
        return data

    @model_validator(mode="after")
    def _check(self) -> EvaluateConfig:
        if self.vlm.source not in ("oracle", "auto"):
            raise ValueError(
                f"vlm.source={self.vlm.source!r}: closed-loop episodes have no recorded frames to "
                "annotate, so the VLM target is the ground-truth oracle (set vlm.source=oracle)"
            )
        if self.vlm.source == "auto":
            # (object.__setattr__: assignment would re-run this validator)
            object.__setattr__(self, "vlm", self.vlm.model_copy(update={"source": "oracle"}))
        period = 1.0 / self.control_hz
        for name, p in self.methods.planners.items():
            if abs(p.control_period_s - period) > 1e-9:
                self.methods.planners[name] = p.model_copy(update={"control_period_s": period})
        if self.lockstep > self.lockstep_batch:
            raise ValueError(
                f"lockstep={self.lockstep} episodes do not fit a model batch of "
                f"lockstep_batch={self.lockstep_batch}"
            )
        if len(set(self.scenarios)) != len(self.scenarios):
            raise ValueError(f"scenarios {self.scenarios} repeat a scenario")
        if self.world is not None:
            for sc in self.scenarios:
                world_preset(sc, self.world)  # a missing preset is a ConfigError now, not later
        return self

    def scenario_preset(self, scenario: int) -> Path:
        """The preset file scenario `scenario` runs in this config's world."""
        return world_preset(scenario, self.world)

    def world_digest(self) -> str:
        """A digest of the world's presets (every scenario<N>.yaml of 1-4 that it has), so a
        record names the exact world it ran in; '' for the default world."""
        if self.world is None:
            return ""
        h = hashlib.sha256()
        for sc in (1, 2, 3, 4):
            try:
                path = world_preset(sc, self.world)
            except ConfigError:
                continue
            h.update(f"{sc}:".encode() + path.read_bytes() + b";")
        return h.hexdigest()[:16]

    def episode_config(self) -> dict[str, Any]:
        """The part of the config an episode's result depends on (JSON-ready)."""
        data = self.model_dump(mode="json")
        for k in _SELECTION_FIELDS:
            data.pop(k, None)
        for path, default in _OPT_IN_FIELDS.items():  # at their defaults: the hash stays as before
            *parents, key = path.split(".")
            node = data
            for name in parents:
                node = node[name]
            if node.get(key) == default:
                node.pop(key, None)
        # the lockstep loop's results depend on its batch shape, not on K; the reference loop's
        # on neither
        data.pop("lockstep", None)
        if self.lockstep == 0:
            data.pop("lockstep_batch", None)
        data["methods"].pop("run", None)
        # The default world leaves the dict as it was before worlds had versions (so records of
        # the v1-v4 tables still resume); any other world adds its name and its presets' digest,
        # so episodes of two worlds (or of an edited preset) never share a folder or a table.
        if self.world is None:
            data.pop("world")
        else:
            data["world_digest"] = self.world_digest()
        return data

    def episode_hash(self) -> str:
        """Short digest of `episode_config`, with the paths inside this checkout (the default
        models preset) relative to it, so every clone of the project computes the same one:
        records made under another config are not reused, those of another clone are."""
        return _digest(_portable(self.episode_config()))

    def episode_hashes(self) -> tuple[str, str]:
        """The hashes a record of this config may carry: `episode_hash`, and the one made before
        hashes were portable (this checkout's absolute paths in it), so the records that earlier
        tables wrote here (runs/eval_v2) still resume and still share a folder with new ones."""
        data = self.episode_config()
        return _digest(_portable(data)), _digest(data)

    def run_label(self) -> Literal["full", "reduced"]:
        """'full' for the paper's grid (4 scenarios × 10 trials × 5 methods), else 'reduced'."""
        full = (
            sorted(self.scenarios) == [1, 2, 3, 4]
            and self.trials >= 10
            and set(PAPER_METHODS) <= set(self.methods.run)
        )
        return "full" if full else "reduced"


def _digest(data: dict[str, Any]) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _portable(node: Any) -> Any:
    """`node` (JSON-ready) with every absolute path inside the project's checkout made relative
    to it (POSIX form); other paths, such as a `--world` folder elsewhere, stay as they are."""
    if isinstance(node, dict):
        return {k: _portable(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_portable(v) for v in node]
    if isinstance(node, str) and Path(node).is_absolute():
        try:
            return Path(node).relative_to(PROJECT_ROOT).as_posix()
        except ValueError:
            return node
    return node
