"""The closed-loop driver: a `SimEnv` stepped by one method's plans through `step.step_frame`."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from vilam_viz.core.observation import Observation, recorded_goal
from vilam_viz.core.records import END_FAILED, END_GOAL, FrameResult, RunInfo
from vilam_viz.core.sinks import ResultSink
from vilam_viz.core.stack import MethodStack
from vilam_viz.core.step import StepSettings, step_frame
from vilam_viz.errors import ReplayError
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.types import Twist2D

if TYPE_CHECKING:
    from vilam_viz.camera import CameraModel
    from vilam_viz.recording.frame import Frame
    from vilam_viz.sim.env import SimEnv, StepInfo

__all__ = ["ClosedLoopRun", "run_closed_loop"]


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


def run_closed_loop(
    env: SimEnv,
    stack: MethodStack,
    method: str,
    settings: StepSettings,
    *,
    every_n: int = 1,
    recording_id: str = "",
    sink: ResultSink | None = None,
    info: RunInfo | None = None,
) -> ClosedLoopRun:
    """Drive `env` with `method`'s plan every `every_n` steps (held between) until it ends; every
    state goes to `sink` (opened here; closed by the caller once judged, here on an exception)."""
    if sink is not None:
        if info is None:
            raise ReplayError("a closed-loop sink needs the run's info")
        sink.open(info)
    frame = env.reset()
    stack.reset()
    t_loop = time.perf_counter()
    stop = Twist2D(0.0, 0.0)
    cmd = stop
    gts: list[GroundTruth] = [frame.ground_truth]  # type: ignore[list-item]
    lat_sum: dict[str, float] = {}
    n_plans = no_plan = 0
    k = 0
    done = False
    end: StepInfo | None = None
    t0_ns = frame.stamp_ns
    try:
        while not done:
            result: FrameResult | None = None
            if k % every_n == 0:
                goal = recorded_goal(frame)
                assert goal is not None
                obs = Observation(
                    stamp_ns=frame.stamp_ns,
                    rgb=frame.image.rgb() if stack.needs_image else _EMPTY_RGB,
                    camera=env.camera,
                    goal=goal,
                    velocity=frame.velocity or stop,
                    scan=frame.scan,
                    ground_truth=frame.ground_truth,
                    recording_id=recording_id,
                )
                result = step_frame(
                    stack,
                    obs,
                    frame,
                    settings,
                    time_s=(frame.stamp_ns - t0_ns) * 1e-9,
                    goal_source="recorded",
                )
                assert result.step is not None
                plan = result.step.plans[method]
                n_plans += 1
                for key, v in result.step.latency_ms.items():
                    lat_sum[key] = lat_sum.get(key, 0.0) + v
                if plan is None:
                    no_plan += 1
                cmd = plan.command if plan is not None else stop
            if sink is not None:
                sink.write(_held(result, k, frame, cmd, env, t0_ns))
            frame, done, end = env.step(cmd)
            gts.append(frame.ground_truth)  # type: ignore[arg-type]
            k += 1
        assert end is not None
        if sink is not None:
            sink.write(_end_record(k, frame, env.camera, end, method, t0_ns))
    except BaseException:
        if sink is not None:
            sink.close("failed", None)
        raise
    return ClosedLoopRun(
        steps=k,
        plans=n_plans,
        no_plan_steps=no_plan,
        latency_sum_ms=lat_sum,
        ground_truth=gts,
        info=end,
        loop_s=time.perf_counter() - t_loop,
    )


def _held(
    result: FrameResult | None, k: int, frame: Frame, cmd: Twist2D, env: SimEnv, t0_ns: int
) -> FrameResult:
    """The record of state `k`: the step's (with the command applied), or one holding `cmd`."""
    if result is not None:
        return dataclasses.replace(result, index=k, applied=cmd)
    return _state_record(k, frame, env.camera, t0_ns, applied=cmd)
