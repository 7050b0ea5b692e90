"""The closed-loop driver: a `SimEnv` stepped by one method's plans through `step.step_frame`."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from vilam_viz.core.observation import Observation, recorded_goal
from vilam_viz.core.records import END_FAILED, END_GOAL, FrameResult, RunInfo
from vilam_viz.core.sinks import ResultSink
from vilam_viz.core.stack import MethodStack, Perception
from vilam_viz.core.step import StepSettings, step_frame
from vilam_viz.errors import ReplayError
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.types import Twist2D

if TYPE_CHECKING:
    from vilam_viz.camera import CameraModel
    from vilam_viz.models import StreamResult
    from vilam_viz.recording.frame import Frame
    from vilam_viz.sim.env import SimEnv, StepInfo

__all__ = [
    "ClosedLoopEpisode",
    "ClosedLoopRun",
    "perceive_together",
    "run_closed_loop",
]


# The models' maps are the only input that needs pixels; the oracle reads ground truth.
_EMPTY_RGB = np.zeros((0, 0, 3), dtype=np.uint8)


@dataclass(frozen=True)
class ClosedLoopRun:
    """How a closed-loop run went: steps, plans, latency sums, ground truth per step, the end."""

    steps: int
    plans: int
    no_plan_steps: int
    latency_sum_ms: dict[str, float]  # stack stage -> sum over plans
    ground_truth: list[GroundTruth]  # one per state, the reset's first
    info: StepInfo  # why the simulator ended the episode
    loop_s: float  # wall time of the loop alone


def _state_record(
    k: int, frame: Frame, camera: CameraModel, t0_ns: int, **extra: Any
) -> FrameResult:
    """The record of a state without a plan (held command, or the end), `extra` fields set."""
    return FrameResult(
        index=k,
        stamp_ns=frame.stamp_ns,
        time_s=(frame.stamp_ns - t0_ns) * 1e-9,
        frame=frame,
        camera=camera,
        pose=frame.pose,
        human=None,
        human_future=np.zeros((0, 2)),
        human_future_times=np.zeros(0),
        goal=np.zeros(2),
        goal_source="recorded",
        step=None,
        methods={},
        columns=extra.pop("columns", {}),
        **extra,
    )


def _end_record(
    k: int, frame: Frame, camera: CameraModel, info: StepInfo, method: str, t0_ns: int
) -> FrameResult:
    kind = END_GOAL if info.goal_reached else END_FAILED
    text = f"{method}: episode ended: {info.outcome} at t = {info.t:.1f} s"
    return _state_record(
        k,
        frame,
        camera,
        t0_ns,
        columns={"person_clearance": info.min_person_distance},
        events=((kind, text),),
    )


class ClosedLoopEpisode:
    """One closed-loop episode as a state machine, so several can be stepped together
    (lockstep): `pending()` is the observation this step plans on (None: the command is held),
    `advance(perception)` plans (on `perception` when the caller computed it, else through the
    stack) and steps the world; `result()` once `done`."""

    def __init__(
        self,
        env: SimEnv,
        stack: MethodStack,
        method: str,
        settings: StepSettings,
        *,
        every_n: int = 1,
        recording_id: str = "",
        sink: ResultSink | None = None,
        info: RunInfo | None = None,
        shared_models: bool = False,
    ) -> None:
        # `shared_models`: the stack's models serve other episodes too, so a reset forgets only
        # this episode's image history
        if sink is not None:
            if info is None:
                raise ReplayError("a closed-loop sink needs the run's info")
            sink.open(info)
        self.env, self.stack, self.method, self.settings = env, stack, method, settings
        self.every_n, self.recording_id, self.sink = every_n, recording_id, sink
        self.frame = env.reset()
        stack.reset(recording_id if shared_models else None)
        self._t_loop = time.perf_counter()
        self._stop = Twist2D(0.0, 0.0)
        self._cmd = self._stop
        self.ground_truth: list[GroundTruth] = [self.frame.ground_truth]  # type: ignore[list-item]
        self.latency_sum_ms: dict[str, float] = {}
        self.plans = self.no_plan = 0
        self.k = 0
        self.done = False
        self.end: StepInfo | None = None
        self._t0_ns = self.frame.stamp_ns
        self._loop_s = 0.0

    def pending(self) -> Observation | None:
        """The observation this step plans on, or None when it holds the last command."""
        if self.done or self.k % self.every_n != 0:
            return None
        frame = self.frame
        goal = recorded_goal(frame)
        assert goal is not None
        return Observation(
            stamp_ns=frame.stamp_ns,
            rgb=frame.image.rgb() if self.stack.needs_image else _EMPTY_RGB,
            camera=self.env.camera,
            goal=goal,
            velocity=frame.velocity or self._stop,
            scan=frame.scan,
            ground_truth=frame.ground_truth,
            recording_id=self.recording_id,
        )

    def advance(self, obs: Observation | None = None, perception: Perception | None = None) -> None:
        """Plan on `obs` (this step's `pending()`, made here when None) if this step plans, then
        apply the command for one step; write the state (and at the end the end record)."""
        if self.done:
            raise ReplayError("advance() after the episode ended")
        frame, env = self.frame, self.env
        result: FrameResult | None = None
        if obs is None:
            obs = self.pending()
        if obs is not None:
            result = step_frame(
                self.stack,
                obs,
                frame,
                self.settings,
                time_s=(frame.stamp_ns - self._t0_ns) * 1e-9,
                goal_source="recorded",
                perception=perception,
            )
            assert result.step is not None
            plan = result.step.plans[self.method]
            self.plans += 1
            for key, v in result.step.latency_ms.items():
                self.latency_sum_ms[key] = self.latency_sum_ms.get(key, 0.0) + v
            if plan is None:
                self.no_plan += 1
            self._cmd = plan.command if plan is not None else self._stop
        if self.sink is not None:
            self.sink.write(_held(result, self.k, frame, self._cmd, env, self._t0_ns))
        self.frame, done, self.end = env.step(self._cmd)
        self.ground_truth.append(self.frame.ground_truth)  # type: ignore[arg-type]
        self.k += 1
        if done:
            assert self.end is not None
            if self.sink is not None:
                self.sink.write(
                    _end_record(self.k, self.frame, env.camera, self.end, self.method, self._t0_ns)
                )
            self.done = True
            self._loop_s = time.perf_counter() - self._t_loop

    def fail(self) -> None:
        """Close the sink as failed (an exception ended the episode)."""
        if self.sink is not None:
            self.sink.close("failed", None)

    def result(self) -> ClosedLoopRun:
        """How the finished episode went."""
        if not self.done or self.end is None:
            raise ReplayError("result() before the episode ended")
        return ClosedLoopRun(
            steps=self.k,
            plans=self.plans,
            no_plan_steps=self.no_plan,
            latency_sum_ms=self.latency_sum_ms,
            ground_truth=self.ground_truth,
            info=self.end,
            loop_s=self._loop_s,
        )


def run_closed_loop(episode: ClosedLoopEpisode) -> ClosedLoopRun:
    """Drive `episode` (its method's plan every `every_n` steps, held between) until it ends;
    every state goes to its sink (opened here; closed by the caller once judged, here on an
    exception)."""
    try:
        while not episode.done:
            episode.advance()
    except BaseException:
        episode.fail()
        raise
    return episode.result()


def perceive_together(
    pending: Sequence[tuple[MethodStack, Observation]], batch_size: int
) -> list[Perception]:
    """The perceptions of several episodes' observations whose stacks share one set of models,
    from one batched model call padded to `batch_size` rows (`StreamingAttention.step_streams`);
    each one's models latency is its share of the call."""
    if not pending:
        return []
    attention = pending[0][0].attention
    if any(stack.attention is not attention for stack, _ in pending):
        raise ReplayError("perceive_together: the stacks do not share their models")
    outs: list[dict[str, StreamResult] | None] = [None] * len(pending)
    model_ms = 0.0
    if attention is not None:
        t0 = time.perf_counter()
        outs = list(
            attention.step_streams(
                [o.rgb for _, o in pending],
                [o.stamp_ns for _, o in pending],
                [o.recording_id for _, o in pending],
                batch_size=batch_size,
            )
        )
        model_ms = (time.perf_counter() - t0) * 1e3 / len(pending)
    return [
        stack.perception_from(obs, out, model_ms)
        for (stack, obs), out in zip(pending, outs, strict=True)
    ]


def _held(
    result: FrameResult | None, k: int, frame: Frame, cmd: Twist2D, env: SimEnv, t0_ns: int
) -> FrameResult:
    """The record of state `k`: the step's (with the command applied), or one holding `cmd`."""
    if result is not None:
        return dataclasses.replace(result, index=k, applied=cmd)
    return _state_record(k, frame, env.camera, t0_ns, applied=cmd)
