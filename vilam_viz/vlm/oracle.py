"""The ground-truth frontier oracles, stand-ins for the VLM on synthetic recordings: `oracle-gt-v1`
(people only, `vlm.people_oracle`) and `oracle-scene-v1` (`vlm.scene_oracle`), chosen by `OracleConfig.model`."""

from __future__ import annotations

from typing import TYPE_CHECKING

from vilam_viz.groundtruth import GroundTruth
from vilam_viz.vlm.config import FrontierConfig, OracleConfig
from vilam_viz.vlm.frontiers import FrontierScores
from vilam_viz.vlm.people_oracle import oracle_scores_people, people_in_robot_frame
from vilam_viz.vlm.scene_oracle import scene_scores

if TYPE_CHECKING:
    from vilam_viz.camera import CameraModel

__all__ = [
    "ORACLE_PROMPT_VERSION",
    "oracle_scores",
]

ORACLE_PROMPT_VERSION = (
    "none"  # the oracle reads no prompt; kept so oracle and VLM share one cache key
)


def oracle_scores(
    gt: GroundTruth,
    frontier_cfg: FrontierConfig,
    cfg: OracleConfig,
    camera: CameraModel | None = None,
) -> FrontierScores:
    """P(f) for left, centre and right from ground truth, by the oracle `cfg.model` names:
    `oracle-gt-v1` (people only, `vlm.people_oracle`) or `oracle-scene-v1` (`vlm.scene_oracle`; it
    judges from what `camera` sees, default the simulator's camera)."""
    if cfg.model == "oracle-scene-v1":
        return scene_scores(gt, frontier_cfg, cfg, camera)
    pos, vel, radius = people_in_robot_frame(gt)
    return oracle_scores_people(pos, vel, radius, frontier_cfg, cfg)
