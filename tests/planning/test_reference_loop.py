"""The vectorised planner equals a plain per-candidate Python loop on random scenes.

`reference_plan` is written independently of the package's array code: one candidate and one
rollout pose at a time, the textbook arc formula with an ω = 0 branch, the exact footprint test
against every LiDAR point, the camera model's own `project_ground` and a scalar bilinear look-up.
It reads only the scan's distance grid (for the clearance term) from the package; that grid is
checked against brute force in test_collision.py. benchmarks/planner.py imports this loop as
its baseline.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.planning import DwaPlanner, PlannerConfig
from vilam_viz.planning.clearance import outline_points
from vilam_viz.planning.collision import DistanceGrid, Footprint
from vilam_viz.types import Twist2D


def _bilinear(img: np.ndarray, u: float, v: float) -> float:
    h, w = img.shape
    u = min(max(u, 0.0), w - 1.0)
    v = min(max(v, 0.0), h - 1.0)
    j0, i0 = min(math.floor(u), max(w - 2, 0)), min(math.floor(v), max(h - 2, 0))
    j1, i1 = min(j0 + 1, w - 1), min(i0 + 1, h - 1)
    au, av = u - j0, v - i0
    top = (1 - au) * float(img[i0, j0]) + au * float(img[i0, j1])
    bottom = (1 - au) * float(img[i1, j0]) + au * float(img[i1, j1])
    return (1 - av) * top + av * bottom


def reference_plan(
    cfg: PlannerConfig,
    samples: np.ndarray,
    goal: tuple[float, float],
    velocity: Twist2D,
    attention: np.ndarray | None,
    camera: CameraModel | None,
    points: np.ndarray,
) -> dict[str, Any]:
    """Plan over the given (v, ω) samples one candidate at a time (the slow, obvious way)."""
    robot = cfg.robot
    dt = cfg.horizon_s / cfg.steps
    times = [dt * (k + 1) for k in range(cfg.steps)]
    a_len = 0.5 * robot.length + cfg.footprint_margin_m
    a_wid = 0.5 * robot.width + cfg.footprint_margin_m
    reach = max(robot.v_max, -robot.v_min) * cfg.horizon_s
    coll_steps = (
        cfg.steps
        if cfg.collision_horizon_s is None
        else sum(1 for t in times if t <= cfg.collision_horizon_s + 1e-9)
    )
    gx, gy = goal
    d_now = math.hypot(gx, gy)

    trajs = []
    for v, w in samples:
        poses = []
        for t in times:
            th = w * t
            if abs(w) < 1e-12:
                poses.append((v * t, 0.0, th))
            else:
                poses.append((v / w * math.sin(th), v / w * (1 - math.cos(th)), th))
        trajs.append(poses)

    grid = None
    if len(points):
        fp = Footprint.from_robot(robot, cfg.footprint_margin_m)
        cell = cfg.grid_resolution_m
        pad = max(fp.extent + 2 * cell * math.sqrt(2), cfg.clearance_cap_m)
        if cfg.clearance.measure == "footprint":
            body = math.hypot(0.5 * robot.length, 0.5 * robot.width)
            pad = max(pad, body + cfg.clearance.inflation_radius_m + 2 * cell * math.sqrt(2))
        pad += cell
        xs = [p[0] for tr in trajs for p in tr] + [0.0]
        ys = [p[1] for tr in trajs for p in tr] + [0.0]
        lo = np.array([min(xs) - pad, min(ys) - pad])
        hi = np.array([max(xs) + pad, max(ys) + pad])
        grid = DistanceGrid.build(points, lo, hi, cell)

    keys = ["traj", "hit", "admissible", "clearance", "clearance_cost", "goal", "goal_distance"]
    keys += ["goal_heading", "velocity", "soc", "total", "pixels", "valid"]
    out: dict[str, list[Any]] = {k: [] for k in keys}
    weights = cfg.weights.active()
    for (v, w), poses in zip(samples, trajs, strict=True):
        # First pose whose footprint holds a point (exact rectangle test).
        hit = cfg.steps
        for k, (x, y, th) in enumerate(poses):
            c, s = math.cos(th), math.sin(th)
            dx, dy = points[:, 0] - x, points[:, 1] - y
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            if np.any((np.abs(lx) <= a_len) & (np.abs(ly) <= a_wid)):
                hit = k
                break
        collides = hit < coll_steps
        if hit >= cfg.steps:
            can_stop = True
        else:
            t_free = times[hit - 1] if hit > 0 else 0.0
            can_stop = (
                v * v <= 2 * robot.a_max * abs(v) * t_free
                and w * w <= 2 * robot.alpha_max * abs(w) * t_free
            )
        # Clearance: the grid's nearest cell at points along the body's outline, one cell apart
        # (footprint; 0 from the first hit on), or at each pose centre (centre). The grid value
        # itself is checked against brute force in test_collision.py and, for the outline, in
        # test_social_and_clearance.py.
        clearance = math.inf
        pose_d: list[float] = []
        footprint = cfg.clearance.measure == "footprint"
        if footprint and grid is not None:
            cols = grid.distance.shape[1]
            margin, reach_c = cfg.footprint_margin_m, cfg.clearance.inflation_radius_m
            outline = outline_points(0.5 * robot.length, 0.5 * robot.width, grid.resolution)
            for k, (x, y, th) in enumerate(poses):
                d_pose = reach_c
                lo_centre, _ = grid.bounds(np.array([x]), np.array([y]))
                if k >= hit:
                    d_pose = 0.0  # from the first hit on: contact
                elif lo_centre[0] < math.hypot(a_len - margin, a_wid - margin) + reach_c:
                    c, s = math.cos(th), math.sin(th)
                    for ox, oy in outline:  # else the grid puts every return beyond the radius
                        col = int(np.rint((x + c * ox - s * oy - grid.origin[0]) / grid.resolution))
                        row = int(np.rint((y + s * ox + c * oy - grid.origin[1]) / grid.resolution))
                        d_pose = min(d_pose, float(grid.distance.ravel()[row * cols + col]))
                pose_d.append(d_pose)
                clearance = min(clearance, d_pose)
        elif grid is not None:
            cols = grid.distance.shape[1]
            for x, y, _ in poses:
                c = int(np.rint((x - grid.origin[0]) / grid.resolution))
                r = int(np.rint((y - grid.origin[1]) / grid.resolution))
                clearance = min(clearance, float(grid.distance.ravel()[r * cols + c]))
        # Goal progress.
        xe, ye, the = poses[-1]
        d_end = math.hypot(gx - xe, gy - ye)
        dist = min(max((d_end - d_now + reach) / (2 * reach), 0.0), 1.0)
        err = math.atan2(gy - ye, gx - xe) - the
        err = abs(math.atan2(math.sin(err), math.cos(err))) / math.pi
        heading = err if d_end > 1e-9 else 0.0
        goal_cost = (1 - cfg.goal_heading_weight) * dist + cfg.goal_heading_weight * heading
        # Social cost through the camera model's own projection.
        soc = None
        pix, valid = [], []
        if camera is not None:
            for x, y, _ in poses:
                uv, ok = camera.project_ground(np.array([x, y]))
                in_front = camera.robot_to_camera(np.array([x, y, 0.0]))[2] > 1e-2
                pix.append(uv if in_front else np.array([np.nan, np.nan]))
                valid.append(bool(ok))
        if attention is not None and camera is not None:
            h, w_ = attention.shape
            sx, sy = w_ / camera.width, h / camera.height
            sc = cfg.social
            # The map is read along the rollout, or along its arc stretched to the look-ahead.
            grow = 1.0
            if sc.lookahead_m is not None and v != 0.0:
                grow = max(sc.lookahead_m / (abs(v) * cfg.horizon_s), 1.0)
            v_soc, soc_pix, soc_valid = v * grow, pix, valid
            if grow != 1.0:
                soc_pix, soc_valid = [], []
                for t in times:
                    th = w * grow * t
                    if abs(w) < 1e-12:
                        gx_, gy_ = v_soc * t, 0.0
                    else:
                        r = v_soc / (w * grow)
                        gx_, gy_ = r * math.sin(th), r * (1 - math.cos(th))
                    uv, ok = camera.project_ground(np.array([gx_, gy_]))
                    in_front = camera.robot_to_camera(np.array([gx_, gy_, 0.0]))[2] > 1e-2
                    soc_pix.append(uv if in_front else np.array([np.nan, np.nan]))
                    soc_valid.append(bool(ok))
            looked: list[tuple[float, float]] = []  # (t, A) of every pose that is looked up
            for t, (u, vv), seen in zip(times, soc_pix, soc_valid, strict=True):
                if math.isnan(u):  # behind the camera
                    if sc.behind_camera == "fill":
                        looked.append((t, sc.fill_value))
                    continue
                val = _bilinear(attention, (u + 0.5) * sx - 0.5, (vv + 0.5) * sy - 0.5)
                if not seen:
                    if sc.outside_image == "ignore":
                        continue
                    if sc.outside_image == "fill":
                        val = sc.fill_value
                looked.append((t, val))
            horizon = times[-1]
            if not looked:
                soc = sc.unseen_soc
            elif sc.reduce == "max":
                soc = max(a for _, a in looked)
            elif sc.reduce == "discounted_max":
                d = sc.discount_at_horizon
                soc = max(a * (1 - (1 - d) * t / horizon) for t, a in looked)
            elif sc.reduce == "mean":
                soc = sum(a for _, a in looked) / len(looked)
            elif sc.reduce == "path_integral":
                soc_reach = max(reach, sc.lookahead_m or 0.0)
                soc = min(sum(a * abs(v_soc) * dt for _, a in looked) / soc_reach, 1.0)
            else:
                crossings = [t for t, a in looked if a >= sc.threshold]
                soc = 1 - crossings[0] / horizon if crossings else 0.0
        if footprint:
            radius = cfg.clearance.inflation_radius_m
            clearance = min(clearance, radius)
            k = cfg.clearance.cost_scaling
            priced = [math.exp(-k * d) if d < radius else 0.0 for d in pose_d or [clearance]]
            if cfg.clearance.reduce == "max":
                clearance_cost = math.exp(-k * clearance) if clearance < radius else 0.0
            else:
                clearance_cost = sum(priced) / len(priced)
        else:
            clearance = min(clearance, cfg.clearance_cap_m)
            clearance_cost = 1 - clearance / cfg.clearance_cap_m
        terms = {
            "goal": goal_cost,
            "velocity": 1 - v / robot.v_max,
            "clearance": clearance_cost,
            "soc": soc,
        }
        total = sum(beta * terms[name] for name, beta in weights.items())
        out["traj"].append(poses)
        out["hit"].append(hit if hit < cfg.steps else -1)
        out["admissible"].append((not collides) and can_stop)
        out["clearance"].append(clearance)
        out["clearance_cost"].append(clearance_cost)
        out["goal"].append(goal_cost)
        out["goal_distance"].append(dist)
        out["goal_heading"].append(heading)
        out["velocity"].append(terms["velocity"])
        out["soc"].append(soc)
        out["total"].append(total)
        out["pixels"].append(pix)
        out["valid"].append(valid)

    chosen, best_j = -1, math.inf
    for i, (ok, j) in enumerate(zip(out["admissible"], out["total"], strict=True)):
        if ok and j < best_j:
            chosen, best_j = i, j
    res: dict[str, Any] = {
        k: np.array(v, dtype=float if k not in ("hit", "admissible", "valid") else None)
        for k, v in out.items()
        if k != "soc"
    }
    res["soc"] = np.array(out["soc"], dtype=float) if attention is not None else None
    res["chosen"] = chosen
    return res


def random_scene(rng: np.random.Generator, n_points: int = 200) -> dict[str, Any]:
    """A random camera, attention map, goal, velocity and scan with points near the rollouts."""
    cam = CameraModel.from_config(
        CameraConfig(
            pitch=float(rng.uniform(0.0, 0.4)),
            yaw=float(rng.uniform(-0.2, 0.2)),
            z=float(rng.uniform(0.4, 1.2)),
            x=float(rng.uniform(0.0, 0.5)),
        )
    )
    h, w = int(rng.integers(2, 40)), int(rng.integers(2, 50))
    attention = rng.random((h, w)).astype(np.float32)
    # Points: clutter within the reachable region plus a far wall.
    r = rng.uniform(0.3, 3.5, n_points)
    a = rng.uniform(-np.pi, np.pi, n_points)
    pts = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    velocity = Twist2D(float(rng.uniform(-0.2, 1.2)), float(rng.uniform(-2.5, 2.5)))
    goal = (float(rng.uniform(-3, 6)), float(rng.uniform(-4, 4)))
    return {
        "camera": cam,
        "attention": attention,
        "points": pts,
        "velocity": velocity,
        "goal": goal,
    }


def random_config(rng: np.random.Generator) -> PlannerConfig:
    return PlannerConfig.model_validate(
        {
            "v_samples": int(rng.integers(1, 8)),
            "w_samples": int(rng.integers(1, 10)),
            "steps": int(rng.integers(1, 15)),
            "horizon_s": float(rng.uniform(0.5, 4.0)),
            "control_period_s": float(rng.uniform(0.05, 0.5)),
            "footprint_margin_m": float(rng.uniform(0.0, 0.2)),
            "collision_horizon_s": None if rng.random() < 0.5 else 0.5,
            "grid_resolution_m": float(rng.choice([0.02, 0.05, 0.1, 0.2])),
            "goal_heading_weight": float(rng.uniform(0, 1)),
            "robot": {"v_min": float(rng.choice([0.0, -0.5]))},
            "weights": {
                "goal": float(rng.uniform(0, 2)),
                "soc": float(rng.uniform(0, 2)),
                "clearance": float(rng.uniform(0, 1)),
                "velocity": float(rng.uniform(0, 1)),
            },
            "clearance": {
                "measure": str(rng.choice(["footprint", "centre"])),
                "inflation_radius_m": float(rng.uniform(0.1, 1.0)),
                "cost_scaling": float(rng.uniform(0.0, 20.0)),
                "reduce": str(rng.choice(["max", "mean"])),
            },
            "social": {
                "reduce": str(
                    rng.choice(["max", "discounted_max", "mean", "path_integral", "first_crossing"])
                ),
                "discount_at_horizon": float(rng.uniform(0, 1)),
                "threshold": float(rng.uniform(0.1, 1)),
                "lookahead_m": None if rng.random() < 0.5 else float(rng.uniform(1.0, 5.0)),
                "outside_image": str(rng.choice(["clamp", "ignore", "fill"])),
                "behind_camera": str(rng.choice(["ignore", "fill"])),
                "fill_value": float(rng.uniform(0, 1)),
                "unseen_soc": float(rng.uniform(0, 1)),
            },
        }
    )


@pytest.mark.parametrize("seed", range(30))
def test_vectorised_planner_equals_per_candidate_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cfg = random_config(rng)
    scene = random_scene(rng, n_points=int(rng.choice([0, 50, 300])))
    res = DwaPlanner(cfg).plan(
        scene["goal"],
        scene["velocity"],
        attention=scene["attention"],
        camera=scene["camera"],
        scan=scene["points"],
    )
    ref = reference_plan(
        cfg,
        np.asarray(res.samples),
        scene["goal"],
        scene["velocity"],
        scene["attention"],
        scene["camera"],
        scene["points"],
    )
    np.testing.assert_allclose(res.trajectories, ref["traj"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(res.hit_step, ref["hit"])
    np.testing.assert_array_equal(res.admissible, ref["admissible"])
    np.testing.assert_array_equal(res.pixels_valid, ref["valid"])
    np.testing.assert_allclose(res.pixels, ref["pixels"], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(res.clearance_m, ref["clearance"], rtol=0, atol=1e-7)
    ref["clearance"] = ref["clearance_cost"]
    for name in ("goal", "goal_distance", "goal_heading", "velocity", "clearance", "soc"):
        np.testing.assert_allclose(res.costs[name], ref[name], rtol=0, atol=1e-7, err_msg=name)
    np.testing.assert_allclose(res.total, ref["total"], rtol=0, atol=1e-6)
    if ref["chosen"] < 0:
        assert res.chosen == -1 and res.reason
    else:
        # Same choice, up to ties within float noise (e.g. mirror-image candidates).
        assert res.chosen >= 0 and res.admissible[res.chosen]
        assert ref["total"][res.chosen] <= ref["total"][ref["chosen"]] + 1e-9


def test_random_scenes_exercise_every_branch() -> None:
    """The random scenes above are not vacuous: they hold hits, misses and both outcomes."""
    hits = admissible = inadmissible = none_admissible = 0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        cfg = random_config(rng)
        scene = random_scene(rng, n_points=int(rng.choice([0, 50, 300])))
        res = DwaPlanner(cfg).plan(
            scene["goal"],
            scene["velocity"],
            attention=scene["attention"],
            camera=scene["camera"],
            scan=scene["points"],
        )
        hits += int((res.hit_step >= 0).sum())
        admissible += int(res.admissible.sum())
        inadmissible += int((~res.admissible).sum())
        none_admissible += int(not res.ok)
    assert hits > 50 and admissible > 50 and inadmissible > 50 and none_admissible >= 1
