"""The open-loop `.rrd` sink (`RerunSink`: each ablation variant under `/runs/<variant>/` on one
timeline, the shared scene logged once) and what both sinks plot (cost terms, latency stages)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr

from vilam_viz.geometry import Size, fit_long_side, resize_map, to_world_frame
from vilam_viz.metrics import Bookmark, pair_key
from vilam_viz.planning import PlanResult
from vilam_viz.replay.config import VLM_MAP, ReplayConfig
from vilam_viz.replay.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.replay.sinks import ResultSink, ThreadedSink
from vilam_viz.rundirs import RRD_NAME
from vilam_viz.viz.blueprint import build_blueprint
from vilam_viz.viz.inputs import CameraPanel, CandidateSet, RunContents
from vilam_viz.viz.log_camera import (
    encode_jpeg,
    log_attention_overlay,
    log_camera_image,
    log_candidates_2d,
    log_polyline_2d,
)
from vilam_viz.viz.log_plots import log_series_styles
from vilam_viz.viz.log_text import log_bookmark, log_bookmarks, log_summary, summary_markdown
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
    thin_candidates,
)
from vilam_viz.viz.paths import FRAME_TIMELINE, ROS_TIME_TIMELINE, EntityPaths
from vilam_viz.viz.sink import RrdSink
from vilam_viz.viz.visible import visible_candidates

__all__ = [
    "COST_TERMS",
    "LATENCY_STAGES",
    "MEASURES",
    "PROBE_CLASSES",
    "RRD_NAME",
    "RerunSink",
    "ScalarColumns",
    "display_map",
    "log_image_scale",
    "replay_sinks",
    "scaled_jpeg",
    "thin_plan",
]

# What both sinks plot, defined once: the cost terms of the chosen candidate, the agreement
# measures, and the latency stages (`latency/<stage>` in a FrameResult's columns).
COST_TERMS = ("goal", "soc", "clearance", "velocity", "total")
MEASURES = ("cosine", "ssim", "missed")
LATENCY_STAGES = ("decode", "models", "vlm", "plan", "metrics", "step", "frame")
# the attention probe's classes, `probe/<map>/<class>` columns (metrics.probe; replay only)
PROBE_CLASSES = ("people", "static", "elsewhere")


def thin_plan(plan: PlanResult, max_candidates: int | None) -> CandidateSet:
    """A plan's candidates as a CandidateSet, at most `max_candidates` evenly spaced ones (the
    chosen one always kept), for drawing: the full fan is the largest thing in a frame."""
    full = CandidateSet.from_plan(plan)
    idx = thin_candidates(len(full), max_candidates, full.chosen)
    if len(idx) == len(full):
        return full
    chosen = None if full.chosen is None else int(np.searchsorted(idx, full.chosen))
    return CandidateSet(
        pixels=full.pixels[idx],
        valid=full.valid[idx],
        cost=full.cost[idx],
        admissible=full.admissible[idx],
        chosen=chosen,
        trajectories=None if full.trajectories is None else full.trajectories[idx],
    )


class ScalarColumns:
    """Time series sent as columns: one `send_columns` per series every `every` frames."""

    # The viz stage's `log_scalar` is one `rec.log` per value; with ~60 series per frame its
    # per-call cost (0.3-0.5 ms measured here) was the largest part of the replay's logging. Same
    # entities (`EntityPaths.plot_*`) and timelines; None/NaN values are skipped (a gap).

    def __init__(self, rec: rr.RecordingStream, every: int = 100) -> None:
        self.rec = rec
        self.every = every
        self._frames: list[int] = []
        self._stamps: list[int] = []
        self._values: dict[str, list[tuple[int, float]]] = {}

    def time(self, frame: int, stamp_ns: int) -> None:
        """Start a row: values added next belong to this frame."""
        if len(self._frames) >= self.every:
            self.flush()
        self._frames.append(int(frame))
        self._stamps.append(int(stamp_ns))

    def add(self, entity: str, value: float | None) -> None:
        """A value of `entity` at the current row (None/NaN: a gap)."""
        if value is None or not math.isfinite(value):
            return
        self._values.setdefault(entity, []).append((len(self._frames) - 1, float(value)))

    def flush(self) -> None:
        """Send what was collected, one `send_columns` per series."""
        frames = np.asarray(self._frames, dtype=np.int64)
        stamps = np.asarray(self._stamps, dtype=np.int64).astype("datetime64[ns]")
        for entity, items in self._values.items():
            idx = np.fromiter((i for i, _ in items), dtype=np.int64, count=len(items))
            vals = np.fromiter((v for _, v in items), dtype=np.float64, count=len(items))
            self.rec.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn(FRAME_TIMELINE, sequence=frames[idx]),
                    rr.TimeColumn(ROS_TIME_TIMELINE, timestamp=stamps[idx]),
                ],
                columns=rr.Scalars.columns(scalars=vals),
            )
        self._frames, self._stamps, self._values = [], [], {}


def scaled_jpeg(rgb: np.ndarray, scale: float, quality: int) -> bytes:
    """The image shrunk by `scale` (area averaging; 1 keeps it) as JPEG bytes."""
    if scale < 1.0:
        import cv2

        size = (max(1, round(rgb.shape[1] * scale)), max(1, round(rgb.shape[0] * scale)))
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    return encode_jpeg(rgb, quality)


def log_image_scale(rec: rr.RecordingStream, entity: str, scale: float) -> None:
    """Static: an image logged at `scale` is drawn at the camera's own pixel size."""
    s = 1.0 / scale
    rec.log(entity, rr.Transform3D(scale=[s, s, 1.0]), static=True)


def display_map(amap: np.ndarray | None, image_size: Size, side: int) -> np.ndarray | None:
    """A map smaller than `side` upsampled bilinearly (pixel centres aligned, as the planner's
    lookup and `CameraModel.scaled` do) to `side` pixels on the image's long side."""
    if amap is None or max(amap.shape) >= side:
        return amap
    return resize_map(amap, fit_long_side(image_size, side, minimum=2), method="linear")


class _Variant:
    """One logged run inside the file: its entity paths and shown -> computed method names."""

    def __init__(self, name: str | None, subs: Mapping[str, str], trail_step: float) -> None:
        self.name = name
        self.paths = EntityPaths.for_variant(name)
        self.subs = dict(subs)
        self.trail = PathTrail(trail_step)

    def computed(self, shown: str) -> str:
        """The computed method (or map) shown as `shown` in this variant."""
        return self.subs.get(shown, shown)


class RerunSink:
    """Logs every FrameResult to one `.rrd` (embedded blueprint, atomic, Ctrl-C safe)."""

    def __init__(self, path: Path, cfg: ReplayConfig) -> None:
        self.path = Path(path)
        self.cfg = cfg
        self.rcfg = cfg.rerun
        self.sink: RrdSink | None = None
        self.variants: list[_Variant] = []
        self.contents: RunContents | None = None
        self.info: RunInfo | None = None
        self.series: ScalarColumns | None = None
        self._obstacles_logged = False
        self._image_scale_logged = False
        self._xy_min = np.full(2, np.inf)
        self._xy_max = np.full(2, -np.inf)
        self._pair_maps: dict[str, tuple[str, str]] = {}  # 'a_vs_b' -> (a, b)

    # setup ----------------------------------------------------------------------------------
    def _contents(
        self, info: RunInfo, center: tuple[float, float] | None, height: float
    ) -> RunContents:
        shown = [m for m in self.cfg.methods.run if m in info.methods]  # (vlm_online needs a VLM)
        maps = set(info.maps)
        panels = [
            CameraPanel(k, m if m in shown else None)
            for k, m in self.rcfg.panels
            if k in maps or any(k in v for v in info.variants.values())
        ]
        self._pair_maps = {
            pair_key(a, b): (a, b) for a, b in self.cfg.agreement_pairs if a in maps and b in maps
        }
        pairs = list(self._pair_maps)
        return RunContents(
            panels=panels,
            methods=shown,
            has_human=True,
            cost_terms=COST_TERMS,
            agreement_pairs=pairs,
            agreement_measures=MEASURES,
            error_metrics=("dv", "dw", "frechet"),
            latency_stages=LATENCY_STAGES,
            has_world=True,
            variants=list(self.cfg.run_variants),
            world_center=center,
            world_height=height,
        )

    def open(self, info: RunInfo) -> None:
        """Start the file: blueprint, robot body, series styles and a first summary per variant."""
        self.info = info
        names: list[str | None] = list(self.cfg.run_variants) or [None]
        self.variants = [
            _Variant(v, self.cfg.variants[v] if v else {}, self.rcfg.trail_step_m) for v in names
        ]
        self.contents = self._contents(info, None, 25.0)
        rec_id = (
            info.recording_id if self.cfg.run_variants else f"{info.recording_id}-{self.cfg.name}"
        )
        self.sink = RrdSink(
            self.path,
            recording_id=rec_id,
            recording_name=f"{self.cfg.name}: {Path(info.recording).name}",
            blueprint=build_blueprint(self.contents),
        )
        self.sink.open()
        rec = self.sink.rec
        self.series = ScalarColumns(rec)
        log_world_axes(rec)
        robot = self.cfg.methods.planners[next(iter(self.cfg.methods.planners))].robot
        text = summary_markdown({}, title=f"{self.cfg.name}: replaying…", notes=list(info.notes))
        for var in self.variants:
            log_robot_body(rec, var.paths.robot_body, robot.length, robot.width)
            log_series_styles(rec, var.paths, self.contents)
            log_summary(rec, var.paths.summary, text)

    # per frame ------------------------------------------------------------------------------
    def _image(self, r: FrameResult) -> bytes | np.ndarray:
        img = r.frame.image
        if self.rcfg.image == "recorded" and img.encoded is not None and img.format == "jpeg":
            return img.encoded
        return scaled_jpeg(img.rgb(), self.rcfg.image_scale, self.rcfg.jpeg_quality)

    def write(self, r: FrameResult) -> None:
        """Log one open-loop frame in every variant."""
        assert self.sink is not None and r.step is not None
        sink, rec, rc = self.sink, self.sink.rec, self.rcfg
        sink.set_time(r.index, r.stamp_ns)
        assert self.series is not None
        series = self.series
        series.time(r.index, r.stamp_ns)
        image = self._image(r)
        if not self._image_scale_logged and self.rcfg.image == "jpeg" and self.rcfg.image_scale < 1:
            for var in self.variants:  # the small image is scaled up to the camera's pixels
                log_image_scale(rec, var.paths.camera_image, self.rcfg.image_scale)
        self._image_scale_logged = True
        size = r.image_size
        step = r.step
        plans = step.plans
        gt = r.frame.ground_truth
        world_goal = None
        if r.frame.goal is not None:
            world_goal = (r.frame.goal.x, r.frame.goal.y)
        elif r.pose is not None:
            world_goal = tuple(to_world_frame(r.goal, r.pose))
        scan_pts = r.frame.scan.points() if r.frame.scan is not None else None
        uv = valid = None
        if len(r.human_future):
            uv, valid = r.camera.project_ground(r.human_future)
        if r.pose is not None:
            self._xy_min = np.minimum(self._xy_min, r.pose[:2])
            self._xy_max = np.maximum(self._xy_max, r.pose[:2])
        if gt is not None and gt.obstacles and not self._obstacles_logged:
            log_obstacles(rec, self.variants[0].paths.obstacles, gt.obstacles)
            self._obstacles_logged = True

        for var in self.variants:
            p = var.paths
            log_camera_image(rec, p.camera_image, image)
            assert self.contents is not None
            for panel in self.contents.panels:
                key = var.computed(panel.map_key)
                if key == VLM_MAP:
                    vlm = step.vlm
                    if sink.changed(
                        p.attention(key), None if vlm is None else (vlm.scores, vlm.stale)
                    ):
                        log_attention_overlay(
                            rec,
                            p.attention(panel.map_key),
                            None if vlm is None else vlm.map,
                            size,
                            alpha_max=rc.alpha_max,
                            max_side=rc.map_display_side,
                            stale=bool(vlm is not None and vlm.stale),
                        )
                else:
                    log_attention_overlay(
                        rec,
                        p.attention(panel.map_key),
                        step.maps.get(key),
                        size,
                        alpha_max=rc.alpha_max,
                        max_side=rc.map_display_side,
                    )
                if panel.method is not None:
                    plan = plans.get(var.computed(panel.method))
                    log_candidates_2d(
                        rec,
                        p.camera_plan(panel.method),
                        # slow rollouts continued into view, for display only (issue 13)
                        visible_candidates(
                            None if plan is None else thin_plan(plan, rc.max_candidates),
                            r.camera,
                            rc.candidates_reach_m,
                        ),
                        max_points=rc.candidate_points,
                    )
            log_polyline_2d(rec, p.camera_human_future, uv, valid)

            # top-down: the scene once (the first variant's); every variant's robot and plans
            if r.pose is not None:
                log_robot_pose(rec, p.robot, r.pose)
            if var is self.variants[0]:
                if r.pose is not None:
                    var.trail.add(r.pose.x, r.pose.y)
                    log_polyline_3d(rec, p.world_path("human"), var.trail.points)
                log_scan(rec, p.scan, scan_pts, max_points=rc.scan_points)
                log_polyline_3d(rec, p.world_human_future, r.human_future)
                if gt is not None:
                    log_people(rec, p.people, gt.people)
                if world_goal is not None and sink.changed(p.goal, np.round(world_goal, 2)):
                    log_goal(rec, p.goal, world_goal)
            for shown in self.contents.methods:
                comp = var.computed(shown)
                plan = plans.get(comp)
                mf = r.methods.get(comp)
                base = p.world_plan(shown)
                if plan is None or mf is None:
                    log_candidates_3d(rec, base, None)
                    continue
                log_candidates_3d(
                    rec,
                    base,
                    thin_plan(plan, rc.world_max_candidates),
                    max_points=rc.candidate_points,
                    show_all=shown == rc.world_candidates_method,
                )
                series.add(p.plot_v(shown), mf.command.v)
                series.add(p.plot_w(shown), mf.command.w)
                for t in COST_TERMS:
                    series.add(p.plot_cost(shown, t), mf.terms.get(t))
                series.add(p.plot_error(shown, "dv"), mf.dv)
                series.add(p.plot_error(shown, "dw"), mf.dw)
                series.add(p.plot_error(shown, "frechet"), mf.frechet)
            if r.human is not None:
                series.add(p.plot_v("human"), r.human.v)
                series.add(p.plot_w("human"), r.human.w)
            for pair in self.contents.agreement_pairs:
                a, b = self._pair_maps[pair]
                key = f"agreement/{pair_key(var.computed(a), var.computed(b))}"
                for m in MEASURES:
                    series.add(p.plot_agreement(pair, m), r.columns.get(f"{key}/{m}"))
            for stage in LATENCY_STAGES:
                series.add(p.plot_latency(stage), r.columns.get(f"latency/{stage}"))
            # the probe is per map, not per variant: logged once, under the first variant
            for name in step.maps if var is self.variants[0] else ():
                for c in PROBE_CLASSES:
                    key = f"probe/{name}/{c}"
                    if key in r.columns:
                        series.add(p.plot_probe(name, c), r.columns.get(key))
            for kind, text in r.events:
                method = text.split(":", 1)[0]
                if method in {var.computed(m) for m in self.contents.methods}:
                    log_bookmark(rec, p.bookmarks, f"{kind}: {text}")

    # end ------------------------------------------------------------------------------------
    def _variant_marks(self, var: _Variant, marks: list[Bookmark]) -> list[Bookmark]:
        assert self.contents is not None
        mine = {var.computed(m) for m in self.contents.methods} | {
            var.computed(k) for k in (panel.map_key for panel in self.contents.panels)
        }
        return [b for b in marks if b.metric.split("/", 1)[0] in mine]

    def _summary_text(self, var: _Variant, summary: RunSummary) -> str:
        assert self.contents is not None and self.info is not None
        keep: dict[str, dict[str, object]] = {}
        for shown in self.contents.methods:
            comp = var.computed(shown)
            for metric in ("dv", "dw", "frechet"):
                s = summary.summary.get(f"{comp}/{metric}")
                if s is not None:
                    label = shown if comp == shown else f"{shown} (= {comp})"
                    keep[f"{label} {metric}"] = s
        for pair in self.contents.agreement_pairs:
            a, b = self._pair_maps[pair]
            for m in ("cosine", "ssim"):
                key = pair_key(var.computed(a), var.computed(b))
                s = summary.summary.get(f"agreement/{key}/{m}")
                if s is not None:
                    keep[f"{pair} {m}"] = s
        for stage in ("models", "plan", "total"):
            s = summary.summary.get(f"latency/{stage}")
            if s is not None:
                keep[f"latency {stage} (ms)"] = s
        title = f"{self.cfg.name}" + (f" / {var.name}" if var.name else "")
        notes = [
            f"status: {summary.status}, {summary.frames} frames, {summary.duration_s:.1f} s of "
            f"recording, {summary.fps:.1f} frames/s",
            *self.info.notes,
            "bookmarks: see the bookmarks tab (and metrics.json)",
        ]
        return summary_markdown(keep, title=title, notes=notes)

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """Flush the plots, final blueprint, bookmarks and summary; finalise the file."""
        if self.sink is None:
            return
        sink, rec = self.sink, self.sink.rec
        if self.series is not None:
            self.series.flush()
        if self.contents is not None and np.all(np.isfinite(self._xy_min)):
            c = (self._xy_min + self._xy_max) / 2
            extent = float(np.max(self._xy_max - self._xy_min)) + 8.0
            bp = build_blueprint(
                self._contents(self.info, (float(c[0]), float(c[1])), max(10.0, 1.2 * extent))  # type: ignore[arg-type]
            )
            sink.send_blueprint(bp)
        for var in self.variants:
            if status != "complete" and sink.last_frame is not None and var.name:
                # (RrdSink notes it at the top-level /bookmarks, outside the variants' views)
                log_bookmark(
                    rec,
                    var.paths.bookmarks,
                    f"run {status} after frame {sink.last_frame}",
                    level="ERROR",
                )
            if summary is not None:
                marks = self._variant_marks(var, summary.bookmarks)
                log_bookmarks(rec, var.paths.bookmarks, marks)
                log_summary(rec, var.paths.summary, self._summary_text(var, summary))
        final = sink.close(status)
        if summary is not None:
            summary.paths["rrd"] = str(final)
        self.sink = None


def replay_sinks(out_dir: Path, cfg: ReplayConfig) -> list[ResultSink]:
    """A replay's Rerun sink (`replay.rrd`, in a worker thread when `rerun.threaded`), if enabled."""
    if not cfg.rerun.enabled:
        return []
    sink = RerunSink(Path(out_dir) / RRD_NAME, cfg)
    return [ThreadedSink(sink) if cfg.rerun.threaded else sink]
