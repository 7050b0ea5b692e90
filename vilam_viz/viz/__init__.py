"""Viz stage: all Rerun logging (`RerunSink`, the one sink both drivers hand their records to),
the blueprint, entity paths (`paths.EntityPaths`), one `log_<kind>()` per kind of data."""

from vilam_viz.viz.blueprint import build_blueprint, camera_view
from vilam_viz.viz.contents import CameraPanel, CandidateSet, RunContents
from vilam_viz.viz.episode_view import EpisodePart, trial_blueprint
from vilam_viz.viz.log_camera import (
    encode_jpeg,
    jet_rgba,
    log_attention_overlay,
    log_camera_image,
    log_candidates_2d,
    log_polyline_2d,
)
from vilam_viz.viz.log_plots import (
    log_agreement,
    log_commands,
    log_cost_terms,
    log_errors,
    log_latency,
    log_scalar,
    log_series_styles,
)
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
)
from vilam_viz.viz.paths import FRAME_TIMELINE, ROS_TIME_TIMELINE, EntityPaths, variant_prefix
from vilam_viz.viz.replay_view import RRD_NAME, ReplayPart, replay_sink, replay_sinks
from vilam_viz.viz.rerun_sink import DrawOptions, RerunSink
from vilam_viz.viz.sink import APPLICATION_ID, RrdSink, set_frame_time

__all__ = [
    "APPLICATION_ID",
    "FRAME_TIMELINE",
    "ROS_TIME_TIMELINE",
    "RRD_NAME",
    "CameraPanel",
    "CandidateSet",
    "DrawOptions",
    "EntityPaths",
    "EpisodePart",
    "PathTrail",
    "ReplayPart",
    "RerunSink",
    "RrdSink",
    "RunContents",
    "build_blueprint",
    "camera_view",
    "encode_jpeg",
    "jet_rgba",
    "log_agreement",
    "log_attention_overlay",
    "log_bookmark",
    "log_bookmarks",
    "log_camera_image",
    "log_candidates_2d",
    "log_candidates_3d",
    "log_commands",
    "log_cost_terms",
    "log_errors",
    "log_goal",
    "log_latency",
    "log_obstacles",
    "log_people",
    "log_polyline_2d",
    "log_polyline_3d",
    "log_robot_body",
    "log_robot_pose",
    "log_scalar",
    "log_scan",
    "log_series_styles",
    "log_summary",
    "log_world_axes",
    "replay_sink",
    "replay_sinks",
    "set_frame_time",
    "summary_markdown",
    "trial_blueprint",
    "variant_prefix",
]
