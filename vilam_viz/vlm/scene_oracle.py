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
#
# Cost: the replay asks it every 0.25 s, so what depends only on the settings and the camera (the
# grid's per-cell polar geometry, masks, boxes) is computed once per (settings, camera) in
# `_Setup`, and every number a call computes comes from the same operations on the same values as
# the first, plain implementation did (bitwise the same results; tests/vlm/
# test_scene_oracle_reference.py pins the restructured parts to plain references).

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import chain

import cv2
import numpy as np

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.geometry import robot_frame_xy
from vilam_viz.groundtruth import GroundTruth
from vilam_viz.vlm.config import FrontierConfig, OracleConfig, SceneOracleConfig
from vilam_viz.vlm.frontiers import Frontier, FrontierScores, frontiers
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
        return mask.view(bool)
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
    # (the next vertex: np.roll(., -1), the same contiguous copy without its overhead)
    x_next, y_next = np.concatenate((x[1:], x[:1])), np.concatenate((y[1:], y[:1]))
    area = 0.5 * abs(float(np.dot(x, y_next) - np.dot(y, x_next)))
    edges = poly_xy - np.concatenate((poly_xy[1:], poly_xy[:1]))
    perimeter = float(np.linalg.norm(edges, axis=1).sum())
    if 2 * area < 2 * grid.cell * perimeter:  # thinner than two cells (a fence): keep it unbroken
        cv2.polylines(mask, [pts], True, 1, 1, lineType=cv2.LINE_8, shift=shift)
    return mask.view(bool)  # 0 or 1


class _Setup:
    """What a call depends on only through the configs and the camera, computed once per
    (frontier config, scene config, camera) and cached: the grid, every cell's polar geometry
    seen from the camera, the band and frontier masks, the dead-end boxes."""

    # Every array here is what the per-call code computed for each obstacle cell, computed once for
    # every cell of the grid by the same numpy operations on the same contiguous (n,) layouts, so
    # a call's results are bitwise those of computing it per cell.

    def __init__(self, fr: FrontierConfig, sc: SceneOracleConfig, camera: CameraModel) -> None:
        # a copy: the cache is keyed on the camera's values at the call that built it
        camera = CameraModel(
            camera.width, camera.height, camera.K.copy(), camera.R.copy(), camera.t.copy()
        )
        self.cam = camera
        grid = self.grid = _grid(fr, sc)
        ii, jj = np.divmod(np.arange(grid.rows * grid.cols), grid.cols)
        self.cell_x, self.cell_y = grid.xs[ii], grid.ys[jj]  # (n,) robot-frame cell centres
        # the polar z-buffer's layout (see `_Occlusion`)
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
        x, y = self.cell_x - camera.t[0], self.cell_y - camera.t[1]
        r, az = np.hypot(x, y), np.arctan2(y, x)
        half = grid.cell / np.sqrt(2)  # half the cell diagonal
        # a cell's highest elevation seen from the camera: its near edge if taller than the
        # camera, its far edge if lower (`_Occlusion` takes the arctangents per height)
        self.r_near, self.r_far = np.maximum(r - half, 1e-3), r + half
        self.span = np.arctan2(half, np.maximum(r, 1e-3))  # angular half-width of the cell
        # only cells ahead of the camera whose azimuth reaches the image's can hide anything
        # in it (a ray keeps its azimuth)
        self.keep = (x > 0) & (np.abs(az - yaw) <= half_fov + pad + self.span)
        self.kr = np.clip(((r + half) / self.dr).astype(np.int64), 0, self.n_r - 1)
        self.ka = np.round((az - self.az0) / self.daz).astype(np.int64)
        # azimuth bins a cell covers: offsets o with |o| * daz <= span + daz / 2; o * daz grows
        # with o, so they are -m..m with m the last o that passes
        # (the code this replaced capped m per obstacle at ceil(max span / daz), at most n_az:
        # never below a cell's own m, so no cap is needed)
        offsets = np.arange(self.n_az + 1) * self.daz
        m = np.searchsorted(offsets, self.span + self.daz / 2, side="right") - 1
        self.a_first, self.n_cover = self.ka - m, 2 * m + 1  # first bin, bins covered
        self.a_last = self.ka + m
        # an obstacle cell's own visibility: hidden by what ends `exclude` before it
        self.exclude = grid.cell * 0.75 * np.sqrt(2)
        self.r = r
        kr_vis = np.floor((r - self.exclude) / self.dr).astype(np.int64) - 1
        self.vis_ok = (kr_vis >= 0) & (self.ka >= 0) & (self.ka < self.n_az)
        self.vis_j = np.minimum(kr_vis, self.n_r - 1)
        self._in_image: dict[float, np.ndarray] = {}
        self._in_image_any: dict[tuple[float, ...], np.ndarray] = {}

        xs, ys = grid.xs, grid.ys
        band = np.zeros((grid.rows, grid.cols), dtype=bool)
        half_band = fr.center_width / 2 + fr.side_width + sc.lookahead_side_m
        band[(xs >= fr.near) & (xs < fr.far + sc.lookahead_m)] = True
        band[:, np.abs(ys) > half_band] = False
        self.band = band.reshape(-1)
        # each frontier's rows and columns (xs and ys grow, so each is one run: a slice)
        self.lanes = [
            (_run((xs >= f.x0) & (xs < f.x1)), _run((ys >= f.y0) & (ys < f.y1)))
            for f in frontiers(fr)
        ]
        # each lane term when no visible cell blocks any column of the frontier
        self.open_lane = [
            _passage_term(_lane_gap(np.zeros(cols.stop - cols.start, dtype=bool), grid.cell), sc)
            for _, cols in self.lanes
        ]
        self.disc = _disc(sc.robot_width_m / 2 / grid.cell)
        self.dead = [_DeadEndBox(grid, f, sc) for f in frontiers(fr)]

    def in_image_any(self, zs: tuple[float, ...]) -> np.ndarray:
        """(n,) bool: the cell centres raised to any of the heights zs project into the image."""
        hit = self._in_image_any.get(zs)
        if hit is None:
            hit = np.logical_or.reduce([self.in_image(z) for z in zs])
            if len(self._in_image_any) >= 64:
                self._in_image_any.clear()
            self._in_image_any[zs] = hit
        return hit

    def in_image(self, z: float) -> np.ndarray:
        """(n,) bool: the cell centres raised to height z project into the image."""
        hit = self._in_image.get(z)
        if hit is None:
            pts = np.stack([self.cell_x, self.cell_y, np.full(len(self.cell_x), z)], axis=-1)
            hit = self.cam.project(pts)[1]
            if len(self._in_image) >= 64:
                self._in_image.clear()
            self._in_image[z] = hit
        return hit


def _run(mask: np.ndarray) -> slice:
    """The slice of a mask's True entries, which are one run."""
    idx = np.flatnonzero(mask)
    return slice(int(idx[0]), int(idx[-1]) + 1) if len(idx) else slice(0, 0)


_SETUPS: dict[tuple[object, ...], _Setup] = {}


def _setup(fr: FrontierConfig, sc: SceneOracleConfig, camera: CameraModel) -> _Setup:
    """The cached `_Setup` of these settings and this camera (keyed on their values: a config
    changed in place gets its own)."""
    key = (
        fr.model_dump_json(),
        sc.model_dump_json(),
        camera.width,
        camera.height,
        camera.K.tobytes(),
        camera.R.tobytes(),
        camera.t.tobytes(),
    )
    hit = _SETUPS.get(key)
    if hit is None:
        hit = _Setup(fr, sc, camera)
        if len(_SETUPS) >= 8:
            _SETUPS.clear()
        _SETUPS[key] = hit
    return hit


class _Occlusion:
    """What the camera cannot see past the static obstacles, as a polar z-buffer: per azimuth and
    range bin, the highest elevation angle that obstacle cells up to that range reach, and the
    highest from any other obstacle than that one (so an obstacle never hides itself: the inner
    face of a long fence seen at a grazing angle stays visible)."""

    # Per bin: e1 the highest elevation of any cell reaching it, o1 that cell's obstacle (the
    # lowest index on a tie; -1: none), e2 the highest of any other obstacle. A cell reaches the
    # azimuth bins its angular width covers, at its far edge's range bin. Built one obstacle at a
    # time: its own per-bin maxima (np.maximum.at into a scratch buffer), merged into the running
    # (e1, o1, e2) on the bins it touched; the same as the lexsort over every (bin, elevation,
    # obstacle) entry it replaced (3x cheaper; tests/vlm/test_scene_oracle_reference.py pins it
    # to a per-bin loop). The arrays cover only the bounding box of the reachable bins (azimuth
    # rows a0.., range columns j0..j1); everything outside it is -inf. They are built when a
    # query first needs them: not at all when no query point lies in the box, or when the only
    # obstacle in it is the one asking.

    def __init__(self, setup: _Setup, cells: list[np.ndarray], heights: list[float]) -> None:
        s = self.setup = setup
        self.cam = s.cam
        self._kept = [flat[s.keep[flat]] for flat in cells]
        self._heights = heights
        some = [c for c in self._kept if len(c)]
        self._owners = {k for k, c in enumerate(self._kept) if len(c)}
        a0 = max(0, min((int(s.a_first[c].min()) for c in some), default=0))
        a1 = min(s.n_az, max((int(s.a_last[c].max()) + 1 for c in some), default=0))
        j0 = min((int(s.kr[c].min()) for c in some), default=0)
        j1 = max((int(s.kr[c].max()) + 1 for c in some), default=0)
        self._shape = (max(0, a1 - a0), max(0, j1 - j0))
        self._box = (a0, j0, j1)
        self._bins: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # built when asked
        self._cum: dict[int, np.ndarray] = {}

    def _build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(e1, o1, e2) over the box, (A, W) each."""
        if self._bins is not None:
            return self._bins
        s = self.setup
        a0, j0, _ = self._box
        w, n_bins = self._shape[1], self._shape[0] * self._shape[1]
        e1 = np.full(n_bins, -np.inf)
        o1 = np.full(n_bins, -1, dtype=np.int64)
        e2 = np.full(n_bins, -np.inf)
        own = np.full(n_bins, -np.inf)  # scratch: one obstacle's per-bin maxima
        for k, (c, h) in enumerate(zip(self._kept, self._heights, strict=True)):
            if len(c) == 0 or n_bins == 0:
                continue
            # a cell's highest elevation seen from the camera: its near edge if taller than the
            # camera, its far edge if lower (the larger of the two arctangents: atan2(dh, .)
            # falls with the distance for dh >= 0, rises for dh < 0)
            dh = h - s.hc
            elev = np.arctan2(dh, s.r_near[c]) if dh >= 0 else np.arctan2(dh, s.r_far[c])
            n = s.n_cover[c]
            base = (s.a_first[c] - a0) * w + (s.kr[c] - j0) - (np.cumsum(n) - n) * w
            b = np.repeat(base, n) + np.arange(int(n.sum())) * w
            ev = np.repeat(elev, n)
            inside = (b >= 0) & (b < n_bins)  # azimuth bins outside the buffer's
            if not inside.all():
                b, ev = b[inside], ev[inside]
            np.maximum.at(own, b, ev)
            t = np.flatnonzero(own > -np.inf)
            ek, cur = own[t], e1[t]
            own[t] = -np.inf
            up = ek > cur  # strictly: on a tie the lower obstacle index keeps the bin
            e2[t] = np.where(up, cur, np.maximum(e2[t], ek))
            o1[t] = np.where(up, k, o1[t])
            e1[t] = np.where(up, ek, cur)
        self._bins = (e1.reshape(self._shape), o1.reshape(self._shape), e2.reshape(self._shape))
        return self._bins

    def buffer(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(e1, o1, e2) over every (azimuth, range) bin, (A, R) each (for tests)."""
        s = self.setup
        a0, j0, j1 = self._box
        full = (
            np.full((s.n_az, s.n_r), -np.inf),
            np.full((s.n_az, s.n_r), -1, dtype=np.int64),
            np.full((s.n_az, s.n_r), -np.inf),
        )
        for dst, src in zip(full, self._build(), strict=True):
            dst[a0 : a0 + src.shape[0], j0:j1] = src
        return full

    def _block(self, owner: int) -> np.ndarray:
        """Per bin of the buffer, the highest elevation of any obstacle but `owner` up to that
        range."""
        cum = self._cum.get(owner)
        if cum is None:
            e1, o1, e2 = self._build()
            per_bin = np.where(o1 == owner, e2, e1) if owner >= 0 else e1
            cum = self._cum[owner] = np.maximum.accumulate(per_bin, axis=1)
        return cum

    def blocking_at(self, owner: int, a: np.ndarray, j: np.ndarray) -> np.ndarray:
        """(N,) per azimuth bin a and range bin j: the highest elevation of any obstacle but
        `owner` up to that range (-inf where none)."""
        out = np.full(len(a), -np.inf)
        if self._shape[0] * self._shape[1] == 0 or self._owners <= {owner}:
            return out  # no other obstacle reaches any bin
        a0, j0, j1 = self._box
        ab, jb = a - a0, j - j0
        inb = (ab >= 0) & (ab < self._shape[0]) & (jb >= 0)
        if inb.any():
            # beyond the buffer's last range column the maxima up to j stay those up to it
            out[inb] = self._block(owner)[ab[inb], np.minimum(jb[inb], j1 - j0 - 1)]
        return out

    def visible(self, pts: np.ndarray, exclude_m: float, owner: int = -1) -> np.ndarray:
        """(N,) bool: robot-frame points (N, 3) inside the image and not hidden by an obstacle
        (other than `owner`) ending more than `exclude_m` before them."""
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        s = self.setup
        _, in_image = self.cam.project(pts)
        d = pts[:, :2] - self.cam.t[:2]
        r = np.hypot(d[:, 0], d[:, 1])
        elev = np.arctan2(pts[:, 2] - s.hc, r)
        kr = np.floor((r - exclude_m) / s.dr).astype(np.int64) - 1
        ka = np.round((np.arctan2(d[:, 1], d[:, 0]) - s.az0) / s.daz).astype(np.int64)
        ok = (kr >= 0) & (ka >= 0) & (ka < s.n_az)
        hidden = np.zeros(len(pts), dtype=bool)
        a, j = ka[ok], np.minimum(kr[ok], s.n_r - 1)
        hidden[ok] = self.blocking_at(owner, a, j) > elev[ok]
        return in_image & ~hidden

    def cells_visible(self, c: np.ndarray, zs: np.ndarray, owner: int) -> np.ndarray:
        """(len(c),) bool: `visible` of obstacle `owner`'s cells (flat grid indices) at their
        centres raised to any height of zs, with the grid's `exclude`, from the cached
        per-cell geometry (the same numbers `visible` computes from the points)."""
        s = self.setup
        heights = tuple(float(z) for z in zs)
        if self._owners <= {owner}:  # nothing else can hide them
            return s.in_image_any(heights)[c]
        ok = np.flatnonzero(s.vis_ok[c])
        b = self.blocking_at(owner, s.ka[c[ok]], s.vis_j[c[ok]])
        some = b > -np.inf  # only these can be hidden
        if not some.any():
            return s.in_image_any(heights)[c]
        at, b = ok[some], b[some]
        r = s.r[c[at]]
        seen = np.zeros(len(c), dtype=bool)
        for z in heights:
            hidden = np.zeros(len(c), dtype=bool)
            hidden[at] = b > np.arctan2(np.full(len(r), z) - s.hc, r)
            seen |= s.in_image(z)[c] & ~hidden
        return seen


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


class _DeadEndBox:
    """One frontier's dead-end region (the frontier and its look-ahead box), cropped to its
    bounding box: the free mask is False outside the region, so the components inside the crop
    are those of the whole grid."""

    def __init__(self, grid: _Grid, f: Frontier, sc: SceneOracleConfig) -> None:
        xs, ys = grid.xs[:, None], grid.ys[None, :]
        in_frontier = (xs >= f.x0) & (xs < f.x1) & (ys >= f.y0) & (ys < f.y1)
        y_lo, y_hi = f.y0 - sc.lookahead_side_m, f.y1 + sc.lookahead_side_m
        x_end = f.x1 + sc.lookahead_m
        in_ahead = (xs >= f.x1) & (xs < x_end) & (ys >= y_lo) & (ys < y_hi)
        region = in_frontier | in_ahead
        first_row = int(np.argmax(in_frontier.any(axis=1)))
        rows_ahead = np.flatnonzero(in_ahead.any(axis=1))
        cols_ahead = np.flatnonzero(in_ahead.any(axis=0))
        exits = np.zeros_like(region)
        if len(rows_ahead) and len(cols_ahead):
            exits[rows_ahead[-1], cols_ahead] = True  # the far side of the look-ahead box
            exits[rows_ahead, cols_ahead[0]] = True  # its two lateral sides
            exits[rows_ahead, cols_ahead[-1]] = True
        self.rows = _run(np.asarray(region.any(axis=1)))
        self.cols = _run(np.asarray(region.any(axis=0)))
        self.region = region[self.rows, self.cols]
        self.exits = exits[self.rows, self.cols]
        inside = self.rows.start <= first_row < self.rows.stop
        self.first = first_row - self.rows.start if inside else None  # the near edge's row
        self.open = self.test(np.zeros_like(self.region))  # the answer with nothing in the way

    def test(self, inflated: np.ndarray) -> float:
        """1 when no free route leads from the near edge to an exit, given the crop of the
        inflated obstacles."""
        if self.first is None or self.region.size == 0:
            return 1.0  # no free cell on the near edge's row: no route starts
        free = self.region & ~inflated
        _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
        seeds = set(np.unique(labels[self.first][free[self.first]]).tolist())
        exit_labels = set(np.unique(labels[self.exits & free]).tolist())
        return 0.0 if seeds & exit_labels else 1.0


def _dead_end(setup: _Setup, occupied: np.ndarray) -> tuple[float, float, float]:
    """1 per frontier with no robot-sized route from its near edge out of the look-ahead box."""
    if not occupied.any():
        return setup.dead[0].open, setup.dead[1].open, setup.dead[2].open
    inflated = cv2.dilate(occupied.astype(np.uint8), setup.disc) > 0
    out: list[float] = []
    for d in setup.dead:
        crop = inflated[d.rows, d.cols]
        out.append(d.test(crop) if (crop & d.region).any() else d.open)
    return out[0], out[1], out[2]


def _obstacle_cells(gt: GroundTruth, grid: _Grid) -> tuple[list[np.ndarray], list[float]]:
    """Flat grid indices of the cells each static obstacle covers, with its height (obstacles
    covering none left out); every footprint is taken to the robot frame in one call."""
    obs = [ob for ob in gt.obstacles if len(ob.polygon) >= 2]
    if not obs:
        return [], []
    counts = np.array([len(ob.polygon) for ob in obs])
    coords = chain.from_iterable(chain.from_iterable(ob.polygon for ob in obs))
    xy = np.fromiter(coords, dtype=np.float64, count=2 * int(counts.sum())).reshape(-1, 2)
    x, y = robot_frame_xy(xy, gt.robot)
    starts = np.cumsum(counts) - counts
    # `_rasterise`'s own test of a footprint's bounding box against the grid, for all at once
    near = (
        (np.maximum.reduceat(x, starts) >= grid.x0)
        & (np.minimum.reduceat(x, starts) <= grid.x0 + grid.rows * grid.cell)
        & (np.maximum.reduceat(y, starts) >= grid.y0)
        & (np.minimum.reduceat(y, starts) <= grid.y0 + grid.cols * grid.cell)
    )
    cells: list[np.ndarray] = []
    heights: list[float] = []
    for i in np.flatnonzero(near):
        s, e = starts[i], starts[i] + counts[i]
        flat = np.flatnonzero(_rasterise(grid, np.stack([x[s:e], y[s:e]], axis=-1)))
        if len(flat):
            cells.append(flat)
            heights.append(float(obs[i].height))
    return cells, heights


def scene_terms(
    gt: GroundTruth,
    frontier_cfg: FrontierConfig,
    cfg: OracleConfig,
    camera: CameraModel | None = None,
) -> SceneTerms:
    """The four terms and P(f) of `oracle-scene-v1` for one frame (camera: the frame's; default the simulator's)."""
    cam = camera if camera is not None else default_camera()
    sc = cfg.scene
    setup = _setup(frontier_cfg, sc, cam)
    grid = setup.grid
    cells, heights = _obstacle_cells(gt, grid)
    occlusion = _Occlusion(setup, cells, heights)

    hazard_seen = np.zeros(grid.rows * grid.cols, dtype=bool)  # per cell (flat)
    obstacle_seen = np.zeros_like(hazard_seen)
    for k, (flat, h) in enumerate(zip(cells, heights, strict=True)):
        c = flat[setup.band[flat]]
        if len(c) == 0:
            continue
        zs = np.unique(np.array([min(0.02, h), h / 2, h]))
        vis = occlusion.cells_visible(c, zs, owner=k)
        target = hazard_seen if h < sc.hazard_height_m else obstacle_seen
        target[c[vis]] = True
    hazard_vis = hazard_seen.reshape(grid.rows, grid.cols)
    obstacle_vis = obstacle_seen.reshape(grid.rows, grid.cols)

    people = _visible_people_scores(gt, frontier_cfg, cfg, cam, occlusion)
    hazard: list[float] = []
    obstacle: list[float] = []
    classes = ((hazard_vis, hazard), (obstacle_vis, obstacle))
    seen = [bool(m.any()) for m, _ in classes]  # most frames see neither class at all
    for (rows, cols), open_lane in zip(setup.lanes, setup.open_lane, strict=True):
        for (vis_mask, acc), any_seen in zip(classes, seen, strict=True):
            blocked_cols = np.asarray(vis_mask[rows, cols].any(axis=0)) if any_seen else None
            if blocked_cols is None or not blocked_cols.any():
                acc.append(open_lane)
            else:
                acc.append(_passage_term(_lane_gap(blocked_cols, grid.cell), sc))
    dead = _dead_end(setup, hazard_vis | obstacle_vis)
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
