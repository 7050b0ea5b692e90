"""The closed-loop part of `RerunSink`: one file per episode (`rrd/s<N>_t<K>_<method>.rrd`) under
`/runs/<method>/`, a trial's methods on one timeline (`trial_blueprint` lays them out)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from vilam_viz.config import atomic_target
from vilam_viz.core.records import (
    END_FAILED,
    END_GOAL,
    FrameResult,
    RunInfo,
    RunStatus,
    RunSummary,
)
from vilam_viz.figures.style import method_label
from vilam_viz.groundtruth import ObstacleGT
from vilam_viz.replay.describe import human_command_label
from vilam_viz.viz.blueprint import build_blueprint
from vilam_viz.viz.contents import CameraPanel, RunContents
from vilam_viz.viz.log_text import log_bookmark, log_summary
from vilam_viz.viz.log_world import log_goal, log_obstacles, log_polyline_3d
from vilam_viz.viz.rerun_sink import LATENCY_STAGES, DrawOptions, RerunSink, Variant, cost_terms
from vilam_viz.viz.sink import APPLICATION_ID

if TYPE_CHECKING:
    from vilam_viz.robot import RobotConfig

__all__ = [
    "EpisodePart",
    "EpisodeRrdConfig",
    "trial_blueprint",
    "trial_recording_id",
]

# One camera panel per method: its map (if any) and its planner's candidates, under generic
# entity names so a blueprint for several methods (`/runs/<method>/...`) needs one panel kind.
MAP_ENTITY = "map"
PLAN_ENTITY = "planner"
TRAIL_COLOR = (40, 200, 90, 255)


class EpisodeRrdConfig(Protocol):
    """What an episode's file holds (`evaluate.config.EvalRerunConfig`)."""

    image_every: int
    image_scale: float
    jpeg_quality: int
    max_candidates: int
    candidate_points: int
    scan_points: int
    trail_every: int
    map_display_side: int
    candidates_reach_m: float | None


def trial_recording_id(trial_id: str) -> str:
    """The recording id every episode of a trial shares (`eval-s<N>-t<K>`)."""
    return f"eval-{trial_id.replace('_', '-')}"


def _contents(
    methods: Sequence[str], images: bool, center: tuple[float, float], height: float
) -> RunContents:
    return RunContents(
        panels=[CameraPanel(MAP_ENTITY, PLAN_ENTITY, "map · candidates")] if images else [],
        methods=[PLAN_ENTITY],
        has_human=True,
        cost_terms=cost_terms(),
        agreement_pairs=(),
        agreement_measures=(),
        error_metrics=("distance_to_goal", "person_clearance"),
        latency_stages=LATENCY_STAGES,
        has_world=True,
        variants=list(methods),
        world_center=center,
        world_height=height,
        human_label=human_command_label("expert"),  # the closed loop's reference is the expert
    )


def _eye(start: Sequence[float], goal: Sequence[float]) -> tuple[tuple[float, float], float]:
    c = ((float(start[0]) + float(goal[0])) / 2, (float(start[1]) + float(goal[1])) / 2)
    extent = math.hypot(float(goal[0]) - float(start[0]), float(goal[1]) - float(start[1]))
    return c, max(12.0, 1.3 * extent + 6.0)


def trial_blueprint(
    methods: Sequence[str], start: Sequence[float], goal: Sequence[float], path: Path
) -> Path:
    """`rrd/s<N>_t<K>.rbl`: a layout with every method of a trial (open it with the .rrd files)."""
    c, h = _eye(start, goal)
    bp = build_blueprint(_contents(methods, True, c, h))
    with atomic_target(Path(path)) as tmp:
        bp.save(APPLICATION_ID, str(tmp))
    return path


class EpisodePart:
    """What only an episode logs: the static scene and expert path, the applied and executed
    commands, the distance to the goal, why the episode ended, a table of its metrics."""

    def __init__(
        self,
        cfg: EpisodeRrdConfig,
        *,
        episode_id: str,
        trial_id: str,
        method: str,
        map_key: str | None,
        robot: RobotConfig,
        expert_xy: np.ndarray,
        goal: tuple[float, float],
        obstacles: Sequence[ObstacleGT],
        images: bool,
    ) -> None:
        self.episode_id = episode_id
        self.trial_id = trial_id
        self.method = method
        self.images = images
        self.robot_size = (robot.length, robot.width)
        self.expert_xy = np.asarray(expert_xy, dtype=np.float64).reshape(-1, 2)
        self.goal = goal
        self.obstacles = list(obstacles)
        self.options = DrawOptions(
            images=images,
            image="jpeg",
            image_every=cfg.image_every,
            image_scale=cfg.image_scale,
            jpeg_quality=cfg.jpeg_quality,
            map_display_side=cfg.map_display_side,
            upsample_maps=True,
            max_candidates=cfg.max_candidates,
            world_max_candidates=cfg.max_candidates,
            world_candidates_method=PLAN_ENTITY,
            candidate_points=cfg.candidate_points,
            candidates_reach_m=cfg.candidates_reach_m,
            scan_points=cfg.scan_points,
            commands="applied",
            cost_terms="computed",
            human_future=False,
            trail=method,
            trail_every=cfg.trail_every,
            trail_color=TRAIL_COLOR,
            series_every=1 << 30,  # sent once, at the end
        )
        subs = {PLAN_ENTITY: method} | ({} if map_key is None else {MAP_ENTITY: map_key})
        self.variants = [Variant(method, subs, () if map_key else (MAP_ENTITY,))]
        start = self.expert_xy[0] if len(self.expert_xy) else (0.0, 0.0)
        self._center, self._height = _eye(start, goal)

    def recording(self, info: RunInfo) -> tuple[str, str]:
        """The trial's shared recording id; the episode's name."""
        return (
            trial_recording_id(self.trial_id),
            f"evaluate {self.episode_id} (simulated; expert = stand-in for the human)",
        )

    def contents(self, info: RunInfo, final: RerunSink | None) -> RunContents:
        """One method's camera panel, plots and top-down view, the eye on start and goal."""
        return _contents([self.method], self.images, self._center, self._height)

    def open(self, sink: RerunSink) -> None:
        """The static scene: obstacles, goal, the expert's path; a first summary."""
        rec, p = sink.rec, self.variants[0].paths
        log_obstacles(rec, p.obstacles, self.obstacles)
        log_goal(rec, p.goal, self.goal, static=True)
        log_polyline_3d(rec, p.world_path("human"), self.expert_xy, static=True)
        log_summary(rec, p.summary, f"# {self.episode_id}\n\nrunning…\n")

    def write(self, sink: RerunSink, r: FrameResult) -> None:
        """A state's applied command (or why the episode ended, on the last)."""
        assert sink.series is not None
        rec, p, series = sink.rec, self.variants[0].paths, sink.series
        ends = [(kind, text) for kind, text in r.events if kind in (END_GOAL, END_FAILED)]
        if ends:
            series.add(
                p.plot_error(PLAN_ENTITY, "person_clearance"), r.columns.get("person_clearance")
            )
            level = "INFO" if ends[0][0] == END_GOAL else "ERROR"
            log_bookmark(rec, p.bookmarks, ends[0][1], level=level)
            sink.log_trail()
            return
        assert r.applied is not None
        if r.step is not None:
            plan = r.step.plans.get(self.method)
            if plan is None:
                log_bookmark(rec, p.bookmarks, f"{self.method}: no map yet, stopping")
            elif not plan.ok:
                log_bookmark(rec, p.bookmarks, f"{self.method}: no admissible candidate")
        series.add(p.plot_v(PLAN_ENTITY), r.applied.v)
        series.add(p.plot_w(PLAN_ENTITY), r.applied.w)
        frame = r.frame
        if frame.velocity is not None:
            series.add(p.plot_v("executed"), frame.velocity.v)
            series.add(p.plot_w("executed"), frame.velocity.w)
        gt = frame.ground_truth
        if gt is not None and gt.goal is not None:
            series.add(
                p.plot_error(PLAN_ENTITY, "distance_to_goal"),
                math.hypot(gt.goal[0] - gt.robot[0], gt.goal[1] - gt.robot[1]),
            )

    def close(self, sink: RerunSink, status: RunStatus, summary: RunSummary | None) -> RunStatus:
        """The episode's metrics as a table; the file is complete or failed."""
        lines = [f"# {self.episode_id}: {method_label(self.method)}", ""]
        if summary is not None and "episode" in summary.summary:
            d: dict[str, Any] = dict(summary.summary["episode"])
            lines += ["| metric | value |", "|---|---:|"]
            for key, v in d.items():
                lines.append(f"| {key} | {v if not isinstance(v, float) else f'{v:.3f}'} |")
        lines += [
            "",
            "Simulated episode (synthetic world). The 'human' path is the simulator's expert "
            "driver, a stand-in for a teleoperator; vlm_online's map is the ground-truth "
            "oracle, a stand-in for an online VLM (CoNVOI).",
        ]
        log_summary(sink.rec, self.variants[0].paths.summary, "\n".join(lines) + "\n")
        return "complete" if status == "complete" else "failed"
