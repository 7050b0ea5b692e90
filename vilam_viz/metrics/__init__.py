"""Metrics stage: trajectory, attention-agreement and episode metrics on plain arrays."""

# No rerun, no torch: every function takes numpy arrays or small records and returns numbers (the
# layer table in docs/architecture.md). `viz/` logs what these return; `figures/` draws it.

from vilam_viz.metrics.attention import (
    AttentionAgreement,
    agreement,
    attention_cosine,
    difference_map,
    missed_attention,
    pair_key,
    pairwise_agreement,
    ssim,
)
from vilam_viz.metrics.config import EpisodeMetricsConfig, MetricsConfig
from vilam_viz.metrics.episode import (
    EpisodeMetrics,
    EpisodeTrace,
    aggregate_episodes,
    episode_metrics,
)
from vilam_viz.metrics.frechet import discrete_frechet, discrete_frechet_batch
from vilam_viz.metrics.summary import Bookmark, FrameTable, json_safe, summarize_series
from vilam_viz.metrics.trajectory import (
    FutureFrechetQueue,
    ScoredFrame,
    command_error,
    human_future_path,
    path_length,
    rollout_frechet,
    rollout_frechets,
    to_robot_frame,
    to_world_frame,
)

__all__ = [
    "AttentionAgreement",
    "Bookmark",
    "EpisodeMetrics",
    "EpisodeMetricsConfig",
    "EpisodeTrace",
    "FrameTable",
    "FutureFrechetQueue",
    "MetricsConfig",
    "ScoredFrame",
    "aggregate_episodes",
    "agreement",
    "attention_cosine",
    "command_error",
    "difference_map",
    "discrete_frechet",
    "discrete_frechet_batch",
    "episode_metrics",
    "human_future_path",
    "json_safe",
    "missed_attention",
    "pair_key",
    "pairwise_agreement",
    "path_length",
    "rollout_frechet",
    "rollout_frechets",
    "ssim",
    "summarize_series",
    "to_robot_frame",
    "to_world_frame",
]
