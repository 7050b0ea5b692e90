"""The open-loop part of `RerunSink` (`replay.rrd`): each ablation variant under `/runs/<variant>/`
on one timeline, the human's commands, map agreement, the attention probe, bookmarks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vilam_viz.core.records import FrameResult, RunInfo, RunStatus, RunSummary
from vilam_viz.core.sinks import ResultSink, ThreadedSink
from vilam_viz.geometry import to_world_frame
from vilam_viz.metrics import Bookmark, pair_key
from vilam_viz.metrics.probe import PROBE_CLASSES
from vilam_viz.replay.config import ReplayConfig
from vilam_viz.replay.describe import human_command_label, human_kind
from vilam_viz.rundirs import RRD_NAME
from vilam_viz.viz.blueprint import build_blueprint
from vilam_viz.viz.contents import CameraPanel, RunContents
from vilam_viz.viz.log_text import log_bookmark, log_bookmarks, log_summary, summary_markdown
from vilam_viz.viz.log_world import log_goal, log_obstacles
from vilam_viz.viz.rerun_sink import (
    LATENCY_STAGES,
    MEASURES,
    DrawOptions,
    RerunSink,
    Variant,
    cost_terms,
)

__all__ = ["RRD_NAME", "ReplayPart", "replay_sink", "replay_sinks"]


class ReplayPart:
    """What only a replay logs: variants, the human, agreement, probe, bookmarks, summaries."""

    def __init__(self, cfg: ReplayConfig) -> None:
        self.cfg = cfg
        rc = cfg.rerun
        self.options = DrawOptions(
            image=rc.image,
            image_scale=rc.image_scale,
            jpeg_quality=rc.jpeg_quality,
            alpha_max=rc.alpha_max,
            map_display_side=rc.map_display_side,
            max_candidates=rc.max_candidates,
            world_max_candidates=rc.world_max_candidates,
            world_candidates_method=rc.world_candidates_method,
            candidate_points=rc.candidate_points,
            candidates_reach_m=rc.candidates_reach_m,
            scan_points=rc.scan_points,
            trail_step_m=rc.trail_step_m,
        )
        names: list[str | None] = list(cfg.run_variants) or [None]
        self.variants = [Variant(v, cfg.variants[v] if v else {}) for v in names]
        robot = cfg.methods.planners[next(iter(cfg.methods.planners))].robot
        self.robot_size = (robot.length, robot.width)
        self.v_range = (robot.v_min, robot.v_max)
        self._pair_maps: dict[str, tuple[str, str]] = {}  # 'a_vs_b' -> (a, b)
        self._obstacles_logged = False
        self._xy_min = np.full(2, np.inf)
        self._xy_max = np.full(2, -np.inf)

    def recording(self, info: RunInfo) -> tuple[str, str]:
        """One recording id for all variants of a run (`<id>-<name>` for a single run)."""
        rec_id = (
            info.recording_id if self.cfg.run_variants else f"{info.recording_id}-{self.cfg.name}"
        )
        return rec_id, f"{self.cfg.name}: {Path(info.recording).name}"

    def contents(self, info: RunInfo, final: RerunSink | None) -> RunContents:
        """The configured panels and methods the run has; at the end the eye on what was drawn
        (the driven path, or the robot's assumed spot without odometry, and the goals)."""
        center, height = None, 25.0
        if final is not None and np.all(np.isfinite(self._xy_min)):
            c = (self._xy_min + self._xy_max) / 2
            extent = float(np.max(self._xy_max - self._xy_min)) + 8.0
            center, height = (float(c[0]), float(c[1])), max(10.0, 1.2 * extent)
        shown = [m for m in self.cfg.methods.run if m in info.methods]  # (vlm_online needs a VLM)
        maps = set(info.maps)
        panels = [
            CameraPanel(k, m if m in shown else None)
            for k, m in self.cfg.rerun.panels
            if k in maps or any(k in v for v in info.variants.values())
        ]
        self._pair_maps = {
            pair_key(a, b): (a, b) for a, b in self.cfg.agreement_pairs if a in maps and b in maps
        }
        return RunContents(
            panels=panels,
            methods=shown,
            has_human=True,
            cost_terms=cost_terms(),
            agreement_pairs=list(self._pair_maps),
            agreement_measures=MEASURES,
            error_metrics=("dv", "dw", "frechet"),
            latency_stages=LATENCY_STAGES,
            has_world=True,
            variants=list(self.cfg.run_variants),
            world_center=center,
            world_height=height,
            v_range=self.v_range,
            human_label=human_command_label(human_kind({"notes": info.notes})),
        )

    def _extend(self, xy: object) -> None:
        """Widen the area the top-down eye frames to include the point `xy`."""
        p = np.asarray(xy, dtype=np.float64)[:2]
        self._xy_min = np.minimum(self._xy_min, p)
        self._xy_max = np.maximum(self._xy_max, p)

    def open(self, sink: RerunSink) -> None:
        """A first summary per variant."""
        assert sink.info is not None
        notes = list(sink.info.notes)
        text = summary_markdown({}, title=f"{self.cfg.name}: replaying…", notes=notes)
        for var in self.variants:
            log_summary(sink.rec, var.paths.summary, text)

    def write(self, sink: RerunSink, r: FrameResult) -> None:
        """The goal, the obstacles once, the human's command, agreement, probe and bookmarks."""
        assert sink.sink is not None and sink.series is not None and sink.contents is not None
        assert r.step is not None
        rec, series, contents = sink.rec, sink.series, sink.contents
        first = self.variants[0].paths
        # without odometry the robot is assumed still at the origin (the inputs statement says so)
        pose = r.pose if r.pose is not None else (0.0, 0.0, 0.0)
        self._extend(pose)
        gt = r.frame.ground_truth
        if gt is not None and gt.obstacles and not self._obstacles_logged:
            log_obstacles(rec, first.obstacles, gt.obstacles)
            self._obstacles_logged = True
        if r.frame.goal is not None:
            world_goal = (r.frame.goal.x, r.frame.goal.y)
        else:
            world_goal = tuple(to_world_frame(r.goal, pose))
        self._extend(world_goal)  # the goal and its label stay inside the top-down view
        if sink.sink.changed(first.goal, np.round(world_goal, 2)):
            log_goal(rec, first.goal, world_goal)
        for var in self.variants:
            p = var.paths
            if r.human is not None:
                series.add(p.plot_v("human"), r.human.v)
                series.add(p.plot_w("human"), r.human.w)
            for pair in contents.agreement_pairs:
                a, b = self._pair_maps[pair]
                key = f"agreement/{pair_key(var.computed(a), var.computed(b))}"
                for m in MEASURES:
                    series.add(p.plot_agreement(pair, m), r.columns.get(f"{key}/{m}"))
            # the probe is per map, not per variant: logged once, under the first variant
            for name in r.step.maps if var is self.variants[0] else ():
                for c in PROBE_CLASSES:
                    key = f"probe/{name}/{c}"
                    if key in r.columns:
                        series.add(p.plot_probe(name, c), r.columns.get(key))
            mine = {var.computed(m) for m in contents.methods}
            for kind, text in r.events:
                if text.split(":", 1)[0] in mine:
                    log_bookmark(rec, p.bookmarks, f"{kind}: {text}")

    def _variant_marks(
        self, var: Variant, contents: RunContents, marks: list[Bookmark]
    ) -> list[Bookmark]:
        mine = {var.computed(m) for m in contents.methods} | {
            var.computed(panel.map_key) for panel in contents.panels
        }
        return [b for b in marks if b.metric.split("/", 1)[0] in mine]

    def _summary_text(
        self, var: Variant, info: RunInfo, contents: RunContents, summary: RunSummary
    ) -> str:
        keep: dict[str, dict[str, object]] = {}
        for shown in contents.methods:
            comp = var.computed(shown)
            for metric in ("dv", "dw", "frechet"):
                s = summary.summary.get(f"{comp}/{metric}")
                if s is not None:
                    label = shown if comp == shown else f"{shown} (= {comp})"
                    keep[f"{label} {metric}"] = s
        for pair in contents.agreement_pairs:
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
            *info.notes,
            "bookmarks: see the bookmarks tab (and metrics.json)",
        ]
        return summary_markdown(keep, title=title, notes=notes)

    def close(self, sink: RerunSink, status: RunStatus, summary: RunSummary | None) -> RunStatus:
        """The final blueprint (eye on the driven path), each variant's bookmarks and summary."""
        assert sink.sink is not None and sink.info is not None and sink.contents is not None
        rec, info, contents = sink.rec, sink.info, sink.contents
        if np.all(np.isfinite(self._xy_min)):
            sink.sink.send_blueprint(build_blueprint(self.contents(info, sink)))
        for var in self.variants:
            if status != "complete" and sink.sink.last_frame is not None and var.name:
                # (RrdSink notes it at the top-level /bookmarks, outside the variants' views)
                log_bookmark(
                    rec,
                    var.paths.bookmarks,
                    f"run {status} after frame {sink.sink.last_frame}",
                    level="ERROR",
                )
            if summary is not None:
                marks = self._variant_marks(var, contents, summary.bookmarks)
                log_bookmarks(rec, var.paths.bookmarks, marks)
                log_summary(
                    rec, var.paths.summary, self._summary_text(var, info, contents, summary)
                )
        return status


def replay_sink(path: Path, cfg: ReplayConfig) -> RerunSink:
    """A replay's Rerun sink writing `path`."""
    return RerunSink(Path(path), ReplayPart(cfg))


def replay_sinks(out_dir: Path, cfg: ReplayConfig) -> list[ResultSink]:
    """A replay's Rerun sink (`replay.rrd`, in a worker thread when `rerun.threaded`), if enabled."""
    if not cfg.rerun.enabled:
        return []
    sink = replay_sink(Path(out_dir) / RRD_NAME, cfg)
    return [ThreadedSink(sink) if cfg.rerun.threaded else sink]
