"""The per-method stacks of the paper's table, and one step that gives every map and every plan.

Both the open-loop replay (`replay.engine`) and the closed-loop evaluation call this module, so
a method means the same thing in both. Usage::

    stack = MethodStack.from_config(cfg.models, cfg.vlm, cfg.methods)   # ReplayConfig sections
    for frame in recording.frames():                # or: frame = env.reset(); ... env.step(cmd)
        out = stack.step_frame(frame)               # goal: the frame's recorded goal
        out.plans["vilam"].command                  # Twist2D to send / to compare
        out.maps["teacher"], out.vlm.map            # native model maps; A_vlm at image size

Methods (`MethodsConfig.specs`): `dwa_lidar` (DWA on the 2D LiDAR, no map), `vlm_online` (the
VLM target as the social cost map), `vanp` (teacher map + social planner), `vilam` and
`vilam_no_history` (a student's map + social planner). A map that is not available at a frame
(a VLM cache before its first annotation) leaves its methods without a plan at that frame.

The VLM target is the ground-truth ORACLE (synthetic recordings only; a stand-in for the VLM,
not a VLM) or annotations from an annotation cache (`vilam-viz annotate`), held between
annotated frames and marked stale when older than `max_age_s`.
"""

from __future__ import annotations

import copy
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import cv2
import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.errors import ReplayError, VlmError
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.planning import DwaPlanner, PlanResult, goal_in_robot_frame
from vilam_viz.replay.config import (
    TEACHER_MAP,
    VLM_MAP,
    MethodsConfig,
    ModelsConfig,
    VlmTargetConfig,
    resolve_path,
)
from vilam_viz.types import LaserScan2D, Twist2D
from vilam_viz.vlm.frontiers import FrontierScores, frontier_masks
from vilam_viz.vlm.maps import resample_map

if TYPE_CHECKING:
    from vilam_viz.models import StreamingAttention, StreamResult, VanpModel
    from vilam_viz.recording.frame import Frame
    from vilam_viz.vlm.cache import AnnotationStore

__all__ = [
    "MethodStack",
    "Observation",
    "StepResult",
    "VlmTarget",
    "VlmTargetProvider",
    "build_attention",
    "recorded_goal",
    "resolve_vlm_source",
]

log = logging.getLogger(__name__)

MapKind = Literal["default", "vanp", "history"]


@dataclass(frozen=True)
class Observation:
    """What the stack needs at one instant: a recorded Frame or a SimEnv observation."""

    stamp_ns: int
    rgb: np.ndarray  # (H, W, 3) uint8, decoded once by the caller
    camera: CameraModel
    goal: np.ndarray  # (2,) robot frame, m
    velocity: Twist2D  # current (odometry) velocity: the dynamic window's centre
    scan: LaserScan2D | np.ndarray | None = None
    ground_truth: GroundTruth | None = None  # synthetic runs only (the oracle reads it)
    recording_id: str = ""  # keys the models' history cache and the annotation lookup

    @classmethod
    def from_frame(
        cls,
        frame: Frame,
        goal: np.ndarray | None = None,
        rgb: np.ndarray | None = None,
        *,
        fallback_distance: float = 3.0,
    ) -> Observation:
        """From a Frame; `goal` (robot frame) defaults to the recorded goal, else straight ahead."""
        if frame.camera is None:
            raise ReplayError(f"frame {frame.index}: no camera model (CameraInfo or config)")
        if goal is None:
            goal = recorded_goal(frame)
        if goal is None:
            goal = np.array([fallback_distance, 0.0])
        return cls(
            stamp_ns=frame.stamp_ns,
            rgb=frame.image.rgb() if rgb is None else rgb,
            camera=frame.camera,
            goal=np.asarray(goal, dtype=np.float64).reshape(2),
            velocity=frame.velocity or Twist2D(0.0, 0.0),
            scan=frame.scan,
            ground_truth=frame.ground_truth,
            recording_id=frame.recording_id,
        )


def recorded_goal(frame: Frame) -> np.ndarray | None:
    """The frame's goal topic in the robot frame at the frame's pose (None without either)."""
    if frame.goal is None or frame.pose is None:
        return None
    return goal_in_robot_frame((frame.goal.x, frame.goal.y), frame.pose)


# -- the VLM target -----------------------------------------------------------------------


@dataclass(frozen=True)
class VlmTarget:
    """The VLM target held at one frame: P(f) of each frontier and A_vlm at image size."""

    scores: FrontierScores
    map: np.ndarray  # (H', W') float32 in [0, 1]: the camera's resolution × vlm.map_scale
    annotated_ns: int  # time of the frame the annotation was made for
    age_s: float  # how old the held annotation is at this frame
    stale: bool  # older than max_age_s
    fresh: bool  # a new annotation arrived at this frame
    source: Literal["oracle", "cache"]
    model: str  # e.g. "oracle-gt-v1" (the ground-truth oracle, not a VLM) or "gpt-4o"
    reasoning: str = ""

    def at(self, size: tuple[int, int]) -> np.ndarray:
        """A_vlm resampled to (h, w) by area averaging (the models' native resolution)."""
        return resample_map(self.map, size)


class VlmTargetProvider:
    """Gives the VLM target at each frame from the oracle or an annotation cache, held in between.

    Oracle: one frame per `every_s` (on a grid from the first frame, as `vilam-viz annotate`
    picks them) is scored from ground truth; with `latency_s` > 0 its answer becomes usable only
    that much later (an online VLM's delay, for closed-loop runs). Cache: the newest successful
    annotation at or before the frame (`AnnotationStore.lookup`).
    """

    def __init__(
        self,
        cfg: VlmTargetConfig,
        source: Literal["oracle", "cache"],
        store: AnnotationStore | None = None,
        *,
        latency_s: float = 0.0,
    ) -> None:
        if source == "cache" and store is None:
            raise VlmError("a cache VLM target needs an annotation store")
        self.cfg = cfg
        self.source: Literal["oracle", "cache"] = source
        self.store = store
        self.latency_ns = round(latency_s * 1e9)
        self.model = cfg.oracle.model if source == "oracle" else (cfg.model or "")
        self._t0: int | None = None
        self._last_bin = -1
        self._pending: list[
            tuple[int, int, FrontierScores, str]
        ] = []  # (usable, made, scores, why)
        self._held: tuple[int, FrontierScores, str] | None = None
        self._blurred: dict[tuple[object, ...], np.ndarray] = {}
        self._cam_src: CameraModel | None = None
        self._cam: CameraModel | None = None

    def reset(self) -> None:
        """Forget the held annotation and the query grid (a new episode or recording)."""
        self._t0, self._last_bin, self._pending, self._held = None, -1, [], None

    def map_camera(self, camera: CameraModel) -> CameraModel:
        """The camera A_vlm is computed for: `camera` scaled by `map_scale`."""
        s = self.cfg.map_scale
        if s >= 1.0:
            return camera
        return camera.scaled(max(1, round(camera.width * s)), max(1, round(camera.height * s)))

    def _map(self, camera: CameraModel, scores: FrontierScores) -> np.ndarray:
        """`vlm.maps.vlm_map` for `camera`, computed as Σ P(f)·blur(mask_f): the Gaussian blur is linear, so
        blurring each frontier's mask once per camera gives the same map (to float rounding,
        checked in tests) in ~1 ms instead of ~70 ms of painting and blurring per annotation."""
        key = (
            camera.width,
            camera.height,
            camera.K.tobytes(),
            camera.R.tobytes(),
            camera.t.tobytes(),
        )
        blurred = self._blurred.get(key)
        if blurred is None:
            masks = frontier_masks(camera, self.cfg.frontiers).astype(np.float32)
            sigma = self.cfg.map.sigma_frac * camera.width
            if sigma > 0:
                masks = np.stack(
                    [
                        cv2.GaussianBlur(m, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REPLICATE)
                        for m in masks
                    ]
                )
            blurred = masks.reshape(3, -1)
            if len(self._blurred) > 8:
                self._blurred.clear()
            self._blurred[key] = blurred
        p = np.asarray(scores, dtype=np.float32)  # (3,) left, centre, right
        a = (p @ blurred).reshape(camera.height, camera.width)  # (H, W)
        a /= max(1.0, float(a.max(initial=0.0)))
        out = np.clip(a, 0.0, 1.0, out=a)
        out.setflags(write=False)
        return out

    def _camera(self, camera: CameraModel) -> CameraModel:
        if self._cam_src is not camera:
            self._cam_src, self._cam = camera, self.map_camera(camera)
        assert self._cam is not None
        return self._cam

    def _oracle(self, obs: Observation) -> tuple[int, FrontierScores, str, bool] | None:
        from vilam_viz.vlm.oracle import oracle_scores

        t = obs.stamp_ns
        if self._t0 is None or t < self._t0:
            self.reset()
            self._t0 = t
        b = (t - self._t0) // max(1, round(self.cfg.every_s * 1e9))
        if b > self._last_bin:
            self._last_bin = int(b)
            if obs.ground_truth is None:
                raise VlmError(
                    f"recording {obs.recording_id!r}: frame at {t} ns has no ground truth; the "
                    "oracle works only on synthetic recordings (set vlm.source=cache and "
                    "vlm.annotations=FILE from `vilam-viz annotate --vlm openai`)"
                )
            scores = oracle_scores(obs.ground_truth, self.cfg.frontiers, self.cfg.oracle)
            n = len(obs.ground_truth.people)
            why = f"ground-truth oracle (not a VLM): {n} {'person' if n == 1 else 'people'}"
            self._pending.append((t + self.latency_ns, t, scores, why))
        fresh = False
        while self._pending and self._pending[0][0] <= t:
            _, made, scores, why = self._pending.pop(0)
            self._held, fresh = (made, scores, why), True
        if self._held is None:
            return None
        return (*self._held, fresh)

    def _cache(self, obs: Observation) -> tuple[int, FrontierScores, str, bool] | None:
        assert self.store is not None
        held = self.store.lookup(
            obs.recording_id, obs.stamp_ns, self.cfg.model, self.cfg.prompt_version
        )
        if held is None or held.annotation.scores is None:
            return None
        made = held.annotation.stamp_ns
        fresh = self._held is None or self._held[0] != made
        self._held = (made, held.annotation.scores, held.annotation.reasoning)
        self.model = held.annotation.model
        return (made, held.annotation.scores, held.annotation.reasoning, fresh)

    def at(self, obs: Observation) -> VlmTarget | None:
        """The target held at `obs` (None before the first annotation is usable)."""
        got = self._oracle(obs) if self.source == "oracle" else self._cache(obs)
        if got is None:
            return None
        made, scores, why, fresh = got
        age = max(0, obs.stamp_ns - made) * 1e-9
        return VlmTarget(
            scores=scores,
            map=self._map(self._camera(obs.camera), scores),
            annotated_ns=made,
            age_s=age,
            stale=age > self.cfg.max_age_s,
            fresh=fresh,
            source=self.source,
            model=self.model,
            reasoning=why,
        )


# -- the models ---------------------------------------------------------------------------


def _load_teacher(cfg: ModelsConfig) -> tuple[VanpModel, str]:
    from vilam_viz.models import load_preset, load_teacher

    spec = cfg.teacher
    ckpt = resolve_path(spec.checkpoint)
    preset_path = resolve_path(spec.preset)
    assert preset_path is not None
    preset = load_preset(preset=preset_path)
    if ckpt is None:
        model, report = load_teacher(None, preset.model)
        return model, (
            f"teacher: RANDOM weights ({preset_path.name}, seed {preset.model.seed}) - a stand-in"
        )
    if not ckpt.exists():
        raise ReplayError(f"{ckpt}: teacher checkpoint not found")
    foreign = ckpt.suffix in (".pth", ".pt", ".ckpt")
    model, report = load_teacher(ckpt, preset.model if foreign else None)
    if foreign or report.initialised:  # what a VANP file lacked matters; say it in full
        return model, f"teacher: {report.summary()}"
    epoch = next((x for x in report.loaded if x.startswith("epoch")), "")
    return model, f"teacher: {ckpt} ({report.kind}{', ' + epoch if epoch else ''})"


def _load_student(name: str, teacher: VanpModel, cfg: ModelsConfig) -> tuple[VanpModel, str]:
    from vilam_viz.models import load_teacher, make_student

    spec = cfg.students[name]
    adapters, ckpt = resolve_path(spec.adapters), resolve_path(spec.checkpoint)
    if adapters is not None:
        if not adapters.exists():
            raise ReplayError(f"{adapters}: adapters of student {name!r} not found")
        student = make_student(teacher, adapters=adapters)
        return student.merged(), f"{name}: LoRA adapters {adapters}"
    if ckpt is not None:
        if not ckpt.exists():
            raise ReplayError(f"{ckpt}: checkpoint of student {name!r} not found")
        model, report = load_teacher(ckpt)
        return model, f"{name}: merged checkpoint {report.summary()}"
    # An untrained student's LoRA B matrices are zero, so its merged weights ARE the teacher's;
    # copying the teacher (with the student's history setting) avoids loading peft for nothing.
    model = copy.deepcopy(teacher)
    if spec.use_history is not None:
        model.cfg = model.cfg.model_copy(update={"use_history": spec.use_history})
    history = "current frame only" if not model.cfg.use_history else "with history"
    return model, f"{name}: UNTRAINED stand-in (the teacher's weights, {history})"


def build_attention(
    cfg: ModelsConfig, students: Sequence[str], *, include_teacher: bool = True
) -> tuple[StreamingAttention, dict[str, MapKind], list[str]]:
    """The teacher and the named students in one streaming wrapper (shared ResNet stages run
    once, one backbone pass per frame thanks to the feature cache), which map each provides,
    and a note per model saying what it is.

    `include_teacher=False` (students only; the teacher is still loaded, as their base) leaves
    the teacher out of the stream, so a closed-loop episode of one student runs one model."""
    import torch

    from vilam_viz.models import StreamingAttention

    if cfg.torch_threads is not None:
        torch.set_num_threads(cfg.torch_threads)
    teacher, note = _load_teacher(cfg)
    models: dict[str, VanpModel] = {TEACHER_MAP: teacher}
    kinds: dict[str, MapKind] = {TEACHER_MAP: cfg.teacher.map}
    notes = [note]
    for name in students:
        if name not in cfg.students:
            raise ReplayError(f"no student {name!r} in models.students ({sorted(cfg.students)})")
        models[name], note = _load_student(name, teacher, cfg)
        kinds[name] = cfg.students[name].map
        notes.append(note)
    if not include_teacher and students:
        del models[TEACHER_MAP], kinds[TEACHER_MAP]
    return StreamingAttention(models, use_cache=cfg.use_cache), kinds, notes


def _pick(result: StreamResult, kind: MapKind) -> np.ndarray:
    if kind == "vanp":
        return result.vanp_map
    if kind == "history":
        return result.history_map
    return result.map


# -- the stack ----------------------------------------------------------------------------


@dataclass(frozen=True)
class StepResult:
    """Every map and every plan at one frame, with per-stage latency."""

    maps: dict[str, np.ndarray]  # map key -> float32 (h, w) in [0, 1] at the models' native
    #                               size; 'vlm' is A_vlm resampled to that size
    vlm: VlmTarget | None  # the held VLM target (A_vlm at image size), None when unavailable
    plans: dict[str, PlanResult | None]  # method -> plan (None: its map was unavailable)
    latency_ms: dict[str, float]  # 'models', 'vlm', 'plan/<method>', 'plan', 'step'
    map_size: tuple[int, int] = (0, 0)  # (h, w) of the native maps
    notes: tuple[str, ...] = field(default_factory=tuple)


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
    ) -> MethodStack:
        """Build the stack for `run` methods (default `methods.run`) and any `extra_maps` (e.g.
        the teacher and students shown in the viewer even without a planner).

        `vlm_source` overrides `vlm.source` ('auto' must be resolved by the caller, who knows
        whether the frames carry ground truth: `resolve_vlm_source`). `needed_maps_only` runs
        only the models whose maps the methods use (closed-loop evaluation: a student's episode
        does not run the teacher too).
        """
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
        if students or TEACHER_MAP in keys:
            attention, kinds, notes = build_attention(
                models, students, include_teacher=not needed_maps_only or TEACHER_MAP in keys
            )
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
        planners: dict[str, tuple[DwaPlanner, str | None]] = {}
        built: dict[str, DwaPlanner] = {}
        for m in run:
            spec = methods.specs[m]
            if spec.planner not in built:
                built[spec.planner] = DwaPlanner(methods.planners[spec.planner])
            planners[m] = (built[spec.planner], spec.map)
        return cls(planners, attention=attention, map_kinds=kinds, vlm=provider, notes=notes)

    @property
    def methods(self) -> list[str]:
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

    def reset(self) -> None:
        """Forget image history and the held VLM target (start of a new episode)."""
        if self.attention is not None:
            self.attention.reset()
        if self.vlm is not None:
            self.vlm.reset()

    def step_frame(self, frame: Frame, goal: np.ndarray | None = None) -> StepResult:
        """`step` for a Frame (decodes its image once); `goal` defaults to the recorded one."""
        return self.step(Observation.from_frame(frame, goal))

    def step(self, obs: Observation) -> StepResult:
        """Maps of every model, the VLM target, and a plan per method for one observation."""
        t_start = time.perf_counter()
        lat: dict[str, float] = {}
        maps: dict[str, np.ndarray] = {}
        size = (0, 0)
        if self.attention is not None:
            t0 = time.perf_counter()
            out = self.attention.step(obs.rgb, obs.stamp_ns, obs.recording_id)
            maps = {k: _pick(out[k], kind) for k, kind in self.map_kinds.items()}
            size = next(iter(maps.values())).shape
            lat["models"] = (time.perf_counter() - t0) * 1e3
        target = None
        if self.vlm is not None:
            t0 = time.perf_counter()
            target = self.vlm.at(obs)
            if target is not None:
                if size == (0, 0):
                    f = 48 / max(target.map.shape)
                    size = (round(target.map.shape[0] * f), round(target.map.shape[1] * f))
                maps[VLM_MAP] = target.at((int(size[0]), int(size[1])))
            lat["vlm"] = (time.perf_counter() - t0) * 1e3
        plans: dict[str, PlanResult | None] = {}
        t_plan = time.perf_counter()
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
                        obs.goal, obs.velocity, attention=amap, camera=obs.camera, scan=obs.scan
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
            map_size=(int(size[0]), int(size[1])),
        )


def resolve_vlm_source(
    cfg: VlmTargetConfig, has_ground_truth: bool
) -> Literal["oracle", "cache", "none"]:
    """'auto' -> the cache when annotations are configured, else the oracle on synthetic frames
    (with ground truth), else none."""
    if cfg.source != "auto":
        return cfg.source
    if cfg.annotations is not None:
        return "cache"
    return "oracle" if has_ground_truth else "none"
