"""`oracle-scene-v1`'s restructured parts against straightforward references: the polar z-buffer
built bin by bin in Python, visibility, obstacle cells and dead ends as the full-grid code did."""

# The oracle's z-buffer is built with np.maximum.at over a bounding box and its per-cell geometry
# is cached; these references compute the same quantities the plain way (the definitions the
# lexsort version implemented), and every comparison is exact: bitwise equal floats, equal masks.

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.geometry import to_robot_frame
from vilam_viz.groundtruth import GroundTruth, ObstacleGT
from vilam_viz.sim.config import load_scenario
from vilam_viz.sim.world import build_world
from vilam_viz.vlm.config import FrontierConfig, OracleConfig
from vilam_viz.vlm.frontiers import frontiers
from vilam_viz.vlm.scene_oracle import (
    _dead_end,
    _disc,
    _Grid,
    _obstacle_cells,
    _Occlusion,
    _rasterise,
    _setup,
    scene_terms,
)

FR = FrontierConfig()
SCENE = OracleConfig(model="oracle-scene-v1")
CAM = CameraModel.from_config(CameraConfig())
PITCHED = CameraModel.from_config(CameraConfig(yaw=0.3, pitch=0.3, x=0.2, y=0.1, z=0.9))


def _reference_buffer(
    cam: CameraModel, grid: _Grid, cells: list[np.ndarray], heights: list[float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per (azimuth, range) bin: the highest elevation of any obstacle cell reaching it, the first
    obstacle (lowest index) reaching that elevation, and the highest of any other obstacle."""
    hc, dr, daz = float(cam.t[2]), grid.cell, float(np.deg2rad(0.4))
    cx = float(cam.K[0, 2])
    half_fov = float(np.arctan2(max(cx, cam.width - cx), cam.K[0, 0]))
    yaw = float(np.arctan2(cam.R[1, 2], cam.R[0, 2]))
    pad = float(np.deg2rad(5.0))
    az0 = yaw - half_fov - pad
    n_az = int(np.ceil(2 * (half_fov + pad) / daz)) + 1
    r_max = float(np.hypot(grid.x0 + grid.rows * grid.cell, abs(grid.y0)) + 1.0)
    n_r = int(np.ceil(r_max / dr)) + 2
    half = grid.cell / np.sqrt(2)
    entries: dict[tuple[int, int], list[tuple[float, int]]] = {}
    for k, (flat, h) in enumerate(zip(cells, heights, strict=True)):
        ii, jj = np.divmod(flat, grid.cols)
        x, y = grid.xs[ii] - cam.t[0], grid.ys[jj] - cam.t[1]
        r, az = np.hypot(x, y), np.arctan2(y, x)
        elev = np.maximum(
            np.arctan2(h - hc, np.maximum(r - half, 1e-3)), np.arctan2(h - hc, r + half)
        )
        span = np.arctan2(half, np.maximum(r, 1e-3))
        keep = (x > 0) & (np.abs(az - yaw) <= half_fov + pad + span)
        kmax = min(int(np.ceil(float(span[keep].max(initial=0.0)) / daz)), n_az)
        for i in np.flatnonzero(keep):
            kr = min(max(int((r[i] + half) / dr), 0), n_r - 1)
            ka = int(np.round((az[i] - az0) / daz))
            for o in range(-kmax, kmax + 1):
                if abs(o * daz) <= span[i] + daz / 2 and 0 <= ka + o < n_az:
                    entries.setdefault((ka + o, kr), []).append((float(elev[i]), k))
    e1 = np.full((n_az, n_r), -np.inf)
    o1 = np.full((n_az, n_r), -1, dtype=np.int64)
    e2 = np.full((n_az, n_r), -np.inf)
    for b, got in entries.items():
        top = max(e for e, _ in got)
        owner = min(k for e, k in got if e == top)
        e1[b], o1[b] = top, owner
        e2[b] = max((e for e, k in got if k != owner), default=-np.inf)
    return e1, o1, e2


def _reference_visible(
    cam: CameraModel,
    buf: tuple[np.ndarray, np.ndarray, np.ndarray],
    pts: np.ndarray,
    exclude_m: float,
    owner: int,
) -> np.ndarray:
    """Points in the image and not hidden by an obstacle but `owner` ending `exclude_m` before them."""
    e1, o1, e2 = buf
    n_az, n_r = e1.shape
    hc, dr, daz = float(cam.t[2]), SCENE.scene.cell_m, float(np.deg2rad(0.4))
    cx = float(cam.K[0, 2])
    half_fov = float(np.arctan2(max(cx, cam.width - cx), cam.K[0, 0]))
    az0 = float(np.arctan2(cam.R[1, 2], cam.R[0, 2])) - half_fov - float(np.deg2rad(5.0))
    blocking = np.maximum.accumulate(np.where(o1 == owner, e2, e1) if owner >= 0 else e1, axis=1)
    _, in_image = cam.project(pts)
    out = np.zeros(len(pts), dtype=bool)
    for i, (p, seen) in enumerate(zip(pts, in_image, strict=True)):
        dx, dy = p[0] - cam.t[0], p[1] - cam.t[1]
        r = float(np.hypot(dx, dy))
        kr = int(np.floor((r - exclude_m) / dr)) - 1
        ka = int(np.round((np.arctan2(dy, dx) - az0) / daz))
        hidden = 0 <= ka < n_az and kr >= 0
        hidden = hidden and bool(blocking[ka, min(kr, n_r - 1)] > np.arctan2(p[2] - hc, r))
        out[i] = bool(seen) and not hidden
    return out


def _reference_rasterise(grid: _Grid, poly_xy: np.ndarray) -> np.ndarray:
    """Cells whose centre the polygon covers, and for one thinner than two cells every cell its
    outline crosses (as first written, with np.roll)."""
    mask = np.zeros((grid.rows, grid.cols), dtype=np.uint8)
    lo, hi = poly_xy.min(axis=0), poly_xy.max(axis=0)
    x1, y1 = grid.x0 + grid.rows * grid.cell, grid.y0 + grid.cols * grid.cell
    if hi[0] < grid.x0 or lo[0] > x1 or hi[1] < grid.y0 or lo[1] > y1:
        return mask.astype(bool)
    u = (poly_xy[:, 1] - grid.y0) / grid.cell - 0.5
    v = (poly_xy[:, 0] - grid.x0) / grid.cell - 0.5
    lim = 4 * max(grid.rows, grid.cols)
    pts = np.round(np.clip(np.stack([u, v], axis=-1), -lim, lim) * 16).astype(np.int32)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=4)
    x, y = poly_xy[:, 0], poly_xy[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    perimeter = float(np.linalg.norm(poly_xy - np.roll(poly_xy, -1, axis=0), axis=1).sum())
    if 2 * area < 2 * grid.cell * perimeter:
        cv2.polylines(mask, [pts], True, 1, 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def _reference_dead_end(grid: _Grid, occupied: np.ndarray) -> tuple[float, ...]:
    """The dead-end term with connected components over the whole grid."""
    sc = SCENE.scene
    inflated = cv2.dilate(occupied.astype(np.uint8), _disc(sc.robot_width_m / 2 / grid.cell)) > 0
    xs, ys = grid.xs[:, None], grid.ys[None, :]
    out = []
    for f in frontiers(FR):
        in_frontier = (xs >= f.x0) & (xs < f.x1) & (ys >= f.y0) & (ys < f.y1)
        in_ahead = (
            (xs >= f.x1)
            & (xs < f.x1 + sc.lookahead_m)
            & (ys >= f.y0 - sc.lookahead_side_m)
            & (ys < f.y1 + sc.lookahead_side_m)
        )
        free = (in_frontier | in_ahead) & ~inflated
        _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
        first_row = int(np.argmax(in_frontier.any(axis=1)))
        seeds = set(labels[first_row][free[first_row]].tolist())
        rows, cols = np.flatnonzero(in_ahead.any(axis=1)), np.flatnonzero(in_ahead.any(axis=0))
        exits = np.zeros_like(free)
        exits[rows[-1], cols] = exits[rows, cols[0]] = exits[rows, cols[-1]] = True
        out.append(0.0 if seeds & set(labels[exits & free].tolist()) else 1.0)
    return tuple(out)


def _box(
    i: int, x: float, y: float, length: float, width: float, yaw: float, h: float
) -> ObstacleGT:
    c, s = math.cos(yaw), math.sin(yaw)
    corners = [(-length / 2, -width / 2), (length / 2, -width / 2), (length / 2, width / 2)]
    corners.append((-length / 2, width / 2))
    poly = [(x + c * u - s * v, y + s * u + c * v) for u, v in corners]
    return ObstacleGT(i, "box", poly, h)  # type: ignore[arg-type]


def _random_scene(rng: np.random.Generator) -> GroundTruth:
    """Boxes, fences and walls ahead of a robot at the origin; some are exact or shifted copies
    of another of the same height (ties in the z-buffer)."""
    obs: list[ObstacleGT] = []
    for i in range(int(rng.integers(1, 7))):
        if obs and rng.random() < 0.35:
            src = obs[int(rng.integers(len(obs)))]
            shift = 0.0 if rng.random() < 0.5 else float(rng.choice([0.05, 0.1, -0.05]))
            poly = [(px + shift, py) for px, py in src.polygon]
            obs.append(ObstacleGT(i, "box", poly, src.height))
            continue
        length, width = float(rng.uniform(0.05, 3.0)), float(rng.uniform(0.05, 1.0))
        h = float(rng.choice([0.12, 0.3, 0.6, 0.9, 2.0, float(rng.uniform(0.05, 3.0))]))
        x, y = float(rng.uniform(-0.5, 9.0)), float(rng.uniform(-5.0, 5.0))
        obs.append(_box(i, x, y, length, width, float(rng.uniform(-np.pi, np.pi)), h))
    return GroundTruth(0, "random", (0.0, 0.0, 0.0), (0.0, 0.0), None, [], obs)


def _scenario_scenes() -> list[GroundTruth]:
    """Each scenario's obstacles seen from its start and from 2, 4 and 6 m toward its goal."""
    out = []
    for n in (1, 2, 3, 4):
        world = build_world(load_scenario(n), 0)
        (x, y, _), (gx, gy) = world.start, world.goal
        yaw = math.atan2(gy - y, gx - x)
        for d in (0.0, 2.0, 4.0, 6.0):
            pose = (x + d * math.cos(yaw), y + d * math.sin(yaw), yaw)
            out.append(GroundTruth(0, world.name, pose, (0.0, 0.0), None, [], world.obstacles_gt()))
    return out


def _scenes() -> list[GroundTruth]:
    rng = np.random.default_rng(11)
    return _scenario_scenes() + [_random_scene(rng) for _ in range(14)]


@pytest.mark.parametrize("cam", [CAM, PITCHED], ids=["default", "turned"])
def test_z_buffer_and_visibility_equal_the_per_bin_reference(cam: CameraModel) -> None:
    setup = _setup(FR, SCENE.scene, cam)
    grid = setup.grid
    rng = np.random.default_rng(5)
    ties = 0
    for gt in _scenes():
        cells, heights = _obstacle_cells(gt, grid)
        occ = _Occlusion(setup, cells, heights)
        ref = _reference_buffer(cam, grid, cells, heights)
        got = occ.buffer()
        for a, b in zip(got, ref, strict=True):
            assert np.array_equal(a, b)
        e1, o1, e2 = ref
        ties += int(((e2 == e1) & (o1 >= 0)).sum())
        # points anywhere (in and out of the image, behind the camera, beyond the buffer)
        pts = np.column_stack(
            [rng.uniform(-1.0, 12.0, 300), rng.uniform(-7.0, 7.0, 300), rng.uniform(0.0, 3.0, 300)]
        )
        for owner in range(-1, len(cells)):
            for exclude in (0.0, setup.exclude):
                want = _reference_visible(cam, ref, pts, exclude, owner)
                assert np.array_equal(occ.visible(pts, exclude, owner), want)
        # an obstacle's own cells, as the oracle samples them
        for k, (flat, h) in enumerate(zip(cells, heights, strict=True)):
            c = flat[setup.band[flat]]
            zs = np.unique(np.array([min(0.02, h), h / 2, h]))
            ii, jj = np.divmod(c, grid.cols)
            at = [np.column_stack([grid.xs[ii], grid.ys[jj], np.full(len(c), z)]) for z in zs]
            want = np.zeros(len(c), dtype=bool)
            for p in at:
                want |= _reference_visible(cam, ref, p, setup.exclude, k)
            assert np.array_equal(occ.cells_visible(c, zs, k), want)
    assert ties > 0  # copies of an obstacle tie in every bin they share


def test_obstacle_cells_are_each_footprints_raster() -> None:
    grid = _setup(FR, SCENE.scene, CAM).grid
    for gt in _scenes():
        want = []
        for ob in gt.obstacles:
            poly = to_robot_frame(np.asarray(ob.polygon, dtype=np.float64), gt.robot)
            m = _reference_rasterise(grid, poly)
            assert np.array_equal(_rasterise(grid, poly), m)
            if m.any():
                want.append((np.flatnonzero(m), float(ob.height)))
        cells, heights = _obstacle_cells(gt, grid)
        assert heights == [h for _, h in want]
        assert all(np.array_equal(c, w) for c, (w, _) in zip(cells, want, strict=True))


def test_dead_end_on_cropped_components_equals_the_whole_grid() -> None:
    setup = _setup(FR, SCENE.scene, CAM)
    grid = setup.grid
    rng = np.random.default_rng(2)
    occupancies = [np.zeros((grid.rows, grid.cols), dtype=bool)]
    for _ in range(40):
        occ = np.zeros((grid.rows, grid.cols), dtype=np.uint8)
        for _ in range(int(rng.integers(1, 6))):
            p0 = (int(rng.integers(0, grid.cols)), int(rng.integers(0, grid.rows)))
            p1 = (int(rng.integers(0, grid.cols)), int(rng.integers(0, grid.rows)))
            cv2.line(occ, p0, p1, 1, int(rng.integers(1, 4)))
        occupancies.append(occ > 0)
    for gt in _scenario_scenes():  # the scenarios' footprints themselves
        occ = np.zeros(grid.rows * grid.cols, dtype=bool)
        for c in _obstacle_cells(gt, grid)[0]:
            occ[c] = True
        occupancies.append(occ.reshape(grid.rows, grid.cols))
    results = set()
    for occupied in occupancies:
        want = _reference_dead_end(grid, occupied)
        assert _dead_end(setup, occupied) == want
        results.add(want)
    assert len(results) > 1  # open and closed frontiers both occur


def test_the_cached_geometry_follows_a_changed_config() -> None:
    # a config changed in place after a call gets the new geometry, not the cached one
    gt = GroundTruth(
        0, "t", (0.0, 0.0, 0.0), (0.0, 0.0), None, [], [_box(0, 3.0, 0.9, 0.4, 0.6, 0.0, 0.9)]
    )
    cfg = OracleConfig(model="oracle-scene-v1")
    narrow = scene_terms(gt, FR, cfg, CAM)
    cfg.scene.robot_width_m = 1.2
    wide = scene_terms(gt, FR, cfg, CAM)
    assert wide == scene_terms(gt, FR, OracleConfig.model_validate(cfg.model_dump()), CAM)
    assert wide != narrow
