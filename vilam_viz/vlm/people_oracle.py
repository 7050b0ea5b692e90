"""The people-only ground-truth frontier oracle `oracle-gt-v1`: a stand-in for the VLM on synthetic
recordings."""

# The people-only ground-truth frontier oracle `oracle-gt-v1`: a stand-in for the VLM on synthetic
# recordings (`vlm.oracle.oracle_scores` dispatches to it or to `vlm.scene_oracle`).
#
# It is NOT a VLM. It reads the simulator's ground truth (people in the world frame with their
# velocities) and scores each frontier by how surely a person will occupy it within the horizon:
#
# - each person moves at constant velocity; positions are sampled every `dt_s` from now to the
#   horizon; the frontiers stay where they are now on the ground (fixed in the current robot frame,
#   since the question is about the ground the camera sees now);
# - occupancy of person i at time τ is 1 when their disc (radius r_i) touches the rectangle and
#   fades linearly to 0 over `margin` metres beyond it (personal space);
# - that occupancy is weighted by a confidence falling linearly from 1 now to
#   `discount_at_horizon` at the horizon (constant-velocity prediction grows less certain);
# - p_i = the maximum weighted occupancy over the horizon; P(f) = 1 − Π_i (1 − p_i), a noisy-OR,
#   so two people who each might arrive make a frontier more likely crowded than one.

from __future__ import annotations

from functools import lru_cache

import numpy as np

from vilam_viz.geometry import rotate_to_robot, to_robot_frame
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.vlm.config import FrontierConfig, OracleConfig
from vilam_viz.vlm.frontiers import FrontierScores, frontiers


def people_in_robot_frame(gt: GroundTruth) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 2) positions, (N, 2) velocities and (N,) radii of the people, in the robot frame."""
    if not gt.people:
        z = np.zeros((0, 2))
        return z, z, np.zeros(0)
    a = np.array([(q.x, q.y, q.vx, q.vy, q.radius) for q in gt.people], dtype=np.float64)
    r = np.ascontiguousarray(a[:, 4])
    return to_robot_frame(a[:, :2], gt.robot), rotate_to_robot(a[:, 2:4], float(gt.robot[2])), r


@lru_cache(maxsize=16)
def _horizon(
    rects: tuple[tuple[float, float, float, float], ...],
    horizon: float,
    dt_s: float,
    discount: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T,) sample times, (T,) their weights and (F, 4) frontier rectangles (cached: keyed on
    the rectangles `frontiers` makes of the config, so no field of it can be left out)."""
    tau = np.linspace(0.0, horizon, max(2, round(horizon / dt_s) + 1))  # (T,)
    weight = 1.0 - (1.0 - discount) * tau / horizon  # (T,)
    out = np.array(rects, dtype=np.float64)  # (F, 4)
    for a in (tau, weight, out):
        a.setflags(write=False)
    return tau, weight, out


def oracle_scores_people(
    pos: np.ndarray,
    vel: np.ndarray,
    radius: np.ndarray,
    frontier_cfg: FrontierConfig,
    cfg: OracleConfig,
) -> FrontierScores:
    """`oracle-gt-v1`'s P(f) for robot-frame people (vectorised over people × times × frontiers)."""
    if len(pos) == 0:
        return FrontierScores(0.0, 0.0, 0.0)
    boxes = tuple((f.x0, f.x1, f.y0, f.y1) for f in frontiers(frontier_cfg))
    tau, weight, rects = _horizon(boxes, frontier_cfg.horizon_s, cfg.dt_s, cfg.discount_at_horizon)
    future = pos[:, None, :] + vel[:, None, :] * tau[None, :, None]  # (N, T, 2)
    px, py = future[..., 0, None], future[..., 1, None]  # (N, T, 1)
    dx = np.maximum(np.maximum(rects[:, 0] - px, px - rects[:, 1]), 0.0)  # (N, T, F)
    dy = np.maximum(np.maximum(rects[:, 2] - py, py - rects[:, 3]), 0.0)
    gap = np.hypot(dx, dy) - radius[:, None, None]  # (N, T, F) disc-to-rectangle distance
    if cfg.margin > 0:
        occ = np.clip(1.0 - gap / cfg.margin, 0.0, 1.0)
    else:
        occ = (gap <= 0).astype(np.float64)
    p_person = (occ * weight[None, :, None]).max(axis=1)  # (N, F)
    p = 1.0 - np.prod(1.0 - p_person, axis=0)  # (F,) noisy-OR over people
    return FrontierScores(*(float(x) for x in np.clip(p, 0.0, 1.0)))
