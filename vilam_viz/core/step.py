"""The one step both drivers share: observation → maps → plans → the frame's frozen record."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from vilam_viz.core.config import TEACHER_MAP, VLM_MAP
from vilam_viz.core.observation import Observation
from vilam_viz.core.records import FrameResult, MethodFrame
from vilam_viz.core.stack import MethodStack, Perception, StepResult
from vilam_viz.metrics import command_error, pair_key, pairwise_agreement, rollout_frechets
from vilam_viz.metrics.probe import ProbeLabels, scene_labels
from vilam_viz.planning import PlanResult
from vilam_viz.recording.frame import Frame
from vilam_viz.types import Twist2D

__all__ = [
    "HumanFuture",
    "StepSettings",
    "chosen_frechets",
    "method_frame",
    "no_future",
    "probe_labels",
    "step_frame",
]

# Where the human's robot went at the given times after this frame: (len(times), 2) robot frame.
HumanFuture = Callable[[np.ndarray], np.ndarray]


PROBE_SIZE = (120, 160)  # (h, w) of the ground-truth label image the probe averages over


def no_future(times: np.ndarray) -> np.ndarray:
    """No human path (closed loop: the robot drives itself)."""
    return np.zeros((0, 2))


@dataclass(frozen=True)
class StepSettings:
    """What a step compares: agreement pairs, students judged against A_vlm, display times."""

    pairs: tuple[tuple[str, str], ...] = ()
    students: tuple[str, ...] = ()
    min_target_mass: float = 0.0
    display_times: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (M,) s, for display
    probe: bool = False  # the attention probe per map from ground truth (replay; ~3 ms a frame)
    # score the chosen rollouts with the compiled Fréchet DP where numba is installed (the same
    # bits; a long replay, which pays numba's import and first call once)
    compiled_frechet: bool = False

    @classmethod
    def for_stack(
        cls,
        stack: MethodStack,
        pairs: Sequence[tuple[str, str]] = (),
        *,
        min_target_mass: float = 0.0,
        display_times: np.ndarray | None = None,
        probe: bool = False,
        compiled_frechet: bool = False,
    ) -> StepSettings:
        """Settings for `stack`'s maps (students are its map keys other than teacher and VLM)."""
        students = tuple(k for k in stack.map_keys if k not in (TEACHER_MAP, VLM_MAP))
        times = np.zeros(0) if display_times is None else np.asarray(display_times)
        return cls(tuple(pairs), students, min_target_mass, times, probe, compiled_frechet)


def method_frame(plan: PlanResult, human: Twist2D | None, future: HumanFuture) -> MethodFrame:
    """One method's record at a frame: command, chosen rollout, cost terms, error to the human."""
    return _method_frame(plan, human, chosen_frechets({"": plan}, future).get(""))


def chosen_frechets(
    plans: Mapping[str, PlanResult | None], future: HumanFuture, compiled: bool = False
) -> dict[str, float]:
    """`rollout_frechet` of each plan's chosen rollout (those with one), the plans of one
    horizon against their human path in one batched DP (`compiled`: numba's where installed);
    NaN without a human path."""
    groups: dict[bytes, list[str]] = {}
    for m, plan in plans.items():
        if plan is not None and plan.chosen >= 0:
            groups.setdefault(plan.times.tobytes(), []).append(m)
    out: dict[str, float] = {}
    for names in groups.values():
        first = plans[names[0]]
        assert first is not None
        human_xy = future(first.times)
        if not len(human_xy):
            out.update(dict.fromkeys(names, float("nan")))
            continue
        rollouts = []
        for m in names:
            p = plans[m]
            assert p is not None
            rollouts.append(p.trajectories[p.chosen])
        out.update(zip(names, rollout_frechets(rollouts, human_xy, compiled), strict=True))
    return out


def _method_frame(plan: PlanResult, human: Twist2D | None, f: float | None) -> MethodFrame:
    """`method_frame` with the chosen rollout's Fréchet `f` already computed (None: no choice)."""
    ok = plan.chosen >= 0
    terms = {k: float(plan.costs[k][plan.chosen]) for k in plan.weights} if ok else {}
    if ok:
        terms["total"] = float(plan.total[plan.chosen])
    dv = dw = None
    if human is not None:
        dv, dw = command_error(plan.command, human)
    fr = None if f is None or not np.isfinite(f) else float(f)
    return MethodFrame(
        command=plan.command,
        chosen=plan.chosen,
        rollout=plan.trajectories[plan.chosen] if ok else None,
        times=plan.times,
        terms=terms,
        admissible=float(np.mean(plan.admissible)) if len(plan.admissible) else 0.0,
        dv=dv,
        dw=dw,
        frechet=fr,
    )


def probe_labels(
    frame: Frame,
    obs: Observation,
    settings: StepSettings,
    map_shape: tuple[int, int] | None = None,
) -> ProbeLabels | None:
    """The ground-truth labels the attention probe averages over (None: no probe here), with
    the class weights for maps of `map_shape` computed now (else when first needed)."""
    if not settings.probe or frame.ground_truth is None:
        return None
    labels = ProbeLabels(scene_labels(frame.ground_truth, obs.camera, PROBE_SIZE))
    if map_shape is not None and map_shape[0] > 0 and map_shape[1] > 0:
        labels.weights(map_shape)
    return labels


def step_frame(
    stack: MethodStack,
    obs: Observation,
    frame: Frame,
    settings: StepSettings,
    *,
    time_s: float,
    goal_source: str,
    human: Twist2D | None = None,
    future: HumanFuture = no_future,
    latency_ms: Mapping[str, float] | None = None,
    applied: Twist2D | None = None,
    perception: Perception | None = None,
    labels: ProbeLabels | None = None,
) -> FrameResult:
    """Maps and plans for `obs`, then each method's record and the frame's metric columns.

    `perception` (from `stack.perceive_many`, computed ahead) and `labels` (`probe_labels`) are
    used instead of computing them here; the record is the same either way."""
    t_start = time.perf_counter()
    if perception is None:
        step = stack.step(obs)
        ahead_ms = 0.0
    else:
        step = stack.plan(obs, perception)
        ahead_ms = sum(perception.latency_ms.values())
    t_metrics = time.perf_counter()
    cached_future = _once_per_times(future)
    methods: dict[str, MethodFrame | None] = {}
    cols: dict[str, float | None] = {}
    frechets = chosen_frechets(step.plans, cached_future, settings.compiled_frechet)
    for m, plan in step.plans.items():
        mf = None if plan is None else _method_frame(plan, human, frechets.get(m))
        methods[m] = mf
        if mf is not None:
            cols.update(_method_columns(m, mf))
    cols.update(_map_columns(step, settings))
    if labels is None and step.maps:
        labels = probe_labels(frame, obs, settings)
    if labels is not None and step.maps:
        cols.update(_probe_columns(step, labels))
    human_future = cached_future(settings.display_times)
    cols.update({f"latency/{k}": v for k, v in step.latency_ms.items()})
    cols.update({f"latency/{k}": v for k, v in (latency_ms or {}).items()})
    cols["latency/metrics"] = (time.perf_counter() - t_metrics) * 1e3
    events = tuple(
        ("all_inadmissible", f"{m}: no admissible candidate; {p.reason}")
        for m, p in step.plans.items()
        if p is not None and p.chosen < 0
    )
    frame_ms = (time.perf_counter() - t_start) * 1e3 + ahead_ms
    frame_ms += (latency_ms or {}).get("decode", 0.0)
    cols["latency/frame"] = frame_ms
    return FrameResult(
        index=frame.index,
        stamp_ns=frame.stamp_ns,
        time_s=time_s,
        frame=frame,
        camera=obs.camera,
        pose=frame.pose,
        human=human,
        human_future=human_future,
        human_future_times=settings.display_times[: len(human_future)],
        goal=obs.goal,
        goal_source=goal_source,
        step=step,
        methods=methods,
        columns=cols,
        events=events,
        applied=applied,
    )


def _once_per_times(future: HumanFuture) -> HumanFuture:
    """`future`, asked once per distinct array of times (the methods share horizons)."""
    futures: dict[bytes, np.ndarray] = {}

    def cached_future(times: np.ndarray) -> np.ndarray:
        key = times.tobytes()
        if key not in futures:
            futures[key] = future(times)
        return futures[key]

    return cached_future


def _method_columns(m: str, mf: MethodFrame) -> dict[str, float | None]:
    """A method's metric columns: |Δv|, |Δω|, their sum, Fréchet, admissible, each cost term."""
    cols: dict[str, float | None] = {
        f"{m}/dv": mf.dv,
        f"{m}/dw": mf.dw,
        f"{m}/cmd_error": None if mf.dv is None or mf.dw is None else mf.dv + mf.dw,
        f"{m}/frechet": mf.frechet,
        f"{m}/admissible": mf.admissible,
    }
    for term, cost in mf.terms.items():
        cols[f"{m}/cost/{term}"] = cost
    return cols


def _map_columns(step: StepResult, settings: StepSettings) -> dict[str, float | None]:
    """The maps' agreement columns, each student's share of the VLM target it missed (None
    when the target is too faint to miss) and the VLM answer's age."""
    cols: dict[str, float | None] = {}
    for key, value in pairwise_agreement(step.maps, list(settings.pairs)).items():
        cols[f"agreement/{key}"] = value
    vlm_native = step.maps.get(VLM_MAP)
    target_ok = vlm_native is not None and float(np.max(vlm_native)) >= settings.min_target_mass
    for s in settings.students:
        missed = cols.get(f"agreement/{pair_key(s, VLM_MAP)}/missed")
        cols[f"{s}/missed_vlm"] = missed if target_ok else None
    if step.vlm is not None:
        cols["vlm/age_s"] = step.vlm.age_s
    return cols


def _probe_columns(step: StepResult, labels: ProbeLabels) -> dict[str, float | None]:
    """Whether each map marks people and curbs/obstacles at all (metrics.probe; None where the
    class is not in view)."""
    cols: dict[str, float | None] = {}
    for name, a in step.maps.items():
        if a is None:
            continue
        for cls_name, v in labels.probe(a).as_dict().items():
            cols[f"probe/{name}/{cls_name}"] = v if np.isfinite(v) else None
    return cols
