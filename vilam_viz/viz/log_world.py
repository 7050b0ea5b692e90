"""Logging of the top-down world view: the robot pose as a Transform3D on `/world/robot`, and the
scan, candidates and human future under it in the robot frame (x forward, y left)."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import rerun as rr

from vilam_viz.groundtruth import ObstacleGT, PersonGT
from vilam_viz.types import Pose2D
from vilam_viz.viz.contents import CandidateSet
from vilam_viz.viz.log_camera import (
    CHOSEN_RGBA,
    CLEAR,
    CLEAR_TREE,
    HUMAN_RGBA,
    decimate_indices,
    packed_candidate_colors,
    packed_rgba,
    solid_color,
)
from vilam_viz.viz.rows import Row, colors_u32, constant, floats, vec3s

if TYPE_CHECKING:
    from vilam_viz.viz.columns import Logs

__all__ = [
    "OBSTACLE_COLORS",
    "CandidateStrips3D",
    "PathTrail",
    "candidate_strips_3d",
    "log_candidate_strips_3d",
    "log_candidates_3d",
    "log_goal",
    "log_obstacles",
    "log_people",
    "log_polyline_3d",
    "log_robot_body",
    "log_robot_pose",
    "log_scan",
    "log_world_axes",
    "thin_candidates",
]

Z_GROUND = 0.02  # lift lines a little above the ground grid
OBSTACLE_COLORS: dict[str, tuple[int, int, int]] = {
    "curb": (255, 170, 0),
    "fence": (200, 120, 60),
    "wall": (170, 170, 170),
}
_STRIP3D = rr.components.LineStrip3DBatch._ARROW_DATATYPE  # list<fixed_size_list<float32>[3]>
_AXIS_ANGLE = rr.components.RotationAxisAngleBatch._ARROW_DATATYPE  # struct<axis, angle>
_Z_AXIS = pa.FixedSizeListArray.from_arrays(  # the rotation axis of every robot pose
    pa.array(np.array([0.0, 0.0, 1.0], dtype=np.float32), pa.float32()),
    type=_AXIS_ANGLE.field("axis").type,
)
PERSON_COLORS: dict[str, tuple[int, int, int]] = {
    "walking": (255, 80, 80),
    "standing": (255, 140, 100),
    "sitting": (220, 100, 180),
}


def _xyz(xy: np.ndarray, z: float = Z_GROUND) -> np.ndarray:
    p = np.asarray(xy, dtype=np.float32)
    return np.concatenate([p[..., :2], np.full((*p.shape[:-1], 1), z, dtype=np.float32)], axis=-1)


def _strips_3d(xyz: np.ndarray) -> pa.Array:
    """(N, T, 3) float32 as one Arrow LineStrip3D array (N strips of T points) in one step."""
    n, t = xyz.shape[:2]
    inner = vec3s(xyz)  # (LineStrip3D's points are Rerun's 3D vector type)
    offsets = pa.array(np.arange(0, n * t + 1, t, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, inner, type=_STRIP3D)


def log_world_axes(rec: rr.RecordingStream, entity: str = "/") -> None:
    """Static: the world is right-handed with z up (REP-103)."""
    rec.log(entity, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)


def log_robot_pose(rec: Logs, entity: str, pose: Pose2D | Sequence[float]) -> None:
    """The robot's pose as the Transform3D of `entity` (its children are in the robot frame)."""
    x, y, yaw = (float(v) for v in pose)
    angle = pa.array(np.array([yaw], dtype=np.float32), pa.float32())
    rec.log(
        entity,
        Row(
            rr.Transform3D,
            translation=vec3s([x, y, 0.0]),
            rotation_axis_angle=pa.StructArray.from_arrays(
                [_Z_AXIS, angle], fields=list(_AXIS_ANGLE)
            ),
        ),
    )


def log_robot_body(rec: rr.RecordingStream, entity: str, length: float, width: float) -> None:
    """Static: the robot's rectangular footprint, centred on its origin."""
    rec.log(
        entity,
        rr.Boxes3D(
            half_sizes=[[length / 2, width / 2, 0.2]],
            centers=[[0.0, 0.0, 0.2]],
            colors=[(90, 160, 255, 255)],
        ),
        static=True,
    )


def log_scan(
    rec: Logs,
    entity: str,
    points_xy: np.ndarray | None,
    *,
    max_points: int | None = None,
) -> None:
    """LiDAR returns (M, 2) in the robot frame; `max_points` keeps every k-th for size."""
    if points_xy is None:
        rec.log(entity, CLEAR)
        return
    pts = np.asarray(points_xy, dtype=np.float32).reshape(-1, 2)
    if max_points is not None and len(pts) > max_points:
        pts = pts[:: int(np.ceil(len(pts) / max_points))]
    rec.log(
        entity,
        Row(
            rr.Points3D,
            positions=vec3s(_xyz(pts, 0.15)),
            radii=constant(rr.Points3D, "radii", 0.04),
            colors=solid_color((255, 255, 120, 255)),
        ),
    )


def thin_candidates(n: int, max_candidates: int | None, keep: int | None = None) -> np.ndarray:
    """Evenly spaced indices of at most `max_candidates` of n candidates, `keep` always included
    (read-only: the same few arrays every frame, computed once)."""
    return _thin_candidates(int(n), max_candidates, None if keep is None else int(keep))


@functools.lru_cache(maxsize=1024)
def _thin_candidates(n: int, max_candidates: int | None, keep: int | None) -> np.ndarray:
    if max_candidates is None or n <= max_candidates:
        idx = np.arange(n)
    else:
        idx = np.round(np.linspace(0, n - 1, max_candidates)).astype(np.int64)
        if keep is not None:
            idx = np.append(idx, keep)
        idx = np.unique(idx)
    idx.setflags(write=False)
    return idx


@dataclass(frozen=True)
class CandidateStrips3D:
    """What `log_candidates_3d` draws of a candidate set, before its colours: the fan's
    strips (None: not drawn) with the candidates they show, and the chosen one's strip."""

    fan: pa.Array | None
    keep: np.ndarray | None  # the candidates of the fan's strips, in order
    chosen: pa.Array | None  # None: no chosen candidate


def candidate_strips_3d(
    candidates: CandidateSet,
    *,
    max_points: int | None = None,
    max_candidates: int | None = None,
    show_all: bool = True,
) -> CandidateStrips3D:
    """The strips `log_candidates_3d` draws of `candidates` (with trajectories): they depend on
    the rollouts alone, so a caller drawing the same rollouts with other costs makes them once."""
    traj = candidates.trajectories
    assert traj is not None
    fan = keep = None
    if show_all:
        idx = decimate_indices(traj.shape[1], max_points)
        keep = thin_candidates(len(candidates), max_candidates, candidates.chosen)
        fan = _strips_3d(_xyz(traj[keep][:, idx]))
    chosen = None
    if candidates.chosen is not None:
        chosen = _strips_3d(_xyz(traj[candidates.chosen])[None])
    return CandidateStrips3D(fan, keep, chosen)


def log_candidates_3d(
    rec: Logs,
    base: str,
    candidates: CandidateSet | None,
    *,
    max_points: int | None = None,
    max_candidates: int | None = None,
    show_all: bool = True,
    radius: float = 0.01,
    chosen_radius: float = 0.04,
    chosen_color: tuple[int, ...] = CHOSEN_RGBA,
) -> None:
    """Robot-frame rollouts at `base/candidates` (coloured like the camera view, inadmissible
    dimmed) and the chosen one at `base/chosen` in `chosen_color`."""
    # The fan of every candidate is the largest thing in a frame (N·T·12 bytes); `max_points` thins
    # each rollout, `max_candidates` keeps evenly spaced candidates, `show_all=False` logs only the
    # chosen one (e.g. for all methods but one). Clears when there is nothing to draw.
    if candidates is None or candidates.trajectories is None:
        rec.log(base, CLEAR_TREE)
        return
    strips = candidate_strips_3d(
        candidates, max_points=max_points, max_candidates=max_candidates, show_all=show_all
    )
    log_candidate_strips_3d(
        rec,
        base,
        strips,
        candidates.cost,
        candidates.admissible,
        radius=radius,
        chosen_radius=chosen_radius,
        chosen_color=chosen_color,
    )


def log_candidate_strips_3d(
    rec: Logs,
    base: str,
    strips: CandidateStrips3D,
    cost: np.ndarray | None,
    admissible: np.ndarray | None,
    *,
    radius: float = 0.01,
    chosen_radius: float = 0.04,
    chosen_color: tuple[int, ...] = CHOSEN_RGBA,
) -> None:
    """`log_candidates_3d` of strips made already (`candidate_strips_3d`), the fan coloured by
    the candidates' `cost` (N,) float64 and `admissible` (N,) bool (read only with a fan)."""
    if strips.fan is not None and strips.keep is not None:
        assert cost is not None and admissible is not None
        colors = packed_candidate_colors(cost, admissible)
        rec.log(
            f"{base}/candidates",
            Row(
                rr.LineStrips3D,
                strips=strips.fan,
                colors=colors_u32(colors[strips.keep]),
                radii=constant(rr.LineStrips3D, "radii", radius),
            ),
        )
    else:
        rec.log(f"{base}/candidates", CLEAR)
    if strips.chosen is None:
        rec.log(f"{base}/chosen", CLEAR)
    else:
        rec.log(
            f"{base}/chosen",
            Row(
                rr.LineStrips3D,
                strips=strips.chosen,
                colors=solid_color(tuple(chosen_color)),
                radii=constant(rr.LineStrips3D, "radii", chosen_radius),
            ),
        )


def log_polyline_3d(
    rec: Logs,
    entity: str,
    xy: np.ndarray | None,
    *,
    color: tuple[int, ...] = HUMAN_RGBA,
    radius: float = 0.03,
    static: bool = False,
) -> None:
    """A path (M, 2) on the ground plane (world frame, or robot frame under /world/robot)."""
    if xy is None or len(xy) < 2:
        rec.log(entity, CLEAR, static=static)
        return
    rec.log(
        entity,
        Row(
            rr.LineStrips3D,
            strips=_strips_3d(_xyz(xy)[None]),
            colors=solid_color(tuple(color)),
            radii=constant(rr.LineStrips3D, "radii", radius),
        ),
        static=static,
    )


def log_people(rec: Logs, entity: str, people: Sequence[PersonGT]) -> None:
    """Ground-truth people as discs of their radius, with velocity arrows at `entity/velocity`."""
    if not people:
        rec.log(entity, CLEAR_TREE)
        return
    xy = np.array([(p.x, p.y) for p in people], dtype=np.float32)
    vel = np.array([(p.vx, p.vy, 0.0) for p in people], dtype=np.float32)
    at = vec3s(_xyz(xy, 0.9))
    rec.log(
        entity,
        Row(
            rr.Points3D,
            positions=at,
            radii=floats([p.radius for p in people]),
            colors=colors_u32(
                packed_rgba([PERSON_COLORS.get(p.state, (255, 80, 80)) for p in people])
            ),
            labels=pa.array([f"{p.id} {p.state}" for p in people], pa.utf8()),
            show_labels=constant(rr.Points3D, "show_labels", False),
        ),
    )
    rec.log(
        f"{entity}/velocity",
        Row(
            rr.Arrows3D,
            vectors=vec3s(vel),
            origins=at,
            radii=constant(rr.Arrows3D, "radii", 0.03),
            colors=solid_color((255, 80, 80)),
        ),
    )


def log_obstacles(
    rec: rr.RecordingStream, entity: str, obstacles: Sequence[ObstacleGT], *, static: bool = True
) -> None:
    """Ground-truth obstacle footprints as closed outlines, coloured by kind (curbs stand out)."""
    if not obstacles:
        rec.log(entity, CLEAR, static=static)
        return
    strips = [_xyz(np.array([*o.polygon, o.polygon[0]], dtype=np.float32), 0.05) for o in obstacles]
    rec.log(
        entity,
        rr.LineStrips3D(
            strips,
            colors=[OBSTACLE_COLORS.get(o.kind, (200, 200, 200)) for o in obstacles],
            radii=0.03,
            labels=[o.kind for o in obstacles],
            show_labels=False,
        ),
        static=static,
    )


def log_goal(
    rec: rr.RecordingStream, entity: str, goal_xy: Sequence[float] | None, *, static: bool = False
) -> None:
    """The goal as a marked point in the world frame."""
    if goal_xy is None:
        rec.log(entity, CLEAR, static=static)
        return
    rec.log(
        entity,
        rr.Points3D(
            [[float(goal_xy[0]), float(goal_xy[1]), 0.1]],
            radii=0.25,
            colors=[(255, 215, 0)],
            labels=["goal"],
        ),
        static=static,
    )


class PathTrail:
    """The path driven so far, kept at `min_step` spacing (the newest point always included)."""

    # Logged as one growing strip per frame; consecutive rows share their prefix, which the file's
    # chunk compression stores cheaply, and spacing bounds the point count by path length.

    def __init__(self, min_step: float = 0.1) -> None:
        self.min_step = float(min_step)
        # the kept points in a growing float64 buffer (a sink asks for them every record: no
        # list of hundreds of tuples converted each time; the same values)
        self._buf = np.empty((64, 2), dtype=np.float64)
        self._n = 0
        self._last: tuple[float, float] | None = None
        self._head: tuple[float, float] | None = None

    def add(self, x: float, y: float) -> None:
        """Add the newest point (kept when at least `min_step` from the last kept one)."""
        p = (float(x), float(y))
        last = self._last
        if last is None or np.hypot(p[0] - last[0], p[1] - last[1]) >= self.min_step:
            if self._n == len(self._buf):
                self._buf = np.concatenate([self._buf, np.empty_like(self._buf)])
            self._buf[self._n] = p
            self._n += 1
            self._last = p
            self._head = None
        else:
            self._head = p

    @property
    def points(self) -> np.ndarray:
        """(K, 2) the kept points, the newest included."""
        head = self._head
        out = np.empty((self._n + (head is not None), 2), dtype=np.float64)
        out[: self._n] = self._buf[: self._n]
        if head is not None:
            out[self._n] = head
        return out

    def __len__(self) -> int:
        return self._n + (self._head is not None)
