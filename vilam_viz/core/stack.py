"""The per-method stacks of the paper's table (dwa_lidar, vlm_online, vanp, vilam,
vilam_no_history): every map and every plan for one observation."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from vilam_viz.config import resolve_path
from vilam_viz.core.config import TEACHER_MAP, VLM_MAP, MethodsConfig, ModelsConfig, VlmTargetConfig
from vilam_viz.core.observation import Observation
from vilam_viz.core.vlm_target import VlmTarget, VlmTargetProvider
from vilam_viz.errors import ReplayError
from vilam_viz.geometry import Size, fit_long_side
from vilam_viz.planning import DwaPlanner, PlanResult, RolloutCache

if TYPE_CHECKING:
    from vilam_viz.models import StreamingAttention, StreamResult
    from vilam_viz.models.factory import MapKind
    from vilam_viz.models.streaming import CalibrationFrames

__all__ = ["MethodStack", "Perception", "StepResult"]

log = logging.getLogger(__name__)


# the StreamResult field of each map kind: the stack asks its models for these alone
# (`StreamingAttention.only_maps`: the teacher's VANP map needs no history Transformer)
_FIELDS: dict[str, str] = {"default": "map", "vanp": "vanp_map", "history": "history_map"}


def _pick(result: StreamResult, kind: MapKind) -> np.ndarray:
    return result.get(_FIELDS[kind])


@dataclass(frozen=True)
class Perception:
    """What an observation gives before planning: every map, the held VLM target, latencies."""

    maps: dict[str, np.ndarray]  # map key -> float32 (h, w) native; 'vlm' resampled to the finest
    vlm: VlmTarget | None
    map_size: Size
    latency_ms: dict[str, float]  # 'models', 'vlm'


@dataclass(frozen=True)
class StepResult:
    """Every map and every plan at one frame, with per-stage latency."""

    maps: dict[str, np.ndarray]  # map key -> float32 (h, w) in [0, 1] at the models' native
    #                               size; 'vlm' is A_vlm resampled to that size
    vlm: VlmTarget | None  # the held VLM target (A_vlm at image size), None when unavailable
    plans: dict[str, PlanResult | None]  # method -> plan (None: its map was unavailable)
    latency_ms: dict[str, float]  # 'models', 'vlm', 'plan/<method>', 'plan', 'step'
    map_size: Size = field(default_factory=lambda: Size(width=0, height=0))  # native maps
    notes: tuple[str, ...] = field(default_factory=tuple)


def _attention(
    models: ModelsConfig,
    students: list[str],
    include_teacher: bool,
    calibration: CalibrationFrames | None,
) -> tuple[StreamingAttention, dict[str, MapKind], list[str]]:
    """The models' stream asked for the maps the stack reads, their kinds and notes."""
    from vilam_viz.core.calibration import sample_calibration
    from vilam_viz.models.factory import build_attention

    attention, kinds, notes = build_attention(
        models,
        students,
        include_teacher=include_teacher,
        calibration=calibration if calibration is not None else sample_calibration(),
    )
    attention.only_maps({k: {_FIELDS[kind]} for k, kind in kinds.items()})
    return attention, kinds, notes


class MethodStack:
    """Maps (teacher, students, VLM target) and a planner per method, stepped once per frame."""

    def __init__(
        self,
        planners: dict[str, tuple[DwaPlanner, str | None]],
        *,
        attention: StreamingAttention | None = None,
        map_kinds: dict[str, MapKind] | None = None,
        vlm: VlmTargetProvider | None = None,
        notes: Sequence[str] = (),
    ) -> None:
        self.planners = planners  # method -> (planner, map key or None)
        self.attention = attention
        self.map_kinds = dict(map_kinds or {})
        self.vlm = vlm
        self.notes = list(notes)
        self._last_stamp_ns: int | None = None  # the previous plan's frame: the time between plans
        for method, (_, key) in planners.items():
            if key is not None and key != VLM_MAP and key not in self.map_kinds:
                raise ReplayError(f"method {method!r} needs map {key!r}, which no model gives")
            if key == VLM_MAP and vlm is None:
                raise ReplayError(f"method {method!r} needs the VLM target, which is disabled")

    @classmethod
    def from_config(
        cls,
        models: ModelsConfig,
        vlm: VlmTargetConfig,
        methods: MethodsConfig,
        run: Sequence[str] | None = None,
        *,
        extra_maps: Sequence[str] = (),
        vlm_source: Literal["oracle", "cache", "none"] | None = None,
        vlm_latency_s: float = 0.0,
        needed_maps_only: bool = False,
        plan_cache: RolloutCache | None = None,
        calibration: CalibrationFrames | None = None,
        map_kinds: dict[str, MapKind] | None = None,
    ) -> MethodStack:
        """Build the stack for `run` methods (default `methods.run`) and any `extra_maps` (e.g.
        the teacher and students shown in the viewer even without a planner); its planners
        share `plan_cache` (the driver's; None: each computes its own). `calibration`: the
        frames an int8 stream calibrates on (a replay's: its recording's first frames; None:
        the shipped sample recording's, `core.calibration`), read only if a stream quantizes.
        `map_kinds`: the models' maps and kinds where the models run in another process (a
        replay's `perceiver`): none is loaded here, and the stack plans on the maps it is given."""
        # `vlm_source` overrides `vlm.source` ('auto' must be resolved by the caller, who knows
        # whether the frames carry ground truth: `resolve_vlm_source`). `needed_maps_only` runs only
        # the models whose maps the methods use (closed-loop evaluation: a student's episode does
        # not run the teacher too).
        run = list(methods.run if run is None else run)
        unknown = [m for m in run if m not in methods.specs]
        if unknown:
            raise ReplayError(f"unknown method(s) {unknown}; choose from {sorted(methods.specs)}")
        keys = {methods.specs[m].map for m in run} | set(extra_maps)
        keys.discard(None)
        students = sorted(k for k in keys if k not in (TEACHER_MAP, VLM_MAP) and k is not None)
        notes: list[str] = []
        attention: StreamingAttention | None = None
        kinds: dict[str, MapKind] = {}
        if map_kinds is not None:
            kinds = dict(map_kinds)
        elif students or TEACHER_MAP in keys:
            include_teacher = not needed_maps_only or TEACHER_MAP in keys
            attention, kinds, notes = _attention(models, students, include_teacher, calibration)
            left = [m for m in run if methods.specs[m].map in set(students) - set(kinds)]
            if left:  # their student was left out (made for another teacher): so are they
                run = [m for m in run if m not in left]
                notes.append(f"methods left out with their student: {', '.join(left)}")
        source = vlm_source or vlm.source
        provider = None
        if source == "auto":
            raise ReplayError("vlm.source 'auto' must be resolved before building the stack")
        if source in ("oracle", "cache"):
            store = None
            if source == "cache":
                from vilam_viz.vlm.cache import AnnotationStore

                path = resolve_path(vlm.annotations)
                if path is None:
                    raise ReplayError("vlm.source=cache needs vlm.annotations=FILE")
                store = AnnotationStore.load(path)
                notes.append(f"VLM target: annotations from {path}")
            else:
                notes.append(
                    f"VLM target: ground-truth ORACLE {vlm.oracle.model} (a stand-in for the "
                    "VLM, not a VLM; synthetic recordings only)"
                )
            provider = VlmTargetProvider(vlm, source, store, latency_s=vlm_latency_s)
        # one planner per method, never shared: a planner keeps state (the ground memory of the
        # map), and methods sharing a preset would otherwise fuse each other's maps into it
        # (they share the driver's cache of candidate grids and LiDAR results: read-only values)
        planners = {
            m: (
                DwaPlanner(methods.planners[methods.specs[m].planner], cache=plan_cache),
                methods.specs[m].map,
            )
            for m in run
        }
        return cls(planners, attention=attention, map_kinds=kinds, vlm=provider, notes=notes)

    @property
    def methods(self) -> list[str]:
        """The methods planned at each step."""
        return list(self.planners)

    @property
    def needs_image(self) -> bool:
        """Whether a step reads the observation's pixels (only the models do; the VLM oracle reads
        ground truth and the planners only the camera model), so a caller can skip rendering."""
        return self.attention is not None

    @property
    def map_keys(self) -> list[str]:
        """Every map a step returns (the VLM target as 'vlm')."""
        return [*self.map_kinds, *([VLM_MAP] if self.vlm is not None else [])]

    def fork(self) -> MethodStack:
        """A stack for another episode run beside this one (lockstep): the same models (one
        `StreamingAttention`, shared), its own planners and VLM target, freshly made."""
        planners = {m: (DwaPlanner(p.config), key) for m, (p, key) in self.planners.items()}
        vlm = None
        if self.vlm is not None:
            vlm = VlmTargetProvider(
                self.vlm.cfg, self.vlm.source, self.vlm.store, latency_s=self.vlm.latency_ns / 1e9
            )
        return MethodStack(
            planners, attention=self.attention, map_kinds=self.map_kinds, vlm=vlm, notes=self.notes
        )

    def reset(self, recording_id: str | None = None) -> None:
        """Forget image history, the held VLM target and the planners' ground memory of the map
        (start of a new episode); with `recording_id`, only that recording's image history (the
        models shared by stacks of episodes run together)."""
        if self.attention is not None:
            self.attention.reset(recording_id)
        if self.vlm is not None:
            self.vlm.reset()
        self._last_stamp_ns = None
        for planner, _ in self.planners.values():
            planner.reset()

    def step(self, obs: Observation) -> StepResult:
        """Maps of every model, the VLM target, and a plan per method for one observation."""
        t_start = time.perf_counter()
        return self.plan(obs, self.perceive(obs), t_start=t_start)

    def perceive(self, obs: Observation) -> Perception:
        """The maps of every model and the VLM target for one observation (no planning)."""
        return self.perceive_many([obs])[0]

    def perceive_many(self, observations: Sequence[Observation]) -> list[Perception]:
        """`perceive` for consecutive observations of one stream, the models' backbone batched
        (`StreamingAttention.step_many`); each one's models latency is its share of the batch."""
        outs: list[dict[str, StreamResult] | None] = [None] * len(observations)
        model_ms = 0.0
        if self.attention is not None and observations:
            t0 = time.perf_counter()
            ids = {o.recording_id for o in observations}
            if len(ids) == 1:
                outs = list(
                    self.attention.step_many(
                        [o.rgb for o in observations],
                        [o.stamp_ns for o in observations],
                        observations[0].recording_id,
                    )
                )
            else:
                outs = [
                    self.attention.step(o.rgb, o.stamp_ns, o.recording_id) for o in observations
                ]
            model_ms = (time.perf_counter() - t0) * 1e3 / len(observations)
        return [
            self.perception_from(obs, out, model_ms)
            for obs, out in zip(observations, outs, strict=True)
        ]

    def perception_from(
        self, obs: Observation, out: dict[str, StreamResult] | None, model_ms: float = 0.0
    ) -> Perception:
        """The perception of `obs` from the models' results for it (`out`, None without
        models, computed by the caller: `perceive_many`, or a lockstep batch) and the VLM target."""
        lat: dict[str, float] = {}
        maps: dict[str, np.ndarray] = {}
        size = Size(width=0, height=0)
        if out is not None:
            maps = {k: _pick(out[k], kind) for k, kind in self.map_kinds.items()}
            # the finest map's grid (a student's motion map may be finer than layer4's)
            size = max((Size.of(m) for m in maps.values()), key=lambda z: z.width * z.height)
            lat["models"] = model_ms
        target = None
        if self.vlm is not None:
            t0 = time.perf_counter()
            target = self.vlm.at(obs)
            if target is not None:
                if size.width == 0:
                    size = fit_long_side(Size.of(target.map), self.vlm.cfg.native_side)
                maps[VLM_MAP] = target.at(size)
            lat["vlm"] = (time.perf_counter() - t0) * 1e3
        return Perception(maps, target, size, lat)

    def plan(
        self, obs: Observation, seen: Perception, *, t_start: float | None = None
    ) -> StepResult:
        """A plan per method for `obs` from its perception (`perceive`); `t_start` = when the
        step began (its 'step' latency), default: now plus the perception's own latency."""
        t_plan = time.perf_counter()
        if t_start is None:
            t_start = t_plan - sum(seen.latency_ms.values()) * 1e-3
        lat = dict(seen.latency_ms)
        maps, target = dict(seen.maps), seen.vlm
        # the time since the previous frame moves the planners' ground memory (a recording's
        # frames need not come at the planners' control period); the first frame: the period
        last, self._last_stamp_ns = self._last_stamp_ns, obs.stamp_ns
        elapsed = None if last is None or obs.stamp_ns <= last else (obs.stamp_ns - last) / 1e9
        plans: dict[str, PlanResult | None] = {}
        for method, (planner, key) in self.planners.items():
            t0 = time.perf_counter()
            if key is None:
                plans[method] = planner.plan(
                    obs.goal, obs.velocity, camera=obs.camera, scan=obs.scan
                )
            else:
                # the planner looks maps up bilinearly at any resolution: native maps as they
                # are, A_vlm at image size
                amap = target.map if key == VLM_MAP and target is not None else maps.get(key)
                plans[method] = (
                    None
                    if amap is None
                    else planner.plan(
                        obs.goal,
                        obs.velocity,
                        attention=amap,
                        camera=obs.camera,
                        scan=obs.scan,
                        elapsed_s=elapsed,
                    )
                )
            lat[f"plan/{method}"] = (time.perf_counter() - t0) * 1e3
        lat["plan"] = (time.perf_counter() - t_plan) * 1e3
        lat["step"] = (time.perf_counter() - t_start) * 1e3
        return StepResult(
            maps=maps,
            vlm=target,
            plans=plans,
            latency_ms=lat,
            map_size=seen.map_size,
        )
