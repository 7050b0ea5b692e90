"""The planner's shortcuts equal the plain computation: exact grid, pruned outline reads, both
exact-test layouts, reused candidate grids and LiDAR results shared between planners."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.planning import DwaPlanner, PlannerConfig, PlanResult, RolloutCache, make_planner
from vilam_viz.planning import collision as collision_mod
from vilam_viz.planning.clearance import (
    footprint_clearance,
    footprint_clearance_min,
    outline_points,
)
from vilam_viz.planning.collision import DistanceGrid, Footprint, first_hits, grid_box
from vilam_viz.planning.rollout import rollout_grid, rollout_times
from vilam_viz.robot import RobotConfig
from vilam_viz.types import Twist2D

CAM = CameraModel.from_config(CameraConfig())


def _full_outline(x, y, c, s, body, grid, hit_step, reach, lo):  # type: ignore[no-untyped-def]
    """Every outline point of every near pose, one pose at a time (no pruning)."""
    n, t = x.shape
    out = np.zeros((n, t))
    ol = outline_points(body.half_length, body.half_width, grid.resolution)
    cols = grid.distance.shape[1]
    for i in range(n):
        for k in range(t):
            if k >= hit_step[i]:
                continue
            if lo[i * t + k] >= body.half_diagonal + reach:
                out[i, k] = reach
                continue
            px = x[i, k] + c[i, k] * ol[:, 0] - s[i, k] * ol[:, 1]
            py = y[i, k] + s[i, k] * ol[:, 0] + c[i, k] * ol[:, 1]
            col = np.rint((px - grid.origin[0]) / grid.resolution).astype(int)
            row = np.rint((py - grid.origin[1]) / grid.resolution).astype(int)
            out[i, k] = min(float(grid.distance.ravel()[row * cols + col].min()), reach)
    return out


def test_distance_grid_is_the_exact_transform_and_repeatable() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        pts = rng.uniform(-2.0, 2.0, (int(rng.integers(1, 300)), 2))
        lo, hi, res = np.array([-2.5, -2.5]), np.array([2.5, 2.5]), 0.05
        grid = DistanceGrid.build(pts, lo, hi, res)
        again = DistanceGrid.build(pts.copy(), lo, hi, res)
        np.testing.assert_array_equal(grid.distance, again.distance)
        rows, cols = grid.distance.shape
        cells = np.unique(np.rint((pts - lo) / res).astype(int), axis=0)
        gy, gx = np.mgrid[0:rows, 0:cols]
        d2 = np.min((gy[..., None] - cells[:, 1]) ** 2 + (gx[..., None] - cells[:, 0]) ** 2, -1)
        exact = np.sqrt(d2.astype(np.float64)).astype(np.float32) * np.float32(res)
        np.testing.assert_array_equal(grid.distance, exact)


@pytest.mark.parametrize("seed", range(12))
def test_pruned_clearance_equals_reading_every_outline_point(seed: int) -> None:
    rng = np.random.default_rng(seed)
    res = float(rng.choice([0.02, 0.05, 0.1]))
    body = Footprint.from_robot(RobotConfig(), 0.0)
    fp = Footprint.from_robot(RobotConfig(), 0.05)
    n_pts = int(rng.choice([5, 40, 400]))
    r, a = rng.uniform(0.9, 3.5, n_pts), rng.uniform(-np.pi, np.pi, n_pts)
    pts = np.stack([r * np.cos(a), r * np.sin(a)], 1)
    v_axis = np.linspace(0.0, 1.0, 6)
    w_axis = np.linspace(-1.5, 1.5, 9)
    xyz, c, s = rollout_grid(v_axis, w_axis, rollout_times(3.0, 20))
    assert c is not None and s is not None
    x, y, _ = xyz
    reach = float(rng.uniform(0.2, 1.0))
    lo, hi = grid_box(x, y, body.half_diagonal + reach + 4 * res)
    grid = DistanceGrid.build(pts, lo, hi, res)
    centre = grid.lookup(x.ravel(), y.ravel())
    hit, _ = first_hits(x, y, c, s, fp, grid, pts, centre=centre)
    centre_lo = centre[0] - centre[1]
    want = _full_outline(x, y, c, s, body, grid, hit, reach, centre_lo)
    got = footprint_clearance(x, y, c, s, body, grid, hit, reach, centre_lo)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(footprint_clearance(x, y, c, s, body, grid, hit, reach), want)
    best = footprint_clearance_min(x, y, c, s, body, grid, hit, reach, centre_lo)
    np.testing.assert_array_equal(best, want.min(axis=1))
    assert ((want > 0) & (want < reach)).any()  # the scenes are not all free or all touching


@pytest.mark.parametrize("dense", [0, 10**9])
def test_exact_test_layouts_agree(monkeypatch: pytest.MonkeyPatch, dense: int) -> None:
    """The one-block exact test (few pairs) and the sorted chunks give the same hits."""
    monkeypatch.setattr(collision_mod, "_DENSE_PAIRS", dense)
    rng = np.random.default_rng(3)
    fp = Footprint.from_robot(RobotConfig(), 0.05)
    p = 2000
    x, y, yaw = rng.uniform(-4, 4, p), rng.uniform(-4, 4, p), rng.uniform(-np.pi, np.pi, p)
    pts = rng.uniform(-4.5, 4.5, (60, 2))
    got = collision_mod._exact_hits(x, y, np.cos(yaw), np.sin(yaw), pts, fp)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    dx, dy = pts[None, :, 0] - x[:, None], pts[None, :, 1] - y[:, None]
    inside = (np.abs(c * dx + s * dy) <= fp.half_length) & (
        np.abs(c * dy - s * dx) <= fp.half_width
    )
    np.testing.assert_array_equal(got, inside.any(axis=1))
    assert 0 < got.sum() < p


def test_a_repeated_velocity_reuses_the_grid_and_changes_nothing() -> None:
    rng = np.random.default_rng(11)
    pts = rng.uniform(-3.0, 3.0, (200, 2))
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) > 0.9]
    cfg = PlannerConfig(weights={"goal": 1.0, "clearance": 0.5, "velocity": 0.1})
    reused = DwaPlanner(cfg)
    for vel in (Twist2D(0.0, 0.0), Twist2D(0.5, 0.2), Twist2D(0.0, 0.0), Twist2D(-0.0, 0.0)):
        for scan in (None, pts, None, pts):  # the trigonometry is added when a scan first needs it
            a = reused.plan((3.0, 1.0), vel, scan=scan)
            fresh = DwaPlanner(cfg)  # no cache: computes everything itself
            b = fresh.plan((3.0, 1.0), vel, scan=scan)
            for name in (
                "samples",
                "trajectories",
                "admissible",
                "hit_step",
                "clearance_m",
                "total",
            ):
                got, want = getattr(a, name), getattr(b, name)
                np.testing.assert_array_equal(got, want, err_msg=name)
                assert np.signbit(got).tolist() == np.signbit(want).tolist(), name
            assert a.chosen == b.chosen and a.command == b.command
            assert not a.samples.flags.writeable and not a.trajectories.flags.writeable
    assert len(reused._grids) == 3  # (0, 0), (0.5, 0.2) and (-0, 0) apart


@pytest.mark.parametrize("reduce", ["max", "mean"])
def test_planners_sharing_a_scan_equal_planners_that_do_not(reduce: str) -> None:
    """A replay's planners on one frame (presets of one robot, the same scan and velocity) reuse
    each other's LiDAR results; each gets what it computes alone, step after step."""
    ang = np.linspace(-np.pi, np.pi, 720, endpoint=False)
    scan = np.stack([2.0 * np.cos(ang), 1.2 * np.sin(ang)], 1)
    sets = [f"clearance.reduce={reduce}"]
    names = ("dwa_lidar", "social_paper", "dwa_lidar")  # the last reuses the first's results
    cache = RolloutCache()
    shared = [make_planner(n, sets, cache=cache) for n in names]
    alone = [make_planner(n, sets) for n in names]
    for k in range(4):
        vel = Twist2D(0.1 * k, 0.3 - 0.1 * k)
        for a_p, b_p in zip(shared, alone, strict=True):
            kw = (
                {} if a_p.config.weights.soc == 0 else {"attention": np.ones((4, 4)), "camera": CAM}
            )
            a = a_p.plan((4.0, 0.5), vel, scan=scan, **kw)
            b = b_p.plan((4.0, 0.5), vel, scan=scan, **kw)
            for name in ("hit_step", "admissible", "clearance_m", "total"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
            for name in b.costs:
                np.testing.assert_array_equal(a.costs[name], b.costs[name], err_msg=name)
            assert a.chosen == b.chosen
        assert (a.hit_step >= 0).any() and (a.clearance_m < 0.5).any()


def test_social_preset_with_reuse_equals_recomputing_every_step() -> None:
    """The `social` preset (look-ahead arcs, ground memory) over a sequence with repeated
    velocities and several maps a frame: reusing the candidate grid, its pixels and look-ahead
    arcs changes nothing against a twin planner that rebuilds them every step."""
    rng = np.random.default_rng(5)
    ang = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    scan = np.stack([3.0 * np.cos(ang), 1.5 * np.sin(ang)], 1)
    maps = [rng.random((24, 32)).astype(np.float32) for _ in range(3)]
    reused, rebuilt = make_planner("social", cache=RolloutCache()), make_planner("social")
    for k in range(5):
        vel = Twist2D(0.5, 0.1) if k % 2 else Twist2D(0.3 + 0.05 * k, -0.2)
        for amap in maps:
            rebuilt._grids.clear()
            a = reused.plan((5.0, 0.5), vel, attention=amap, camera=CAM, scan=scan)
            b = rebuilt.plan((5.0, 0.5), vel, attention=amap, camera=CAM, scan=scan)
            np.testing.assert_array_equal(a.costs["soc"], b.costs["soc"])
            np.testing.assert_array_equal(a.total, b.total)
            np.testing.assert_array_equal(a.pixels, b.pixels)
            assert a.chosen == b.chosen
    assert len(reused._grids) == 4  # four distinct velocities over the five steps


def test_stamped_grid_equals_the_transform(monkeypatch: pytest.MonkeyPatch) -> None:
    """A few points' grid (stamped squared offsets) is the rounded OpenCV transform's, cell for
    cell, on grids of several shapes and with points outside the box."""
    rng = np.random.default_rng(11)
    for _ in range(40):
        n = int(rng.integers(1, 21))
        pts = rng.uniform(-3.0, 3.0, (n, 2))
        lo = rng.uniform(-2.5, -0.5, 2)
        hi = lo + rng.uniform(0.2, 5.0, 2)
        res = float(rng.choice([0.02, 0.05, 0.1]))
        monkeypatch.setattr(collision_mod, "_STAMP_POINTS", 20)
        stamped = DistanceGrid.build(pts, lo, hi, res)
        monkeypatch.setattr(collision_mod, "_STAMP_POINTS", 0)
        transform = DistanceGrid.build(pts, lo, hi, res)
        np.testing.assert_array_equal(stamped.distance, transform.distance)
        assert stamped.distance.dtype == transform.distance.dtype == np.float32


def test_planners_of_one_geometry_share_the_candidate_grid() -> None:
    """A replay frame's planners (dwa_lidar, then social for three maps) plan from one velocity:
    the later ones take the first's candidate grid (rollouts, pixels, look-ahead arcs) and get
    what each computes alone."""
    rng = np.random.default_rng(9)
    ang = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    scan = np.stack([2.5 * np.cos(ang), 1.4 * np.sin(ang)], 1)
    maps = [rng.random((24, 32)).astype(np.float32) for _ in range(3)]
    names = ("dwa_lidar", "social", "social", "social")
    cache = RolloutCache()
    shared = [make_planner(n, cache=cache) for n in names]
    alone = [make_planner(n) for n in names]
    for k in range(3):
        vel = Twist2D(0.4 + 0.1 * k, 0.2 - 0.15 * k)
        for i, (a_p, b_p) in enumerate(zip(shared, alone, strict=True)):
            kw = {} if i == 0 else {"attention": maps[i - 1], "camera": CAM}
            a = a_p.plan((4.0, 0.5), vel, scan=scan, **kw)
            b = b_p.plan((4.0, 0.5), vel, scan=scan, **kw)
            for name in ("trajectories", "pixels", "admissible", "hit_step", "total"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
            for name in b.costs:
                np.testing.assert_array_equal(a.costs[name], b.costs[name], err_msg=name)
            assert a.chosen == b.chosen and a.command == b.command
        key = next(reversed(shared[0]._grids))
        assert all(p._grids[key] is shared[0]._grids[key] for p in shared)
        assert alone[1]._grids[key] is not alone[2]._grids[key]


def test_two_caches_do_not_share_and_a_planner_without_one_keeps_its_own() -> None:
    """A cache is shared only by the planners given it: another cache's planners, and planners
    without one, build their own grids and LiDAR results (equal to the shared ones)."""
    ang = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    scan = np.stack([2.5 * np.cos(ang), 1.4 * np.sin(ang)], 1)
    one, two = RolloutCache(), RolloutCache()
    a, b = make_planner("dwa_lidar", cache=one), make_planner("dwa_lidar", cache=one)
    c, alone = make_planner("dwa_lidar", cache=two), make_planner("dwa_lidar")
    vel = Twist2D(0.5, 0.1)
    plans = [p.plan((4.0, 0.5), vel, scan=scan) for p in (a, b, c, alone)]
    grids = [next(iter(p._grids.values())) for p in (a, b, c, alone)]
    assert grids[0] is grids[1]  # one cache: one grid
    assert grids[2] is not grids[0] and grids[3] is not grids[0] and grids[3] is not grids[2]
    assert plans[0].clearance_m is plans[1].clearance_m  # the LiDAR results too
    assert plans[2].clearance_m is not plans[0].clearance_m
    for p in plans[1:]:
        np.testing.assert_array_equal(p.hit_step, plans[0].hit_step)
        np.testing.assert_array_equal(p.total, plans[0].total)
        assert p.chosen == plans[0].chosen


def test_planners_on_threads_sharing_a_cache_plan_as_alone() -> None:
    """Four threads, each with its planners (dwa_lidar, social) on one shared cache, plan
    overlapping velocities and scans at once: every plan equals that of a planner without a
    cache, and the cache keeps no more than its limits."""
    rng = np.random.default_rng(3)
    ang = np.linspace(-np.pi, np.pi, 240, endpoint=False)
    scans = [np.stack([r * np.cos(ang), 0.7 * r * np.sin(ang)], 1) for r in (2.0, 2.6, 3.2)]
    amap = rng.random((24, 32)).astype(np.float32)
    vels = [Twist2D(0.2 + 0.1 * (k % 5), 0.1 * ((k % 3) - 1)) for k in range(12)]
    cache = RolloutCache(grids=4, lidar=3)  # small: evictions happen while others read
    errors: list[BaseException] = []
    results: dict[tuple[int, int, str], object] = {}

    def work(i: int) -> None:
        try:
            planners = {n: make_planner(n, cache=cache) for n in ("dwa_lidar", "social")}
            for k in range(len(vels)):
                vel, scan = vels[(k + i) % len(vels)], scans[(k + i) % len(scans)]
                for n, p in planners.items():
                    kw = {"attention": amap, "camera": CAM} if n == "social" else {}
                    p.reset()  # the ground memory: each plan as if alone
                    results[(i, k, n)] = p.plan((4.0, 0.5), vel, scan=scan, **kw)
        except BaseException as err:  # reported below
            errors.append(err)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert len(results) == 4 * len(vels) * 2
    for (i, k, n), got in results.items():
        vel, scan = vels[(k + i) % len(vels)], scans[(k + i) % len(scans)]
        kw = {"attention": amap, "camera": CAM} if n == "social" else {}
        want = make_planner(n).plan((4.0, 0.5), vel, scan=scan, **kw)
        assert isinstance(got, PlanResult)
        for name in ("trajectories", "admissible", "hit_step", "clearance_m", "total"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
        assert got.chosen == want.chosen and got.command == want.command
    assert len(cache._grids) <= 4 and len(cache._lidar) <= 3
