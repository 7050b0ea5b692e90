"""The scene-aware frontier oracle `oracle-scene-v1`: a stand-in for the VLM on synthetic
recordings."""

# It is NOT a VLM. From the simulator's ground truth it scores, per frontier, the likelihood that
# driving into it is unsafe or will be crowded, judged only from what the camera sees at that frame:
# an obstacle cell or a person counts only if some sample point of it projects into the image and
# the ray from the camera to it is not blocked by a taller static obstacle (people do not occlude).
# Four terms, each in [0, 1]:
#
# - people t_p: today's crowding term (`oracle-gt-v1`, constant-velocity people over the horizon)
#   over the visible people only;
# - hazard t_h: static hazards below the LiDAR plane (height < `hazard_height_m`: curbs, steps);
# - obstacle t_o: every other static obstacle inside the frontier (fences, furniture, pillars);
# - dead end t_d: 1 when no robot-sized route leads from the frontier's near edge through the
#   frontier and out of the `lookahead_m` beyond it, past the visible obstacles (0 otherwise).
#
# t_h and t_o measure *passage*, not presence: g = the widest straight lane (along the robot's x)
# through the frontier, from `near` to `far`, that no visible cell of that class touches; the term
# is 1 for g <= robot width, 0 for g >= robot width + 2 * comfort, linear between. So a curb across
# a frontier scores 1, while a kerb running along its edge leaves a wide lane and scores 0.
#
# Combination (noisy-OR, as `oracle-gt-v1` combines people): P(f) = 1 - prod_k (1 - w_k * t_k). The
# paper asks the VLM, with chain of thought over "the image, social context, and visible
# pedestrians", how likely each frontier is to become crowded, and credits the VLM for seeing the
# low curb of its scenario 2 and the nested fence of scenario 3; a VLM asked whether a region is
# unsafe to drive into treats each of these cues as sufficient on its own, hence an OR of
# independent cues with a weight w_k for how surely the cue alone makes the region bad. The dead end
# weighs less by default (0.7): it is inferred about ground beyond the frontier.

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.geometry import to_robot_frame
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.vlm.config import FrontierConfig, OracleConfig, SceneOracleConfig
from vilam_viz.vlm.frontiers import FrontierScores, frontiers
from vilam_viz.vlm.people_oracle import oracle_scores_people, people_in_robot_frame

SCENE_ORACLE_MODEL = "oracle-scene-v1"
_PERSON_HEIGHTS = (0.3, 0.9, 1.5)  # m, sample points on a person (centre and both sides)


@dataclass(frozen=True)
class SceneTerms:
    """The four terms per frontier (left, centre, right) and the combined P(f)."""

    people: FrontierScores
    hazard: FrontierScores
    obstacle: FrontierScores
    dead_end: FrontierScores
    scores: FrontierScores

    def describe(self) -> str:
        """One line for an annotation's reasoning: each term per frontier."""

        def fmt(s: FrontierScores) -> str:
            return "/".join(f"{v:.2f}" for v in s)

        return (
            f"scene oracle (not a VLM), left/center/right: people {fmt(self.people)}, "
            f"hazard {fmt(self.hazard)}, obstacle {fmt(self.obstacle)}, "
            f"dead end {fmt(self.dead_end)}"
        )


@lru_cache(maxsize=1)
def default_camera() -> CameraModel:
    """The simulator's camera (every synthetic recording uses the default D435i mount)."""
    return CameraModel.from_config(CameraConfig())


@dataclass(frozen=True)
class _Grid:
    """A robot-frame ground grid: row i at x = x0 + (i + 0.5) * cell, column j at y = y0 + (j + 0.5) * cell."""

    x0: float
    y0: float
    cell: float
    rows: int
    cols: int

    @property
    def xs(self) -> np.ndarray:
        return self.x0 + (np.arange(self.rows) + 0.5) * self.cell

    @property
    def ys(self) -> np.ndarray:
        return self.y0 + (np.arange(self.cols) + 0.5) * self.cell

    def index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of (..., 2) points."""
        i = np.floor((xy[..., 0] - self.x0) / self.cell).astype(np.int64)
        j = np.floor((xy[..., 1] - self.y0) / self.cell).astype(np.int64)
        inside = (i >= 0) & (i < self.rows) & (j >= 0) & (j < self.cols)
        return np.clip(i, 0, self.rows - 1), np.clip(j, 0, self.cols - 1), inside


def _grid(fr: FrontierConfig, sc: SceneOracleConfig) -> _Grid:
    half = fr.center_width / 2 + fr.side_width + sc.lookahead_side_m + 0.5
    x1 = fr.far + sc.lookahead_m + 0.5
    rows = int(np.ceil(x1 / sc.cell_m))
    cols = int(np.ceil(2 * half / sc.cell_m))
    return _Grid(0.0, -half, sc.cell_m, rows, cols)


def _rasterise(grid: _Grid, poly_xy: np.ndarray) -> np.ndarray:
    """(rows, cols) bool: cells whose centre a robot-frame polygon covers; a polygon thinner than
    two cells also gets every cell its outline crosses, so a fence stays unbroken."""
    mask = np.zeros((grid.rows, grid.cols), dtype=np.uint8)
    lo, hi = poly_xy.min(axis=0), poly_xy.max(axis=0)
    if (
        hi[0] < grid.x0
        or lo[0] > grid.x0 + grid.rows * grid.cell
        or hi[1] < grid.y0
        or lo[1] > grid.y0 + grid.cols * grid.cell
    ):
        return mask.astype(bool)
    shift = 4
    # cv2 pixel (u, v) = (column, row); pixel centres sit at integer coordinates
    uv = np.stack(
        [(poly_xy[:, 1] - grid.y0) / grid.cell - 0.5, (poly_xy[:, 0] - grid.x0) / grid.cell - 0.5],
        axis=-1,
    )
    lim = 4 * max(grid.rows, grid.cols)
    pts = np.round(np.clip(uv, -lim, lim) * (1 << shift)).astype(np.int32)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=shift)
    x, y = poly_xy[:, 0], poly_xy[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    perimeter = float(np.linalg.norm(poly_xy - np.roll(poly_xy, -1, axis=0), axis=1).sum())
    if 2 * area < 2 * grid.cell * perimeter:  # thinner than two cells (a fence): keep it unbroken
        cv2.polylines(mask, [pts], True, 1, 1, lineType=cv2.LINE_8, shift=shift)
    return mask.astype(bool)


class _Occlusion:
    """What the camera cannot see past the static obstacles, as a polar z-buffer: per azimuth and
    range bin, the highest elevation angle that obstacle cells up to that range reach, and the
    highest from any other obstacle than that one (so an obstacle never hides itself: the inner
    face of a long fence seen at a grazing angle stays visible)."""

    def __init__(
        self, camera: CameraModel, grid: _Grid, cells: list[np.ndarray], heights: list[float]
    ) -> None:
        self.cam = camera
        self.hc = float(camera.t[2])
        self.dr = grid.cell
        self.daz = float(np.deg2rad(0.4))
        cx = float(camera.K[0, 2])
        half_fov = float(np.arctan2(max(cx, camera.width - cx), camera.K[0, 0]))
        yaw = float(np.arctan2(camera.R[1, 2], camera.R[0, 2]))  # optical axis in the robot frame
        pad = float(np.deg2rad(5.0))
        self.az0 = yaw - half_fov - pad
        self.n_az = int(np.ceil(2 * (half_fov + pad) / self.daz)) + 1
        r_max = float(np.hypot(grid.x0 + grid.rows * grid.cell, abs(grid.y0)) + 1.0)
        self.n_r = int(np.ceil(r_max / self.dr)) + 2
        n_bins = self.n_az * self.n_r
        bins, elevs, owners = [], [], []
        half = grid.cell / np.sqrt(2)  # half the cell diagonal
        for k, (ij, h) in enumerate(zip(cells, heights, strict=True)):
            x, y = grid.xs[ij[:, 0]] - camera.t[0], grid.ys[ij[:, 1]] - camera.t[1]
            r, az = np.hypot(x, y), np.arctan2(y, x)
            # a cell's highest elevation seen from the camera: its near edge if taller than the
            # camera, its far edge if lower; it hides what lies beyond its far edge
            elev = np.maximum(
                np.arctan2(h - self.hc, np.maximum(r - half, 1e-3)),
                np.arctan2(h - self.hc, r + half),
            )
            span = np.arctan2(half, np.maximum(r, 1e-3))  # angular half-width of the cell
            # only cells ahead of the camera whose azimuth reaches the image's can hide anything
            # in it (a ray keeps its azimuth)
            keep = (x > 0) & (np.abs(az - yaw) <= half_fov + pad + span)
            r, az, elev, span = r[keep], az[keep], elev[keep], span[keep]
            kr = np.clip(((r + half) / self.dr).astype(np.int64), 0, self.n_r - 1)
            ka = np.round((az - self.az0) / self.daz).astype(np.int64)
            kmax = min(int(np.ceil(float(span.max(initial=0.0)) / self.daz)), self.n_az)
            for o in range(-kmax, kmax + 1):
                m = (
                    (np.abs(o * self.daz) <= span + self.daz / 2)
                    & (ka + o >= 0)
                    & (ka + o < self.n_az)
                )
                bins.append((ka[m] + o) * self.n_r + kr[m])
                elevs.append(elev[m])
                owners.append(np.full(int(m.sum()), k))
        e1 = np.full(n_bins, -np.inf)
        o1 = np.full(n_bins, -1, dtype=np.int64)
        e2 = np.full(n_bins, -np.inf)
        b = np.concatenate(bins) if bins else np.zeros(0, dtype=np.int64)
        if len(b):
            e, ow = np.concatenate(elevs), np.concatenate(owners)
            order = np.lexsort((-e, b))
            b, e, ow = b[order], e[order], ow[order]
            first = np.r_[True, b[1:] != b[:-1]]
            e1[b[first]], o1[b[first]] = e[first], ow[first]
            other = ow != o1[b]
            bo, eo = b[other], e[other]
            first_o = np.r_[True, bo[1:] != bo[:-1]] if len(bo) else np.zeros(0, dtype=bool)
            e2[bo[first_o]] = eo[first_o]
        self.e1, self.o1, self.e2 = (a.reshape(self.n_az, self.n_r) for a in (e1, o1, e2))
        self._cum: dict[int, np.ndarray] = {}

    def _blocking(self, owner: int) -> np.ndarray:
        """(A, R): per bin, the highest elevation of any obstacle but `owner` up to that range."""
        cum = self._cum.get(owner)
        if cum is None:
            per_bin = np.where(self.o1 == owner, self.e2, self.e1) if owner >= 0 else self.e1
            cum = self._cum[owner] = np.maximum.accumulate(per_bin, axis=1)
        return cum

    def visible(self, pts: np.ndarray, exclude_m: float, owner: int = -1) -> np.ndarray:
        """(N,) bool: robot-frame points (N, 3) inside the image and not hidden by an obstacle
        (other than `owner`) ending more than `exclude_m` before them."""
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        _, in_image = self.cam.project(pts)
        d = pts[:, :2] - self.cam.t[:2]
        r = np.hypot(d[:, 0], d[:, 1])
        elev = np.arctan2(pts[:, 2] - self.hc, r)
        kr = np.floor((r - exclude_m) / self.dr).astype(np.int64) - 1
        ka = np.round((np.arctan2(d[:, 1], d[:, 0]) - self.az0) / self.daz).astype(np.int64)
        ok = (kr >= 0) & (ka >= 0) & (ka < self.n_az)
        a, j = ka[ok], np.minimum(kr[ok], self.n_r - 1)
        hidden = np.zeros(len(pts), dtype=bool)
        hidden[ok] = self._blocking(owner)[a, j] > elev[ok]
        return in_image & ~hidden


def _lane_gap(blocked_cols: np.ndarray, cell: float) -> float:
    """Width of the longest run of unblocked columns, m."""
    free = np.concatenate([[0], (~blocked_cols).astype(np.int8), [0]])
    edges = np.flatnonzero(np.diff(free))
    if len(edges) == 0:
        return 0.0
    return float((edges[1::2] - edges[::2]).max() * cell)


def _passage_term(gap: float, sc: SceneOracleConfig) -> float:
    need = sc.robot_width_m + 2 * sc.comfort_m
    if gap >= need:
        return 0.0
    if gap <= sc.robot_width_m:
        return 1.0
    return float((need - gap) / (need - sc.robot_width_m))


def _disc(radius_cells: float) -> np.ndarray:
    r = int(np.ceil(radius_cells))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    return (np.hypot(yy, xx) <= radius_cells + 1e-9).astype(np.uint8)


def _dead_end(
    grid: _Grid, occupied: np.ndarray, fr: FrontierConfig, sc: SceneOracleConfig
) -> tuple[float, float, float]:
    """1 per frontier with no robot-sized route from its near edge out of the look-ahead box."""
    inflated = cv2.dilate(occupied.astype(np.uint8), _disc(sc.robot_width_m / 2 / grid.cell)) > 0
    xs, ys = grid.xs[:, None], grid.ys[None, :]
    out: list[float] = []
    for f in frontiers(fr):
        in_frontier = (xs >= f.x0) & (xs < f.x1) & (ys >= f.y0) & (ys < f.y1)
        y_lo, y_hi = f.y0 - sc.lookahead_side_m, f.y1 + sc.lookahead_side_m
        x_end = f.x1 + sc.lookahead_m
        in_ahead = (xs >= f.x1) & (xs < x_end) & (ys >= y_lo) & (ys < y_hi)
        free = (in_frontier | in_ahead) & ~inflated
        _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
        first_row = int(np.argmax(in_frontier.any(axis=1)))
        seeds = set(np.unique(labels[first_row][free[first_row]]).tolist())
        rows_ahead = np.flatnonzero(in_ahead.any(axis=1))
        cols_ahead = np.flatnonzero(in_ahead.any(axis=0))
        exits = np.zeros_like(free)
        if len(rows_ahead) and len(cols_ahead):
            exits[rows_ahead[-1], cols_ahead] = True  # the far side of the look-ahead box
            exits[rows_ahead, cols_ahead[0]] = True  # its two lateral sides
            exits[rows_ahead, cols_ahead[-1]] = True
        exit_labels = set(np.unique(labels[exits & free]).tolist())
        out.append(0.0 if seeds & exit_labels else 1.0)
    return out[0], out[1], out[2]


def scene_terms(
    gt: GroundTruth,
    frontier_cfg: FrontierConfig,
    cfg: OracleConfig,
    camera: CameraModel | None = None,
) -> SceneTerms:
    """The four terms and P(f) of `oracle-scene-v1` for one frame (camera: the frame's; default the simulator's)."""
    cam = camera if camera is not None else default_camera()
    sc = cfg.scene
    grid = _grid(frontier_cfg, sc)
    masks: list[np.ndarray] = []
    heights: list[float] = []
    for ob in gt.obstacles:
        poly = to_robot_frame(np.asarray(ob.polygon, dtype=np.float64), gt.robot)
        if poly.shape[0] < 2:
            continue
        m = _rasterise(grid, poly)
        if m.any():
            masks.append(m)
            heights.append(float(ob.height))
    occlusion = _Occlusion(cam, grid, [np.argwhere(m) for m in masks], heights)

    xs, ys = grid.xs, grid.ys
    band = np.zeros((grid.rows, grid.cols), dtype=bool)
    half = frontier_cfg.center_width / 2 + frontier_cfg.side_width + sc.lookahead_side_m
    band[(xs >= frontier_cfg.near) & (xs < frontier_cfg.far + sc.lookahead_m)] = True
    band[:, np.abs(ys) > half] = False
    exclude = grid.cell * 0.75 * np.sqrt(2)
    hazard_vis = np.zeros_like(band)
    obstacle_vis = np.zeros_like(band)
    for k, (m, h) in enumerate(zip(masks, heights, strict=True)):
        ii, jj = np.nonzero(m & band)
        if len(ii) == 0:
            continue
        zs = np.unique(np.array([min(0.02, h), h / 2, h]))
        pts = np.concatenate(
            [np.stack([xs[ii], ys[jj], np.full(len(ii), z)], axis=-1) for z in zs]
        )  # (Z * K, 3)
        vis = occlusion.visible(pts, exclude, owner=k).reshape(len(zs), len(ii)).any(axis=0)
        target = hazard_vis if h < sc.hazard_height_m else obstacle_vis
        target[ii[vis], jj[vis]] = True

    people = _visible_people_scores(gt, frontier_cfg, cfg, cam, occlusion)
    hazard: list[float] = []
    obstacle: list[float] = []
    rows = lambda f: (xs >= f.x0) & (xs < f.x1)  # noqa: E731
    for f in frontiers(frontier_cfg):
        r, c = rows(f), (ys >= f.y0) & (ys < f.y1)
        for vis, acc in ((hazard_vis, hazard), (obstacle_vis, obstacle)):
            blocked_cols = np.asarray(vis[np.ix_(r, c)].any(axis=0))
            acc.append(_passage_term(_lane_gap(blocked_cols, grid.cell), sc))
    dead = _dead_end(grid, hazard_vis | obstacle_vis, frontier_cfg, sc)
    terms = np.array([people, hazard, obstacle, dead], dtype=np.float64)  # (4, 3)
    w = np.array([sc.w_people, sc.w_hazard, sc.w_obstacle, sc.w_dead_end])[:, None]
    p = 1.0 - np.prod(1.0 - np.clip(w * terms, 0.0, 1.0), axis=0)
    return SceneTerms(
        FrontierScores(*people),
        FrontierScores(*hazard),
        FrontierScores(*obstacle),
        FrontierScores(*dead),
        FrontierScores(*(float(x) for x in np.clip(p, 0.0, 1.0))),
    )


def _visible_people_scores(
    gt: GroundTruth,
    frontier_cfg: FrontierConfig,
    cfg: OracleConfig,
    camera: CameraModel,
    occlusion: _Occlusion,
) -> tuple[float, float, float]:
    """`oracle-gt-v1`'s people term over the people the camera sees (centre or either side)."""
    pos, vel, radius = people_in_robot_frame(gt)
    if len(pos) == 0:
        return 0.0, 0.0, 0.0
    ray = pos - camera.t[:2]
    side = np.stack([-ray[:, 1], ray[:, 0]], axis=-1)
    side /= np.maximum(np.linalg.norm(side, axis=-1, keepdims=True), 1e-9)
    offsets = np.array([-1.0, 0.0, 1.0])[None, :, None] * radius[:, None, None] * side[:, None]
    xy = pos[:, None, :] + offsets  # (N, 3, 2)
    pts = np.concatenate(
        [np.concatenate([xy, np.full((*xy.shape[:2], 1), z)], axis=-1) for z in _PERSON_HEIGHTS],
        axis=1,
    )  # (N, 9, 3)
    n = len(pos)
    vis = occlusion.visible(pts.reshape(-1, 3), 0.0).reshape(n, -1).any(axis=1)
    if not vis.any():
        return 0.0, 0.0, 0.0
    s = oracle_scores_people(pos[vis], vel[vis], radius[vis], frontier_cfg, cfg)
    return s.left, s.center, s.right


def scene_scores(
    gt: GroundTruth,
    frontier_cfg: FrontierConfig,
    cfg: OracleConfig,
    camera: CameraModel | None = None,
) -> FrontierScores:
    """P(f) of `oracle-scene-v1` (see the module docstring)."""
    return scene_terms(gt, frontier_cfg, cfg, camera).scores
