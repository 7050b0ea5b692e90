"""The closed-loop `.rrd` sink: one file per episode (`rrd/s<N>_t<K>_<method>.rrd`) under
`/runs/<method>/`, a trial's methods on one timeline (`trial_blueprint` lays them out)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from vilam_viz.config import atomic_target
from vilam_viz.figures.style import method_label
from vilam_viz.geometry import Size
from vilam_viz.groundtruth import ObstacleGT
from vilam_viz.replay.closed_loop import END_FAILED, END_GOAL
from vilam_viz.replay.config import VLM_MAP
from vilam_viz.replay.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.viz.blueprint import build_blueprint
from vilam_viz.viz.inputs import CameraPanel, RunContents
from vilam_viz.viz.log_camera import log_attention_overlay, log_camera_image, log_candidates_2d
from vilam_viz.viz.log_plots import log_series_styles
from vilam_viz.viz.log_text import log_bookmark, log_summary
from vilam_viz.viz.log_world import (
    PathTrail,
    log_candidates_3d,
    log_goal,
    log_obstacles,
    log_people,
    log_polyline_3d,
    log_robot_body,
    log_robot_pose,
    log_scan,
    log_world_axes,
)
from vilam_viz.viz.paths import EntityPaths
from vilam_viz.viz.rerun_sink import (
    COST_TERMS,
    LATENCY_STAGES,
    ScalarColumns,
    display_map,
    log_image_scale,
    scaled_jpeg,
    thin_plan,
)
from vilam_viz.viz.sink import APPLICATION_ID, RrdSink

if TYPE_CHECKING:
    from vilam_viz.camera import CameraModel
    from vilam_viz.recording.frame import Frame
    from vilam_viz.robot import RobotConfig

__all__ = ["EpisodeRrd", "EpisodeRrdConfig", "trial_blueprint", "trial_recording_id"]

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
        cost_terms=COST_TERMS,
        agreement_pairs=(),
        agreement_measures=(),
        error_metrics=("distance_to_goal", "person_clearance"),
        latency_stages=LATENCY_STAGES,
        has_world=True,
        variants=list(methods),
        world_center=center,
        world_height=height,
    )


def trial_blueprint(
    methods: Sequence[str], start: Sequence[float], goal: Sequence[float], path: Path
) -> Path:
    """`rrd/s<N>_t<K>.rbl`: a layout with every method of a trial (open it with the .rrd files)."""
    c, h = _eye(start, goal)
    bp = build_blueprint(_contents(methods, True, c, h))
    with atomic_target(Path(path)) as tmp:
        bp.save(APPLICATION_ID, str(tmp))
    return path


def _eye(start: Sequence[float], goal: Sequence[float]) -> tuple[tuple[float, float], float]:
    c = ((float(start[0]) + float(goal[0])) / 2, (float(start[1]) + float(goal[1])) / 2)
    extent = math.hypot(float(goal[0]) - float(start[0]), float(goal[1]) - float(start[1]))
    return c, max(12.0, 1.3 * extent + 6.0)


class EpisodeRrd:
    """Logs one episode's records: world (obstacles, people, robot, paths, scan, candidates),
    camera (image, the method's map, projected candidates), plots (commands, costs, latency)."""

    def __init__(
        self,
        path: Path,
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
        camera: CameraModel,
        images: bool,
    ) -> None:
        self.path = Path(path)
        self.cfg = cfg
        self.episode_id = episode_id
        self.trial_id = trial_id
        self.method = method
        self.map_key = map_key
        self.robot = robot
        self.expert_xy = np.asarray(expert_xy, dtype=np.float64).reshape(-1, 2)
        self.goal = goal
        self.obstacles = list(obstacles)
        self.images = images
        self.paths = EntityPaths.for_variant(method)
        self.trail = PathTrail(0.1)
        self.sink: RrdSink | None = None
        self.series: ScalarColumns | None = None
        self._size = Size(width=camera.width, height=camera.height)
        start = self.expert_xy[0] if len(self.expert_xy) else (0.0, 0.0)
        self._center, self._height = _eye(start, goal)

    def open(self, info: RunInfo | None = None) -> None:
        """Start the file: world, static expert path and goal, plot styles."""
        contents = _contents([self.method], self.images, self._center, self._height)
        self.sink = RrdSink(
            self.path,
            recording_id=trial_recording_id(self.trial_id),
            recording_name=f"evaluate {self.episode_id} (simulated; expert = stand-in for the "
            "human)",
            blueprint=build_blueprint(contents),
        )
        self.sink.open()
        rec, p = self.sink.rec, self.paths
        self.series = ScalarColumns(rec, every=1 << 30)  # sent once, at the end
        log_world_axes(rec)
        log_robot_body(rec, p.robot_body, self.robot.length, self.robot.width)
        log_series_styles(rec, p, contents)
        log_obstacles(rec, p.obstacles, self.obstacles)
        log_goal(rec, p.goal, self.goal, static=True)
        log_polyline_3d(rec, p.world_path("human"), self.expert_xy, static=True)
        if self.images and self.cfg.image_scale != 1.0:
            log_image_scale(rec, p.camera_image, self.cfg.image_scale)
        log_summary(rec, p.summary, f"# {self.episode_id}\n\nrunning…\n")

    def logs_image(self, k: int) -> bool:
        """Whether state `k` logs the camera image and map (every `image_every` steps)."""
        return self.images and k % self.cfg.image_every == 0

    def _world(self, k: int, frame: Frame) -> None:
        assert self.sink is not None and self.series is not None
        rec, p = self.sink.rec, self.paths
        self.sink.set_time(k, frame.stamp_ns)
        self.series.time(k, frame.stamp_ns)
        if frame.pose is not None:
            log_robot_pose(rec, p.robot, frame.pose)
            self.trail.add(frame.pose.x, frame.pose.y)
            if k % self.cfg.trail_every == 0:
                log_polyline_3d(
                    rec, p.world_path(self.method), self.trail.points, color=TRAIL_COLOR
                )
        gt = frame.ground_truth
        if gt is not None:
            log_people(rec, p.people, gt.people)
        if frame.scan is not None:
            log_scan(rec, p.scan, frame.scan.points(), max_points=self.cfg.scan_points)

    def write(self, r: FrameResult) -> None:
        """Log one closed-loop state (`step_frame`'s record, or the held command between plans)."""
        ends = [(kind, text) for kind, text in r.events if kind in (END_GOAL, END_FAILED)]
        if ends:
            self._final(r, ends[0])
        else:
            self._state(r)

    def _state(self, r: FrameResult) -> None:
        assert self.sink is not None and self.series is not None and r.applied is not None
        rec, p, c, series = self.sink.rec, self.paths, self.cfg, self.series
        k, frame, step = r.index, r.frame, r.step
        self._world(k, frame)
        if step is not None:
            plan = step.plans.get(self.method)
            cand = None if plan is None else thin_plan(plan, c.max_candidates)
            log_candidates_3d(rec, p.world_plan(PLAN_ENTITY), cand, max_points=c.candidate_points)
            if self.logs_image(k):
                rgb = frame.image.rgb()
                log_camera_image(
                    rec, p.camera_image, scaled_jpeg(rgb, c.image_scale, c.jpeg_quality)
                )
                if self.map_key is not None:
                    amap, stale = None, False
                    if self.map_key == VLM_MAP and step.vlm is not None:
                        amap, stale = step.vlm.map, step.vlm.stale
                    elif self.map_key != VLM_MAP:
                        amap = display_map(
                            step.maps.get(self.map_key), self._size, c.map_display_side
                        )
                    log_attention_overlay(
                        rec,
                        p.attention(MAP_ENTITY),
                        amap,
                        self._size,
                        stale=stale,
                        max_side=c.map_display_side,
                    )
                log_candidates_2d(
                    rec, p.camera_plan(PLAN_ENTITY), cand, max_points=c.candidate_points
                )
            if plan is None:
                log_bookmark(rec, p.bookmarks, f"{self.method}: no map yet, stopping")
            elif not plan.ok:
                log_bookmark(rec, p.bookmarks, f"{self.method}: no admissible candidate")
            if plan is not None and plan.ok:
                for term in COST_TERMS:
                    arr = plan.total if term == "total" else plan.costs.get(term)
                    if arr is not None:
                        series.add(p.plot_cost(PLAN_ENTITY, term), float(arr[plan.chosen]))
            for stage in LATENCY_STAGES:
                series.add(p.plot_latency(stage), r.columns.get(f"latency/{stage}"))
        series.add(p.plot_v(PLAN_ENTITY), r.applied.v)
        series.add(p.plot_w(PLAN_ENTITY), r.applied.w)
        if frame.velocity is not None:
            series.add(p.plot_v("executed"), frame.velocity.v)
            series.add(p.plot_w("executed"), frame.velocity.w)
        gt = frame.ground_truth
        if gt is not None and gt.goal is not None:
            series.add(
                p.plot_error(PLAN_ENTITY, "distance_to_goal"),
                math.hypot(gt.goal[0] - gt.robot[0], gt.goal[1] - gt.robot[1]),
            )

    def _final(self, r: FrameResult, end: tuple[str, str]) -> None:
        """The state the episode ended in, and why it ended (a bookmark at that frame)."""
        assert self.sink is not None and self.series is not None
        self._world(r.index, r.frame)
        self.series.add(
            self.paths.plot_error(PLAN_ENTITY, "person_clearance"),
            r.columns.get("person_clearance"),
        )
        level = "INFO" if end[0] == END_GOAL else "ERROR"
        log_bookmark(self.sink.rec, self.paths.bookmarks, end[1], level=level)
        log_polyline_3d(
            self.sink.rec, self.paths.world_path(self.method), self.trail.points, color=TRAIL_COLOR
        )

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """Send the plots and the summary, finalise the file (its path in `summary.paths`)."""
        if self.sink is None:
            return
        assert self.series is not None
        self.series.flush()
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
        log_summary(self.sink.rec, self.paths.summary, "\n".join(lines) + "\n")
        final = self.sink.close("complete" if status == "complete" else "failed")
        self.sink = None
        if summary is not None:
            summary.paths["rrd"] = str(final)
