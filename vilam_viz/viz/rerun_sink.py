"""`RerunSink`: the one `.rrd` sink both drivers hand their records to, and what it plots (cost
terms, latency stages), defined once; a driver's own entities are a small `SinkPart`."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
import rerun as rr

from vilam_viz.core.config import VLM_MAP
from vilam_viz.core.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.geometry import Size, fit_long_side, resize_map
from vilam_viz.planning import COST_TERMS, PlanResult
from vilam_viz.viz.blueprint import build_blueprint
from vilam_viz.viz.columns import FrameColumns, Logs
from vilam_viz.viz.contents import CandidateSet, RunContents
from vilam_viz.viz.log_camera import (
    HUMAN_RGBA,
    CandidateRuns,
    candidate_runs_2d,
    encode_jpeg,
    log_attention_overlay,
    log_camera_image,
    log_candidate_runs_2d,
    log_candidates_2d,
    log_polyline_2d,
)
from vilam_viz.viz.log_plots import (
    FEW_POINTS,
    log_series_markers,
    log_series_styles,
    series_styles,
)
from vilam_viz.viz.log_world import (
    PathTrail,
    candidate_strips_3d,
    log_candidate_strips_3d,
    log_candidates_3d,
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
    "LATENCY_STAGES",
    "MEASURES",
    "DrawOptions",
    "RerunSink",
    "ScalarColumns",
    "SinkPart",
    "Variant",
    "chosen_costs",
    "cost_terms",
    "display_map",
    "log_image_scale",
    "scaled_jpeg",
    "thin_plan",
]

# What every file plots, defined once: the cost terms of the chosen candidate (`cost_terms`), the
# agreement measures, and the latency stages (`latency/<stage>` in a FrameResult's columns).
MEASURES = ("cosine", "ssim", "missed")
LATENCY_STAGES = ("decode", "models", "vlm", "plan", "metrics", "step", "frame")
# the attention probe's classes, `probe/<map>/<class>` columns (metrics.probe; replay only)


def cost_terms() -> tuple[str, ...]:
    """The cost terms a file styles up front: every registered term and the total (a plan's
    own terms are plotted as it carries them)."""
    return (*COST_TERMS.names(), "total")


def thin_plan(plan: PlanResult, max_candidates: int | None) -> CandidateSet:
    """A plan's candidates, at most `max_candidates` evenly spaced ones (the chosen one kept;
    0: the chosen one alone, where there is one)."""
    # the plan's arrays are indexed before the CandidateSet converts them (float32 pixels and
    # rollouts of the kept candidates only; the values are those of converting all, then indexing)
    n, chosen = len(plan.total), _chosen(plan)
    idx = thin_candidates(n, max_candidates, chosen)  # 0: [chosen], where there is one
    if len(idx) == n:
        return CandidateSet.from_plan(plan)
    return CandidateSet(
        pixels=np.asarray(plan.pixels)[idx],
        valid=np.asarray(plan.pixels_valid)[idx],
        cost=np.asarray(plan.total)[idx],
        admissible=np.asarray(plan.admissible)[idx],
        chosen=None if chosen is None else int(np.searchsorted(idx, chosen)),
        trajectories=None if plan.trajectories is None else np.asarray(plan.trajectories)[idx],
    )


def chosen_costs(plan: PlanResult) -> dict[str, float]:
    """Every cost the planner computed for its chosen candidate, with `total` (none: empty)."""
    if not plan.ok:
        return {}
    return {
        **{k: float(v[plan.chosen]) for k, v in plan.costs.items()},
        "total": float(plan.total[plan.chosen]),
    }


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
        self.counts: dict[str, int] = {}  # values sent or held per series, over the whole run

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
        self.counts[entity] = self.counts.get(entity, 0) + 1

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


@dataclass(frozen=True, kw_only=True)
class DrawOptions:
    """How much of each record a file draws (a driver's rerun config, as its part reads it)."""

    # sizes and limits: always the driver's config values (no second default here)
    image_scale: float
    jpeg_quality: int
    map_display_side: int
    max_candidates: int | None  # per camera view
    world_max_candidates: int | None  # top-down
    candidate_points: int | None
    scan_points: int | None
    # what is drawn, and how
    images: bool = True  # the camera image, maps and projected candidates at all
    image: Literal["recorded", "jpeg"] = "jpeg"  # the recording's own JPEG bytes, or re-encoded
    image_every: int = 1  # the camera image, maps and projected candidates every n-th record
    alpha_max: float = 0.6
    upsample_maps: bool = False  # native maps upsampled to map_display_side before logging
    world_candidates_method: str | None = None  # whose whole fan is drawn top-down
    candidates_reach_m: float | None = None  # display only: rollouts continued into view
    commands: Literal["planned", "applied"] = "planned"  # the plotted v, ω per method
    # the plotted cost terms of the chosen candidate: those J weighs (the record's), or every
    # term the planner computed (an inactive term plotted too)
    cost_terms: Literal["weighted", "computed"] = "weighted"
    human_future: bool = True  # the human's future path, in the camera and top-down
    trail: str = "human"  # the driven path's name (world/path/<trail>)
    trail_step_m: float = 0.1
    trail_every: int = 1
    trail_color: tuple[int, ...] = HUMAN_RGBA
    series_every: int = 100  # plots sent every n records
    # the other per-record entities kept and sent as columns every n records (0: one `rr.log`
    # per entity and record, the reference path); the same rows either way
    rows_every: int = 100


class Variant:
    """One run logged in the file: its entity paths and shown -> computed method/map names."""

    def __init__(
        self, name: str | None, subs: Mapping[str, str], no_map: Sequence[str] = ()
    ) -> None:
        self.name = name
        self.paths = EntityPaths.for_variant(name)
        self.subs = dict(subs)
        self.no_map = frozenset(no_map)  # panels that show no map in this variant

    def computed(self, shown: str) -> str:
        """The computed method (or map) shown as `shown` in this variant."""
        return self.subs.get(shown, shown)


class SinkPart(Protocol):
    """What one driver adds to `RerunSink`: its variants, contents and own entities."""

    variants: list[Variant]
    options: DrawOptions
    robot_size: tuple[float, float]  # length, width

    def recording(self, info: RunInfo) -> tuple[str, str]:
        """The file's (recording id, recording name)."""
        ...

    def contents(self, info: RunInfo, final: RerunSink | None) -> RunContents:
        """What the blueprint and plot styles show (`final`: the sink at close, for the eye)."""
        ...

    def open(self, sink: RerunSink) -> None:
        """The driver's own entities at the start (static scene, a first summary)."""
        ...

    def write(self, sink: RerunSink, r: FrameResult) -> None:
        """The driver's own entities of one record (after the shared ones)."""
        ...

    def close(self, sink: RerunSink, status: RunStatus, summary: RunSummary | None) -> RunStatus:
        """The driver's own entities at the end; the status the file is finalised with."""
        ...


class _KeptRows:
    """A `Logs` that keeps the rows logged under `base`, to log them under other bases."""

    def __init__(self, base: str) -> None:
        self.base = base
        self.rows: list[tuple[str, tuple[Any, ...]]] = []

    def log(self, entity_path: str, entity: Any, *extra: Any, static: bool = False) -> None:
        """Keep one row (a temporal row of `base` or an entity under it)."""
        assert not static and entity_path.startswith(self.base), entity_path
        self.rows.append((entity_path[len(self.base) :], (entity, *extra)))

    def log_under(self, rec: Logs, base: str) -> None:
        """Log the kept rows under `base` instead, in the same order."""
        for suffix, parts in self.rows:
            rec.log(base + suffix, *parts)


def _chosen(plan: PlanResult) -> int | None:
    """The plan's chosen candidate (None: none admissible)."""
    return None if plan.chosen is None or int(plan.chosen) < 0 else int(plan.chosen)


def _thinned_costs(plan: PlanResult, max_candidates: int | None) -> tuple[np.ndarray, np.ndarray]:
    """`thin_plan(plan, max_candidates)`'s costs and admissibility, as its CandidateSet holds
    them (without converting its pixels and rollouts)."""
    n, chosen = len(plan.total), _chosen(plan)
    idx = thin_candidates(n, max_candidates, chosen)
    whole = len(idx) == n  # CandidateSet.from_plan: the arrays as they are
    cost = np.asarray(plan.total if whole else np.asarray(plan.total)[idx], dtype=np.float64)
    admissible = np.asarray(
        plan.admissible if whole else np.asarray(plan.admissible)[idx], dtype=bool
    )
    return cost.reshape(-1), admissible.reshape(-1)


def _read_only(a: object) -> bool:
    """Whether `a` is an array that nothing can change: it and every array it views read-only."""
    while isinstance(a, np.ndarray):
        if a.flags.writeable:
            return False
        a = a.base
    return True


class _GridRuns:
    """The camera panels' drawn runs (`CandidateRuns`) per candidate grid and chosen candidate,
    for the last `keep` grids a record drew: a grid is its rollouts, pixels and their validity,
    the same read-only objects (kept alive here, so their ids stay theirs), and the camera."""

    def __init__(self, keep: int = 8) -> None:
        self.keep = keep
        self._grids: dict[tuple[object, ...], tuple[tuple[object, ...], dict[Any, Any]]] = {}

    def get(self, plan: PlanResult, camera: Any) -> dict[Any, Any] | None:
        """The runs kept for `plan`'s grid in `camera` (by chosen candidate), None where the
        plan's arrays could change (writeable: nothing is kept)."""
        arrays = (plan.trajectories, plan.pixels, plan.pixels_valid)
        if not all(_read_only(a) for a in arrays):
            return None
        lens = (camera.K, camera.R, camera.t)
        key = (*map(id, arrays), camera.width, camera.height, *(a.tobytes() for a in lens))
        held = self._grids.pop(key, None)
        if held is None:
            held = (arrays, {})
            while len(self._grids) >= self.keep:
                self._grids.pop(next(iter(self._grids)))
        self._grids[key] = held  # the most recent last
        return held[1]


class RerunSink:
    """Logs every FrameResult of a run to one `.rrd` (embedded blueprint, atomic, Ctrl-C safe)."""

    # The shared entities of a record: robot pose, driven path, scan, people, the camera image
    # with each panel's map and candidates, every method's top-down candidates, commands, cost
    # terms and errors, and the latency stages. The part adds what only its driver has.

    def __init__(self, path: Path, part: SinkPart) -> None:
        self.path = Path(path)
        self.part = part
        self.opts = part.options
        self.sink: RrdSink | None = None
        self.series: ScalarColumns | None = None
        self.rows: FrameColumns | None = None
        self.contents: RunContents | None = None
        self.info: RunInfo | None = None
        self.trail = PathTrail(self.opts.trail_step_m)
        # what one record draws the same in every variant (the image, a computed map, a computed
        # method's thinned and continued candidates, the human's projected future): its rows,
        # made once per record and logged under each variant's entity
        self._drawn: dict[tuple[str, ...], _KeptRows] = {}
        # the candidates' drawn runs per shared grid (and camera) and chosen candidate
        self._grids = _GridRuns()

    @property
    def rec(self) -> rr.RecordingStream:
        """The open recording stream."""
        assert self.sink is not None
        return self.sink.rec

    @property
    def variants(self) -> list[Variant]:
        """The runs logged in this file."""
        return self.part.variants

    def open(self, info: RunInfo) -> None:
        """Start the file: blueprint, robot body and plot styles per variant, the part's start."""
        self.info = info
        self.contents = self.part.contents(info, None)
        rec_id, rec_name = self.part.recording(info)
        self.sink = RrdSink(
            self.path,
            recording_id=rec_id,
            recording_name=rec_name,
            blueprint=build_blueprint(self.contents),
        )
        self.sink.open()
        rec, o = self.sink.rec, self.opts
        self.series = ScalarColumns(rec, every=o.series_every)
        self.rows = FrameColumns(rec, every=o.rows_every)
        log_world_axes(rec)
        length, width = self.part.robot_size
        for var in self.variants:
            log_robot_body(rec, var.paths.robot_body, length, width)
            log_series_styles(rec, var.paths, self.contents)
            if o.images and o.image == "jpeg" and o.image_scale < 1:
                # the small image is scaled up to the camera's pixels
                log_image_scale(rec, var.paths.camera_image, o.image_scale)
        self.part.open(self)

    # per record ----------------------------------------------------------------------------
    def write(self, r: FrameResult) -> None:
        """Log one record in every variant (a closed loop's held or final state: world only)."""
        assert self.sink is not None and self.series is not None and self.rows is not None
        self.sink.set_time(r.index, r.stamp_ns)
        self.series.time(r.index, r.stamp_ns)
        self.rows.time(r.index, r.stamp_ns)
        self._world(r)
        self._drawn.clear()
        if r.step is not None:
            image = (
                self._image(r)
                if self.opts.images and r.index % self.opts.image_every == 0
                else None
            )
            for var in self.variants:
                if image is not None:
                    self._camera(var, r, image)
                self._plans(var, r)
        self.part.write(self, r)

    def _image(self, r: FrameResult) -> bytes:
        img, o = r.frame.image, self.opts
        if o.image == "recorded" and img.encoded is not None and img.format == "jpeg":
            return img.encoded
        return scaled_jpeg(img.rgb(), o.image_scale, o.jpeg_quality)

    def _world(self, r: FrameResult) -> None:
        """Every variant's robot pose; the scene once (the first variant's)."""
        assert self.rows is not None
        rec, o = self.rows, self.opts
        if r.pose is not None:
            for var in self.variants:
                log_robot_pose(rec, var.paths.robot, r.pose)
        p = self.variants[0].paths
        if r.pose is not None:
            self.trail.add(r.pose.x, r.pose.y)
            if r.index % o.trail_every == 0:
                self.log_trail()
        scan = r.frame.scan
        log_scan(rec, p.scan, None if scan is None else scan.points(), max_points=o.scan_points)
        if o.human_future:
            log_polyline_3d(rec, p.world_human_future, r.human_future)
        gt = r.frame.ground_truth
        if gt is not None:
            log_people(rec, p.people, gt.people)

    def log_trail(self) -> None:
        """The driven path so far (world/path/<trail>)."""
        p, o = self.variants[0].paths, self.opts
        rec = self.rows if self.rows is not None else self.rec
        log_polyline_3d(rec, p.world_path(o.trail), self.trail.points, color=o.trail_color)

    def _once(self, key: tuple[str, ...], base: str, draw: Callable[[Logs, str], None]) -> None:
        """What `draw` logs under `base`, drawn once per record under `key` and logged again
        under `base` of every other variant that shows the same thing."""
        assert self.rows is not None
        if len(self.variants) == 1:  # nobody to share with: drawn straight into the rows
            draw(self.rows, base)  # (the same rows, in the same order, as kept and logged)
            return
        rows = self._drawn.get(key)
        if rows is None:
            rows = self._drawn[key] = _KeptRows(base)
            draw(rows, base)
        rows.log_under(self.rows, base)

    def _camera(self, var: Variant, r: FrameResult, image: bytes) -> None:
        """The image, each panel's map and candidates, the human's future path."""
        assert r.step is not None and self.sink is not None and self.contents is not None
        o, p, step = self.opts, var.paths, r.step
        self._once(("image",), p.camera_image, lambda rec, e: log_camera_image(rec, e, image))
        size, vlm = r.image_size, step.vlm
        for panel in self.contents.panels:
            key = var.computed(panel.map_key)
            if panel.map_key in var.no_map:
                pass
            elif key == VLM_MAP:
                held = None if vlm is None else (vlm.scores, vlm.stale)
                if self.sink.changed(p.attention(key), held):
                    self._once(
                        ("map", key),
                        p.attention(panel.map_key),
                        lambda rec, e: log_attention_overlay(
                            rec,
                            e,
                            None if vlm is None else vlm.map,
                            size,
                            alpha_max=o.alpha_max,
                            max_side=o.map_display_side,
                            stale=bool(vlm is not None and vlm.stale),
                        ),
                    )
            else:

                def overlay(rec: Logs, entity: str, key: str = key) -> None:
                    amap = step.maps.get(key)
                    if o.upsample_maps:
                        amap = display_map(amap, size, o.map_display_side)
                    log_attention_overlay(
                        rec, entity, amap, size, alpha_max=o.alpha_max, max_side=o.map_display_side
                    )

                self._once(("map", key), p.attention(panel.map_key), overlay)
            if panel.method is not None:

                def candidates(rec: Logs, base: str, comp: str) -> None:
                    plan = step.plans.get(comp)
                    if plan is None:
                        log_candidates_2d(rec, base, None)
                        return
                    runs, cost, admissible = self._in_view(plan, r)
                    log_candidate_runs_2d(rec, base, runs, cost, admissible)

                comp = var.computed(panel.method)
                self._once(
                    ("camera", comp),
                    p.camera_plan(panel.method),
                    functools.partial(candidates, comp=comp),
                )
        if o.human_future:

            def human(rec: Logs, entity: str) -> None:
                uv, valid = (
                    r.camera.project_ground(r.human_future) if len(r.human_future) else (None, None)
                )
                log_polyline_2d(rec, entity, uv, valid)

            self._once(("human",), p.camera_human_future, human)

    def _in_view(
        self, plan: PlanResult, r: FrameResult
    ) -> tuple[CandidateRuns, np.ndarray, np.ndarray]:
        """What a plan's camera panel draws: the runs of its thinned candidates with slow
        rollouts continued into view, for display only (issue 13), and their costs and
        admissibility; the runs computed once for the plans and records that share them."""
        # The planners plan on one shared candidate grid (`RolloutCache`): their rollouts and
        # pixels are the same read-only arrays, in a record and from one record to the next while
        # the velocity window holds (in a sink process too: `core.sinks.RecordPacker`), so the
        # continuation (`visible_candidates`) and its runs depend only on the grid, the camera and
        # which candidates are kept (the chosen one among them, whose row is projected in full):
        # kept per grid and chosen candidate (on the 60 s recording 87 % of the camera panels
        # find theirs, 21 % within a record alone). Costs and colours stay each plan's own.
        o = self.opts
        cost, admissible = _thinned_costs(plan, o.max_candidates)
        grid = self._grids.get(plan, r.camera)
        chosen = _chosen(plan)
        runs = None if grid is None else grid.get(chosen)
        if runs is None:
            thinned = thin_plan(plan, o.max_candidates)
            shown = visible_candidates(
                thinned, r.camera, o.candidates_reach_m, drawn_points=o.candidate_points
            )
            assert shown is not None
            runs = candidate_runs_2d(shown, o.candidate_points)
            if grid is not None:
                grid[chosen] = runs
        return runs, cost, admissible

    def _plans(self, var: Variant, r: FrameResult) -> None:
        """Every shown method's top-down candidates, command, cost terms and errors; latency."""
        assert r.step is not None and self.series is not None and self.contents is not None
        assert self.rows is not None
        rec, o, p, series = self.rows, self.opts, var.paths, self.series
        for shown in self.contents.methods:
            comp = var.computed(shown)
            plan = r.step.plans.get(comp)
            mf = r.methods.get(comp)
            base = p.world_plan(shown)
            if plan is None or mf is None:
                log_candidates_3d(rec, base, None)
                continue
            show_all = shown == o.world_candidates_method

            def fan(
                rec: Logs, base: str, plan: PlanResult = plan, show_all: bool = show_all
            ) -> None:
                # only the chosen rollout is drawn without show_all: the rest is not indexed
                most = o.world_max_candidates if show_all else 0
                if plan.trajectories is None:
                    log_candidates_3d(rec, base, None)
                    return
                # the strips depend on the rollouts and the chosen one: kept like the camera's
                grid = self._grids.get(plan, r.camera)
                key = ("world", _chosen(plan), show_all)
                strips = None if grid is None else grid.get(key)
                if strips is None:
                    thinned = thin_plan(plan, most)
                    strips = candidate_strips_3d(
                        thinned, max_points=o.candidate_points, show_all=show_all
                    )
                    if grid is not None:
                        grid[key] = strips
                cost, admissible = _thinned_costs(plan, most) if show_all else (None, None)
                log_candidate_strips_3d(rec, base, strips, cost, admissible)

            self._once(("world", comp, str(show_all)), base, fan)
            if o.commands == "planned":
                series.add(p.plot_v(shown), mf.command.v)
                series.add(p.plot_w(shown), mf.command.w)
            terms = mf.terms if o.cost_terms == "weighted" else chosen_costs(plan)
            for t in (*plan.terms, "total"):
                series.add(p.plot_cost(shown, t), terms.get(t))
            series.add(p.plot_error(shown, "dv"), mf.dv)
            series.add(p.plot_error(shown, "dw"), mf.dw)
            series.add(p.plot_error(shown, "frechet"), mf.frechet)
        for stage in LATENCY_STAGES:
            series.add(p.plot_latency(stage), r.columns.get(f"latency/{stage}"))

    # end -----------------------------------------------------------------------------------
    def _mark_short_series(self, counts: dict[str, int]) -> None:
        """Markers on every series with at most `FEW_POINTS` values (e.g. a one-frame run)."""
        assert self.contents is not None
        styles = {}
        for var in self.variants:
            styles.update(series_styles(var.paths, self.contents))
        for entity, n in counts.items():
            if 0 < n <= FEW_POINTS:
                log_series_markers(self.rec, entity, styles.get(entity))

    def close(self, status: RunStatus, summary: RunSummary | None) -> None:
        """Flush the plots and rows, the part's end (blueprint, bookmarks, summary); finalise
        the file."""
        if self.sink is None:
            return
        if self.series is not None:
            self.series.flush()
            self._mark_short_series(self.series.counts)
        if self.rows is not None:
            self.rows.flush()
        final = self.sink.close(self.part.close(self, status, summary))
        if summary is not None:
            summary.paths["rrd"] = str(final)
        self.sink = None
