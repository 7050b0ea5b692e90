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
from vilam_viz.viz.contents import CandidateSet
from vilam_viz.viz.log_camera import decimate_indices

# Long continuations (a slow candidate needs hundreds of steps, most need few or none) are
# computed per group of similar need, and only the drawn points projected; short ones in one block.
_ONE_BLOCK = 3000  # candidates × steps up to which one block is cheaper
_MERGE_ELEMENTS = 1000  # continuation steps a group of candidates may compute in vain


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
    yaw, dyaw, ds, need = _continuation_need(traj, first_visible_ground(camera) + reach_m)
    k = int(min(max_steps, need.max(initial=0)))
    if k == 0:
        uv, ok = _project(camera, traj[..., :2], max_points, full_row)
        return DisplayRollouts(uv, ok, np.ones((n, t), bool), 0)
    total = t + k
    planned = np.zeros((n, total), bool)
    planned[:, :t] = True
    extended = int((need > 0).sum())
    if n * k <= _ONE_BLOCK:  # short continuations: one (N, K) block, the fewest numpy calls
        steps = _arc_steps(traj, yaw, dyaw, ds, slice(None), k)
        xy = np.concatenate([traj[:, :, :2], steps], axis=1)
        uv, ok = _project(camera, xy, max_points, full_row)
        ok[:, t:] &= np.arange(1, k + 1)[None, :] <= need[:, None]  # only as far as each needs
        return DisplayRollouts(uv, ok, planned, extended)
    if max_points is None or total <= max_points:  # everything is projected
        xy = np.zeros((n, total, 2))
        xy[:, :t] = traj[:, :, :2]
        for rows, steps in _continued(traj, yaw, dyaw, ds, need, k):
            xy[rows, t : t + steps.shape[1]] = steps
        uv, ok = camera.project_ground(xy)
        ok[:, t:] &= np.arange(1, k + 1)[None, :] <= need[:, None]
        return DisplayRollouts(uv, ok, planned, extended)
    uv, ok = _project_drawn(camera, traj, yaw, dyaw, ds, need, k, max_points, full_row)
    return DisplayRollouts(uv, ok, planned, extended)


def _continuation_need(
    traj: np.ndarray, target: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(yaw (N, T'), turn per step (N,), last step length (N,), steps each rollout needs (N,))
    for its path from the robot to reach `target` m; forward progress only: a candidate that
    stops or turns on the spot needs none."""
    step = np.linalg.norm(np.diff(traj[:, :, :2], axis=1), axis=2)  # (N, T-1)
    length = np.linalg.norm(traj[:, 0, :2], axis=1) + step.sum(axis=1)  # from the robot
    ds = step[:, -1]
    if traj.shape[2] > 2:
        yaw = traj[:, :, 2]
    else:  # heading of each step (x, y only)
        d = np.diff(traj[:, :, :2], axis=1)
        yaw = np.arctan2(d[..., 1], d[..., 0])
    dyaw = np.angle(np.exp(1j * (yaw[:, -1] - yaw[:, -2])))  # turn per step, wrapped
    need = np.where(
        (ds > 1e-6) & np.isfinite(target) & (length < target),
        np.ceil((target - length) / np.maximum(ds, 1e-9)),
        0,
    )
    return yaw, dyaw, ds, need


def _project_drawn(
    camera: CameraModel,
    traj: np.ndarray,
    yaw: np.ndarray,
    dyaw: np.ndarray,
    ds: np.ndarray,
    need: np.ndarray,
    k: int,
    max_points: int,
    full_row: int | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels and validity (N, T + k) of only what is drawn: the thinned columns of every
    candidate and the chosen one in full, projected as `_project` does (the same arrays, so the
    same pixels); past a candidate's need the points stay 0 and are never valid."""
    n, t = traj.shape[:2]
    total = t + k
    cols = decimate_indices(total, max_points)
    later = cols >= t
    at = np.zeros((n, len(cols), 2))
    at[:, ~later] = traj[:, cols[~later], :2]
    ext_cols = cols[later] - t  # column of each later thinned point in the continuation
    later_at = np.flatnonzero(later)
    row = None
    if full_row is not None:
        row = np.zeros((total, 2))
        row[:t] = traj[full_row, :, :2]
    for rows, steps in _continued(traj, yaw, dyaw, ds, need, k):
        reached = ext_cols < steps.shape[1]
        at[rows[:, None], later_at[reached][None, :]] = steps[:, ext_cols[reached]]
        if row is not None and full_row in rows:
            row[t : t + steps.shape[1]] = steps[int(np.flatnonzero(rows == full_row)[0])]
    uv = np.zeros((n, total, 2))
    ok = np.zeros((n, total), bool)
    uv[:, cols], ok[:, cols] = camera.project_ground(at)
    ok[:, cols[later]] &= (ext_cols + 1)[None, :] <= need[:, None]
    if row is not None and full_row is not None:
        uv[full_row], ok[full_row] = camera.project_ground(row)
        ok[full_row, t:] &= np.arange(1, k + 1) <= need[full_row]
    return uv, ok


def _continued(
    traj: np.ndarray,
    yaw: np.ndarray,
    dyaw: np.ndarray,
    ds: np.ndarray,
    need: np.ndarray,
    k: int,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each continued candidate's extra (x, y) steps, only as far as it needs (at most `k`):
    (rows, (len(rows), K_g, 2)) for groups of candidates whose needs share a power of two, each
    computed over its own longest need (about a fifth of the full (N, K) block on the sample
    replay). Every value is the one the full block gives: the same element-wise operations, and
    a running sum's first terms do not depend on the later ones."""
    go = np.flatnonzero(need > 0)
    go = go[np.argsort(need[go], kind="stable")]
    reach = np.minimum(need[go], k).astype(np.int64)
    # groups of needs within a power of two, then merged from the top while computing a lower
    # group over the higher one's need wastes fewer than _MERGE_ELEMENTS (a group's own numpy
    # calls cost about that much): one group when the needs are short, as most are
    cut = (np.flatnonzero(np.diff(np.floor(np.log2(reach)))) + 1).tolist()
    starts, ends = [0, *cut], [*cut, len(go)]
    g = len(starts) - 1
    while g > 0:  # merge group g - 1 into g (the higher need) while that is cheap
        lo_start, lo_end = starts[g - 1], ends[g - 1]
        waste = (lo_end - lo_start) * (int(reach[ends[g] - 1]) - int(reach[lo_end - 1]))
        if waste < _MERGE_ELEMENTS:
            starts[g] = lo_start
            del starts[g - 1], ends[g - 1]
        g -= 1
    return [  # at most ~11 groups, not per candidate
        (go[a:b], _arc_steps(traj, yaw, dyaw, ds, go[a:b], int(reach[b - 1])))
        for a, b in zip(starts, ends, strict=True)
    ]


def _arc_steps(
    traj: np.ndarray,
    yaw: np.ndarray,
    dyaw: np.ndarray,
    ds: np.ndarray,
    rows: np.ndarray | slice,
    kg: int,
) -> np.ndarray:
    """(len(rows), kg, 2) the first `kg` extra (x, y) steps of candidates `rows` along their
    last step's arc (constant step length `ds` and turn `dyaw`)."""
    j = np.arange(1, kg + 1)[None, :]  # (1, K_g)
    dy = dyaw[rows, None]
    heading = yaw[rows, -1:] + dy * j  # (n_g, K_g) heading after each extra step
    # mid-point heading of each step integrates the arc exactly for constant v and ω
    mid = heading - dy / 2
    step = ds[rows, None]
    steps = np.empty((*mid.shape, 2))
    steps[..., 0] = traj[rows, -1:, 0] + np.cumsum(step * np.cos(mid), axis=1)
    steps[..., 1] = traj[rows, -1:, 1] + np.cumsum(step * np.sin(mid), axis=1)
    return steps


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
