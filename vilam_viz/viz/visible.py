"""Candidates visible at every speed: for display only, each rollout continued on its own arc until
the camera sees it."""

# Candidates visible at every speed: a slow rollout (0.3 m/s for 3 s) ends before the first ground
# the camera sees (about 1.4 m ahead for the D435i mount), so it would not be drawn at all. For
# display only, each rollout is continued on its own arc (same v and ω) until its path is `reach_m`
# longer than the distance to the first visible ground; the planner's costs are not touched. A tight
# turn (radius under that distance) never reaches the visible ground and stays undrawn, which is
# where it goes. `planned` tells the planner's points from the continuation.

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.viz.inputs import CandidateSet
from vilam_viz.viz.log_camera import decimate_indices


@dataclass(frozen=True)
class DisplayRollouts:
    """Rollouts for drawing: `pixels` (N, T', 2) and `valid` (N, T') as the planner's, plus the
    continuation; `planned` (N, T') True where a point is the planner's own rollout."""

    pixels: np.ndarray
    valid: np.ndarray
    planned: np.ndarray
    extended: int  # how many candidates were continued


def first_visible_ground(camera: CameraModel) -> float:
    """Distance ahead (robot x, m) of the nearest ground point the image shows, at its centre
    column; inf when the bottom row sees no ground (`CameraModel.first_visible_ground_m`)."""
    return camera.first_visible_ground_m


def _project(
    camera: CameraModel, xy: np.ndarray, max_points: int | None, full_row: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, T, 2) ground points: all, or only the `max_points`-thinned columns
    (`decimate_indices`) and every column of `full_row` (elsewhere 0 and not valid)."""
    if max_points is None or xy.shape[1] <= max_points:
        return camera.project_ground(xy)
    uv = np.zeros(xy.shape, np.float64)
    ok = np.zeros(xy.shape[:2], bool)
    cols = decimate_indices(xy.shape[1], max_points)
    uv[:, cols], ok[:, cols] = camera.project_ground(xy[:, cols])
    if full_row is not None:
        uv[full_row], ok[full_row] = camera.project_ground(xy[full_row])
    return uv, ok


def extend_to_visible(
    trajectories: np.ndarray,
    camera: CameraModel,
    *,
    reach_m: float = 1.0,
    max_steps: int = 2000,
    max_points: int | None = None,
    full_row: int | None = None,
) -> DisplayRollouts:
    """Continue each (N, T, 2+) robot-frame rollout (x, y, yaw) along its last step's arc until
    its path has gone `reach_m` past the first visible ground; project everything (or only what
    is drawn: the `max_points`-thinned columns and all of `full_row`, the chosen one)."""
    traj = np.asarray(trajectories, dtype=np.float64)
    n, t = traj.shape[:2]
    if n == 0 or t < 3:
        uv, ok = _project(camera, traj[..., :2], max_points, full_row)
        return DisplayRollouts(uv, ok, np.ones((n, t), bool), 0)
    target = first_visible_ground(camera) + reach_m
    step = np.linalg.norm(np.diff(traj[:, :, :2], axis=1), axis=2)  # (N, T-1)
    length = np.linalg.norm(traj[:, 0, :2], axis=1) + step.sum(axis=1)  # from the robot
    ds = step[:, -1]
    if traj.shape[2] > 2:
        yaw = traj[:, :, 2]
    else:  # heading of each step (x, y only)
        d = np.diff(traj[:, :, :2], axis=1)
        yaw = np.arctan2(d[..., 1], d[..., 0])
    dyaw = np.angle(np.exp(1j * (yaw[:, -1] - yaw[:, -2])))  # turn per step, wrapped
    # forward progress only: a candidate that stops or turns on the spot is not continued
    need = np.where(
        (ds > 1e-6) & np.isfinite(target) & (length < target),
        np.ceil((target - length) / np.maximum(ds, 1e-9)),
        0,
    )
    k = int(min(max_steps, need.max(initial=0)))
    if k == 0:
        uv, ok = _project(camera, traj[..., :2], max_points, full_row)
        return DisplayRollouts(uv, ok, np.ones((n, t), bool), 0)
    j = np.arange(1, k + 1)[None, :]  # (1, K)
    heading = yaw[:, -1:] + dyaw[:, None] * j  # (N, K) heading after each extra step
    # mid-point heading of each step integrates the arc exactly for constant v and ω
    mid = heading - dyaw[:, None] / 2
    x = traj[:, -1:, 0] + np.cumsum(ds[:, None] * np.cos(mid), axis=1)
    y = traj[:, -1:, 1] + np.cumsum(ds[:, None] * np.sin(mid), axis=1)
    keep = j <= need[:, None]  # (N, K) only as far as each candidate needs
    ext = np.stack([x, y], axis=-1)
    xy = np.concatenate([traj[:, :, :2], ext], axis=1)
    uv, ok = _project(camera, xy, max_points, full_row)
    ok[:, t:] &= keep
    planned = np.zeros(ok.shape, bool)
    planned[:, :t] = True
    return DisplayRollouts(uv, ok, planned, int((need > 0).sum()))


def visible_candidates(
    candidates: CandidateSet | None,
    camera: CameraModel | None,
    reach_m: float | None = 1.0,
    *,
    drawn_points: int | None = None,
) -> CandidateSet | None:
    """`candidates` with their rollouts continued into view for drawing (see the module
    docstring); unchanged without a camera, without trajectories, or with `reach_m` None."""
    # `drawn_points`: the `max_points` that `log_candidates_2d` will thin to; a continued set then
    # holds pixels only where it draws (those columns, the chosen candidate in full), the rest
    # not valid, which saves projecting the continuation's hundreds of poses nobody sees.
    if candidates is None or camera is None or reach_m is None:
        return candidates
    if candidates.trajectories is None or candidates.trajectories.shape[2] < 2:
        return candidates
    shown = extend_to_visible(
        candidates.trajectories,
        camera,
        reach_m=reach_m,
        max_points=drawn_points,
        full_row=candidates.chosen,
    )
    if shown.extended == 0:
        return candidates
    return CandidateSet(
        pixels=shown.pixels,
        valid=shown.valid,
        cost=candidates.cost,
        admissible=candidates.admissible,
        chosen=candidates.chosen,
        trajectories=candidates.trajectories,
    )
