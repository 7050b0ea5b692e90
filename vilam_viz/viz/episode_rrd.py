"""One `.rrd` per closed-loop episode, for watching a failure: `rrd/s<N>_t<K>_<method>.rrd`.

Per file, so episodes run in parallel processes and each file is written atomically (RrdSink)
and idempotently. Every episode of one trial shares the recording id `eval-s<N>-t<K>` and logs
under `/runs/<method>/`, so `rerun rrd/s2_t03_*.rrd rrd/s2_t03.rbl` opens all methods of that
trial on one timeline (the `.rbl` blueprint, written with the table, lays them out side by
side); one file alone opens with its own layout. Sizes stay small: the camera image and the
method's map every `image_every` steps at `image_scale`, candidates thinned, plots sent as
columns at the end. The only evaluate module that imports Rerun.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import rerun as rr

from vilam_viz.evaluate.config import EvalRerunConfig
from vilam_viz.figures.style import method_label
from vilam_viz.groundtruth import ObstacleGT
from vilam_viz.replay.closed_loop import END_FAILED, END_GOAL
from vilam_viz.replay.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.viz.blueprint import build_blueprint
from vilam_viz.viz.inputs import CameraPanel, RunContents
from vilam_viz.viz.log_camera import (
    encode_jpeg,
    log_attention_overlay,
    log_camera_image,
    log_candidates_2d,
)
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
from vilam_viz.viz.paths import FRAME_TIMELINE, ROS_TIME_TIMELINE, EntityPaths
from vilam_viz.viz.rerun_sink import COST_TERMS, display_map, thin_plan
from vilam_viz.viz.sink import APPLICATION_ID, RrdSink

if TYPE_CHECKING:
    from vilam_viz.camera import CameraModel
    from vilam_viz.evaluate.episode import EpisodeSpec
    from vilam_viz.planning import PlanResult
    from vilam_viz.recording.frame import Frame
    from vilam_viz.replay.stack import StepResult
    from vilam_viz.robot import RobotConfig
    from vilam_viz.types import Twist2D

__all__ = ["EpisodeRrd", "trial_blueprint"]

# One camera panel per method: its map (if any) and its planner's candidates, under generic
# entity names so a blueprint for several methods (`/runs/<method>/...`) needs one panel kind.
MAP_ENTITY = "map"
PLAN_ENTITY = "planner"
LATENCY_STAGES = ("models", "vlm", "plan", "step")


def recording_id(spec: EpisodeSpec) -> str:
    return f"eval-{spec.trial_id.replace('_', '-')}"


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
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    bp.save(APPLICATION_ID, str(tmp))
    tmp.replace(path)
    return path


def _eye(start: Sequence[float], goal: Sequence[float]) -> tuple[tuple[float, float], float]:
    c = ((float(start[0]) + float(goal[0])) / 2, (float(start[1]) + float(goal[1])) / 2)
    extent = math.hypot(float(goal[0]) - float(start[0]), float(goal[1]) - float(start[1]))
    return c, max(12.0, 1.3 * extent + 6.0)


class EpisodeRrd:
    """Logs one episode: world (obstacles, people, robot, paths, scan, candidates), camera
    (image, the method's map, projected candidates), plots (commands, cost terms, latency)."""

    def __init__(
        self,
        path: Path,
        cfg: EvalRerunConfig,
        spec: EpisodeSpec,
        *,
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
        self.spec = spec
        self.map_key = map_key
        self.robot = robot
        self.expert_xy = np.asarray(expert_xy, dtype=np.float64).reshape(-1, 2)
        self.goal = goal
        self.obstacles = list(obstacles)
        self.camera = camera
        self.images = images
        self.paths = EntityPaths.for_variant(spec.method)
        self.trail = PathTrail(0.1)
        self.sink: RrdSink | None = None
        self._frames: list[int] = []
        self._stamps: list[int] = []
        self._series: dict[str, list[float]] = {}
        self._size = (camera.width, camera.height)
        start = self.expert_xy[0] if len(self.expert_xy) else (0.0, 0.0)
        self._center, self._height = _eye(start, goal)

    def open(self, info: RunInfo | None = None) -> None:
        """Start the file: world, static expert path and goal, plot styles."""
        contents = _contents([self.spec.method], self.images, self._center, self._height)
        self.sink = RrdSink(
            self.path,
            recording_id=recording_id(self.spec),
            recording_name=f"evaluate {self.spec.id} (simulated; expert = stand-in for the human)",
            blueprint=build_blueprint(contents),
        )
        self.sink.open()
        rec, p = self.sink.rec, self.paths
        log_world_axes(rec)
        log_robot_body(rec, p.robot_body, self.robot.length, self.robot.width)
        log_series_styles(rec, p, contents)
        log_obstacles(rec, p.obstacles, self.obstacles)
        log_goal(rec, p.goal, self.goal, static=True)
        log_polyline_3d(rec, p.world_path("human"), self.expert_xy, static=True)
        s = 1.0 / self.cfg.image_scale
        if self.images and s != 1.0:  # the small image is scaled up to the camera's pixels
            rec.log(p.camera_image, rr.Transform3D(scale=[s, s, 1.0]), static=True)
        log_summary(rec, p.summary, f"# {self.spec.id}\n\nrunning…\n")

    def logs_image(self, k: int) -> bool:
        return self.images and k % self.cfg.image_every == 0

    def _add(self, name: str, value: float | None) -> None:
        if value is None or not math.isfinite(value):
            return
        n = len(self._frames) - 1
        col = self._series.setdefault(name, [])
        col.extend([math.nan] * (n - len(col)))
        col.append(float(value))

    def _world(self, k: int, frame: Frame) -> None:
        assert self.sink is not None
        rec, p = self.sink.rec, self.paths
        self.sink.set_time(k, frame.stamp_ns)
        self._frames.append(k)
        self._stamps.append(frame.stamp_ns)
        if frame.pose is not None:
            log_robot_pose(rec, p.robot, frame.pose)
            self.trail.add(frame.pose.x, frame.pose.y)
            if k % self.cfg.trail_every == 0:
                log_polyline_3d(
                    rec, p.world_path(self.spec.method), self.trail.points, color=(40, 200, 90, 255)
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
            self.final(r.index, r.frame, ends[0], r.columns.get("person_clearance"))
            return
        step = r.step
        plan = None if step is None else step.plans.get(self.spec.method)
        rgb = r.frame.image.rgb() if self.logs_image(r.index) and self.images else None
        assert r.applied is not None
        self.step(r.index, r.frame, step, plan, r.applied, rgb)

    def step(
        self,
        k: int,
        frame: Frame,
        step: StepResult | None,
        plan: PlanResult | None,
        cmd: Twist2D,
        rgb: np.ndarray | None,
    ) -> None:
        """Log control step `k` (before its command is applied)."""
        assert self.sink is not None
        rec, p, c = self.sink.rec, self.paths, self.cfg
        self._world(k, frame)
        if step is not None:
            cand = None if plan is None else thin_plan(plan, c.max_candidates)
            log_candidates_3d(rec, p.world_plan(PLAN_ENTITY), cand, max_points=c.candidate_points)
            if self.logs_image(k):
                if rgb is not None:
                    small = rgb
                    if c.image_scale < 1.0:
                        size = (
                            max(1, round(rgb.shape[1] * c.image_scale)),
                            max(1, round(rgb.shape[0] * c.image_scale)),
                        )
                        small = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
                    log_camera_image(rec, p.camera_image, encode_jpeg(small, c.jpeg_quality))
                amap = None
                stale = False
                if self.map_key is not None:
                    if self.map_key == "vlm" and step.vlm is not None:
                        amap, stale = step.vlm.map, step.vlm.stale
                    else:
                        amap = display_map(step.maps.get(self.map_key), self._size, 48)
                    log_attention_overlay(
                        rec, p.attention(MAP_ENTITY), amap, self._size, stale=stale
                    )
                log_candidates_2d(
                    rec, p.camera_plan(PLAN_ENTITY), cand, max_points=c.candidate_points
                )
            if plan is None:
                log_bookmark(rec, p.bookmarks, f"{self.spec.method}: no map yet, stopping")
            elif not plan.ok:
                log_bookmark(rec, p.bookmarks, f"{self.spec.method}: no admissible candidate")
            if plan is not None and plan.ok:
                for term in COST_TERMS:
                    arr = plan.total if term == "total" else plan.costs.get(term)
                    if arr is not None:
                        self._add(p.plot_cost(PLAN_ENTITY, term), float(arr[plan.chosen]))
            for stage in LATENCY_STAGES:
                self._add(p.plot_latency(stage), step.latency_ms.get(stage))
        self._add(p.plot_v(PLAN_ENTITY), cmd.v)
        self._add(p.plot_w(PLAN_ENTITY), cmd.w)
        if frame.velocity is not None:
            self._add(p.plot_v("executed"), frame.velocity.v)
            self._add(p.plot_w("executed"), frame.velocity.w)
        gt = frame.ground_truth
        if gt is not None and gt.goal is not None:
            self._add(
                p.plot_error(PLAN_ENTITY, "distance_to_goal"),
                math.hypot(gt.goal[0] - gt.robot[0], gt.goal[1] - gt.robot[1]),
            )

    def final(
        self, k: int, frame: Frame, end: tuple[str, str], person_clearance: float | None
    ) -> None:
        """The state the episode ended in, and why it ended (a bookmark at that frame)."""
        if self.sink is None:
            return
        self._world(k, frame)
        self._add(self.paths.plot_error(PLAN_ENTITY, "person_clearance"), person_clearance)
        level = "INFO" if end[0] == END_GOAL else "ERROR"
        log_bookmark(self.sink.rec, self.paths.bookmarks, end[1], level=level)
        log_polyline_3d(
            self.sink.rec,
            self.paths.world_path(self.spec.method),
            self.trail.points,
            color=(40, 200, 90, 255),
        )

    def _send_series(self) -> None:
        assert self.sink is not None
        frames = np.asarray(self._frames, dtype=np.int64)
        stamps = np.asarray(self._stamps, dtype=np.int64).astype("datetime64[ns]")
        for entity, col in self._series.items():
            vals = np.asarray(col, dtype=np.float64)
            ok = np.isfinite(vals)
            if not ok.any():
                continue
            idx = np.flatnonzero(ok)
            self.sink.rec.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn(FRAME_TIMELINE, sequence=frames[idx]),
                    rr.TimeColumn(ROS_TIME_TIMELINE, timestamp=stamps[idx]),
                ],
                columns=rr.Scalars.columns(scalars=vals[idx]),
            )

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """Send the plots and the summary, finalise the file (its path in `summary.paths`)."""
        if self.sink is None:
            return
        self._send_series()
        lines = [f"# {self.spec.id}: {method_label(self.spec.method)}", ""]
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
