"""The social-cost variants and the footprint clearance: definitions on hand-made inputs, a
constructed frontier map that only right turns avoid, and a comfort distance kept from a pillar."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.planning import DwaPlanner, PlannerConfig, load_planner_config, make_planner
from vilam_viz.planning.config import SocialCostConfig
from vilam_viz.planning.costs import project_rollouts, social_cost
from vilam_viz.types import Twist2D
from vilam_viz.vlm.config import FrontierConfig, MapConfig
from vilam_viz.vlm.frontiers import FrontierScores, frontier_masks
from vilam_viz.vlm.maps import vlm_map_at

CAM = CameraModel.from_config(CameraConfig())

# --- the variants' definitions ----------------------------------------------------------------


def _soc_of(values: np.ndarray, use: np.ndarray, **cfg: object) -> np.ndarray:
    """soc of rollouts whose looked-up map values are `values` (N, T) on a 1-pixel-per-value map."""
    n, t = values.shape
    attention = values.astype(np.float32)  # row i, column k holds A at candidate i's pose k
    u = np.tile(np.arange(t, dtype=np.float64), (n, 1))
    v = np.tile(np.arange(n, dtype=np.float64)[:, None], (1, t))
    times = 0.5 * np.arange(1, t + 1)  # horizon 2 s for t = 4
    return social_cost(
        attention,
        u,
        v,
        use,
        use,
        (t, n),
        SocialCostConfig.model_validate({"outside_image": "ignore", **cfg}),
        times=times,
        speeds=np.array([1.0, 0.5, 0.0]),
        reach_m=2.0,
    )


VALUES = np.array([[0.1, 0.9, 0.2, 0.0], [0.6, 0.3, 0.0, 0.8], [0.4, 0.4, 0.4, 0.4]])
USE = np.array([[True, True, True, True], [True, True, False, True], [False] * 4])


def test_each_variant_equals_its_definition() -> None:
    np.testing.assert_allclose(_soc_of(VALUES, USE, reduce="max", unseen_soc=0.7), [0.9, 0.8, 0.7])
    # weights 1 − (1 − 0.5)·t/H at t = 0.5, 1, 1.5, 2: 0.875, 0.75, 0.625, 0.5
    np.testing.assert_allclose(
        _soc_of(VALUES, USE, reduce="discounted_max", discount_at_horizon=0.5),
        [0.9 * 0.75, max(0.6 * 0.875, 0.3 * 0.75, 0.8 * 0.5), 0.0],
        rtol=1e-6,
    )
    np.testing.assert_allclose(
        _soc_of(VALUES, USE, reduce="mean"), [0.3, (0.6 + 0.3 + 0.8) / 3, 0.0], rtol=1e-6
    )
    # Σ A·|v|·Δt / reach with Δt = 0.5 s, reach 2 m
    np.testing.assert_allclose(
        _soc_of(VALUES, USE, reduce="path_integral"),
        [1.2 * 1.0 * 0.5 / 2.0, 1.7 * 0.5 * 0.5 / 2.0, 0.0],
        rtol=1e-6,
    )
    # first pose with A >= 0.5: t = 1 s of 2 (first row), t = 0.5 s (second); never (third)
    np.testing.assert_allclose(
        _soc_of(VALUES, USE, reduce="first_crossing", threshold=0.5), [0.5, 0.75, 0.0]
    )
    # the paper's variant is the discounted one with no discount
    np.testing.assert_allclose(
        _soc_of(VALUES, USE, reduce="discounted_max", discount_at_horizon=1.0)[:2],
        _soc_of(VALUES, USE, reduce="max")[:2],
    )


# --- a constructed map where only right turns avoid the hot region -----------------------------


def _centre_and_left_hot() -> np.ndarray:
    """A_vlm with the centre and left frontiers hot (1.0) and the right one at 0.3, at a quarter
    of the camera's resolution (as the replay computes it)."""
    size = (CAM.height // 4, CAM.width // 4)
    return vlm_map_at(CAM, FrontierScores(1.0, 1.0, 0.3), FrontierConfig(), MapConfig(), size)


def _hot_fraction(traj: np.ndarray) -> float:
    """Share of a rollout's poses that lie on the ground of the centre or left frontier."""
    f = FrontierConfig()
    x, y = traj[:, 0], traj[:, 1]
    hot = (x >= f.near) & (x < f.far) & (y >= -f.center_width / 2)
    return float(hot.mean())


@pytest.mark.parametrize("v0", [0.6, 0.8, 1.0])
def test_only_right_turns_avoid_the_hot_centre_and_the_social_preset_takes_one(v0: float) -> None:
    A = _centre_and_left_hot()
    masks = frontier_masks(CAM, FrontierConfig())
    assert masks.shape[0] == 3  # the map above is the frontier map, not a hand-drawn image
    goal = (6.0, 0.5)  # slightly left: the goal pulls toward the hot side
    res = make_planner("social").plan(goal, Twist2D(v0, 0.0), attention=A, camera=CAM)
    traj = res.trajectories
    moving = res.admissible & (res.samples[:, 0] >= 0.3)
    avoid = np.array([_hot_fraction(traj[i]) == 0.0 for i in range(len(traj))])
    far_enough = traj[:, :, 0].max(axis=1) >= 2.0  # into the frontiers' band (1.5-5 m ahead)
    # Among the moving candidates whose rollouts get 2 m ahead, only right turns avoid the hot
    # frontiers (sharp turns that curl back before 1.5 m never meet a frontier at all).
    reach = moving & far_enough
    assert reach.any()
    assert np.all(res.samples[reach & avoid, 1] < 0.0)
    assert (reach & avoid).any()
    # The chosen preset turns right, toward the cool frontier, and keeps moving.
    assert res.command.w < 0.0 and res.command.v >= 0.3


def test_the_papers_max_on_the_same_map_for_comparison() -> None:
    """The paper's soc (max along the rollout) on the map above: many candidates share the
    largest value, so the goal term decides; recorded here as a fact, not a goal."""
    A = _centre_and_left_hot()
    res = make_planner("social_paper").plan((6.0, 0.5), Twist2D(1.0, 0.0), attention=A, camera=CAM)
    soc = res.costs["soc"][res.admissible & (res.samples[:, 0] >= 0.3)]
    assert np.mean(soc >= soc.max() - 1e-3) > 0.2  # a fifth or more tie at the maximum
    # The paper's variant turns left here (into the hot side), the chosen one right.
    assert res.command.w > 0.0
    assert (
        make_planner("social")
        .plan((6.0, 0.5), Twist2D(1.0, 0.0), attention=A, camera=CAM)
        .command.w
        < 0.0
    )


def test_lookahead_reads_the_map_beyond_a_slow_rollout() -> None:
    A = _centre_and_left_hot()
    cfg = load_planner_config("social_paper", ["social.reduce=mean"])
    short = DwaPlanner(cfg).plan((6.0, 0.0), Twist2D(0.3, 0.0), attention=A, camera=CAM)
    look = cfg.model_copy(update={"social": cfg.social.model_copy(update={"lookahead_m": 4.0})})
    long = DwaPlanner(look).plan((6.0, 0.0), Twist2D(0.3, 0.0), attention=A, camera=CAM)
    v = short.samples[:, 0]
    straight = (short.samples[:, 1] == 0.0) & (v > 0.0) & (v * 3.0 <= 1.4)  # ends before 1.4 m
    assert straight.sum() >= 3
    # A slow straight rollout stops short of the frontiers; along its path to 4 m it does not.
    assert np.all(short.costs["soc"][straight] < 0.2)
    assert np.all(long.costs["soc"][straight] > 0.4)
    # The rollouts themselves (what is drawn and collision-checked) are unchanged.
    np.testing.assert_array_equal(short.trajectories, long.trajectories)


# --- clearance from the footprint ----------------------------------------------------------------


def _body_distance(pose: np.ndarray, points: np.ndarray, a: float, b: float) -> float:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx, dy = points[:, 0] - pose[0], points[:, 1] - pose[1]
    lx, ly = np.abs(c * dx + s * dy) - a, np.abs(c * dy - s * dx) - b
    return float(np.sqrt(np.maximum(lx, 0) ** 2 + np.maximum(ly, 0) ** 2).min())


def test_footprint_clearance_is_the_rectangles_distance_and_prices_it_like_nav2() -> None:
    xs = np.arange(0.0, 6.0, 0.01)
    wall = np.stack([xs, np.full_like(xs, -0.5)], 1)  # beside the straight path, on the right
    cfg = PlannerConfig(weights={"goal": 1.0, "clearance": 0.5})
    res = DwaPlanner(cfg).plan((6.0, 0.0), Twist2D(0.5, 0.0), scan=wall)
    half_w = 0.5 * cfg.robot.width
    straight = res.samples[:, 1] == 0.0
    # Read from the 5 cm grid along the outline: within the bound of one cell diagonal + half a
    # cell of the exact distance (a straight rollout's body edge runs 0.165 m from the wall).
    bound = cfg.grid_resolution_m * (np.sqrt(2.0) + 0.5) + 1e-6
    np.testing.assert_allclose(res.clearance_m[straight], 0.5 - half_w, atol=bound)
    k, r = cfg.clearance.cost_scaling, cfg.clearance.inflation_radius_m
    # Every candidate against the brute-force distance from the rectangle at each pose, capped.
    brute = [
        min(min(_body_distance(p, wall, 0.5 * cfg.robot.length, half_w) for p in tr), r)
        for tr in res.trajectories
    ]
    np.testing.assert_allclose(res.clearance_m, brute, atol=bound)
    assert np.mean(np.abs(res.clearance_m - brute)) < 0.02
    inside = res.clearance_m < r
    np.testing.assert_allclose(res.costs["clearance"][inside], np.exp(-k * res.clearance_m[inside]))
    # Beyond the inflation radius nothing is charged.
    far = DwaPlanner(cfg).plan((6.0, 0.0), Twist2D(0.5, 0.0), scan=wall - [0.0, r + 0.2])
    assert np.all(far.costs["clearance"][straight] == 0.0)
    assert np.all(far.clearance_m[straight] == r)


def _drive(planner: DwaPlanner, obstacle: np.ndarray, steps: int = 50) -> tuple[float, float]:
    """Close the loop on a unicycle toward (7, 0); the smallest body distance and the speed there."""
    pose, vel = np.zeros(3), Twist2D(1.0, 0.0)
    best, speed = np.inf, 0.0
    a, b = 0.5 * planner.config.robot.length, 0.5 * planner.config.robot.width
    for _ in range(steps):
        c, s = np.cos(pose[2]), np.sin(pose[2])
        local = (obstacle - pose[:2]) @ np.array([[c, -s], [s, c]])
        g = np.array([7.0, 0.0]) - pose[:2]
        res = planner.plan((c * g[0] + s * g[1], -s * g[0] + c * g[1]), vel, scan=local)
        vel = res.command
        mid = pose[2] + 0.05 * vel.w
        pose = pose + 0.1 * np.array([vel.v * np.cos(mid), vel.v * np.sin(mid), vel.w])
        d = _body_distance(pose, obstacle, a, b)
        if d < best:
            best, speed = d, vel.v
    return best, speed


def test_dwa_lidar_keeps_a_comfort_distance_from_a_pillar_at_speed() -> None:
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    pillar = np.stack([3.0 + 0.1 * np.cos(ang), -0.4 + 0.1 * np.sin(ang)], 1)  # r = 0.1 m
    new, v_new = _drive(make_planner("dwa_lidar"), pillar)
    previous = ["clearance.measure=centre", "weights.clearance=0.2"]  # the preset until now
    old, v_old = _drive(make_planner("dwa_lidar", previous), pillar)
    assert v_new >= 0.8 and v_old >= 0.8  # both pass at speed
    assert old < 0.13  # the centre-line term lets the body pass close (11.6 cm measured)
    assert new >= 0.14  # the footprint term keeps more room at the same speed (15.3 cm)


def test_centre_measure_is_the_previous_term() -> None:
    """clearance.measure=centre is the earlier term, unchanged: 1 − min(d_centre, cap)/cap."""
    wall = np.stack([np.arange(0.0, 6.0, 0.01), np.full(600, -0.8)], 1)
    cfg = PlannerConfig(weights={"goal": 1.0, "clearance": 0.5}, clearance={"measure": "centre"})
    res = DwaPlanner(cfg).plan((6.0, 0.0), Twist2D(0.5, 0.0), scan=wall)
    straight = res.samples[:, 1] == 0.0
    np.testing.assert_allclose(res.clearance_m[straight], 0.8, atol=0.05 * np.sqrt(2))
    np.testing.assert_allclose(res.costs["clearance"], 1 - res.clearance_m / cfg.clearance_cap_m)


@pytest.mark.parametrize("seed", range(8))
def test_footprint_clearance_on_random_scans_within_the_grid_bound(seed: int) -> None:
    """25 returns kept 1.1-4 m away (so candidates do not all touch at once): the outline read
    from the grid is within one cell diagonal + half a cell of the exact rectangle distance, and
    the whole plan equals the per-candidate reference loop."""
    spec = importlib.util.spec_from_file_location(
        "reference_loop", Path(__file__).with_name("test_reference_loop.py")
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    reference_plan = module.reference_plan
    rng = np.random.default_rng(100 + seed)
    r, a = rng.uniform(1.1, 4.0, 25), rng.uniform(-np.pi, np.pi, 25)
    pts = np.stack([r * np.cos(a), r * np.sin(a)], 1)
    cfg = PlannerConfig.model_validate(
        {
            "grid_resolution_m": float(rng.choice([0.02, 0.05])),
            "v_samples": 5,
            "w_samples": 9,
            "weights": {"goal": 1.0, "clearance": float(rng.uniform(0.1, 1.0))},
            "clearance": {
                "inflation_radius_m": float(rng.uniform(0.2, 0.8)),
                "cost_scaling": float(rng.uniform(1.0, 15.0)),
                "reduce": str(rng.choice(["max", "mean"])),
            },
        }
    )
    vel = Twist2D(float(rng.uniform(0.0, 1.0)), float(rng.uniform(-1.0, 1.0)))
    goal = (5.0, float(rng.uniform(-2, 2)))
    res = DwaPlanner(cfg).plan(goal, vel, scan=pts)
    hb = (0.5 * cfg.robot.length, 0.5 * cfg.robot.width)
    cap = cfg.clearance.inflation_radius_m
    free = res.hit_step < 0
    assert free.sum() > 3 and (res.clearance_m[free] < cap).sum() > 2
    exact = np.array(
        [min(min(_body_distance(p, pts, *hb) for p in tr), cap) for tr in res.trajectories]
    )
    bound = cfg.grid_resolution_m * (np.sqrt(2.0) + 0.5) + 1e-6
    np.testing.assert_allclose(res.clearance_m[free], exact[free], atol=bound)
    ref = reference_plan(cfg, np.asarray(res.samples), goal, vel, None, None, pts)
    np.testing.assert_allclose(res.clearance_m, ref["clearance"], atol=1e-7)
    np.testing.assert_allclose(res.costs["clearance"], ref["clearance_cost"], atol=1e-7)
    np.testing.assert_allclose(res.total, ref["total"], atol=1e-6)
    assert ref["total"][res.chosen] <= ref["total"][ref["chosen"]] + 1e-9


# --- ground memory of the map ----------------------------------------------------------------


def test_ground_memory_keeps_a_hazard_where_it_was_after_it_leaves_the_map() -> None:
    from vilam_viz.planning.memory import GroundMemory

    mem = GroundMemory(tau_s=3.0)
    hot = np.zeros((CAM.height // 4, CAM.width // 4), dtype=np.float32)
    _, v, _, _ = project_rollouts(np.array([3.0, 3.5]), np.array([0.0, 0.0]), CAM)
    rows = slice(int(v[1] / 4), int(np.ceil(v[0] / 4)) + 1)  # image rows of ground 3-3.5 m ahead
    hot[rows, :] = 1.0
    mem.update(hot, CAM, 0.0, 0.0, 0.1)
    before, _ = mem.lookup(np.array([3.25, 1.0]), np.array([0.0, 0.0]))
    assert before[0] > 0.9 and before[1] == 0.0
    cold = np.zeros_like(hot)
    for _ in range(20):  # drive 2 m straight at 1 m/s, the map now cold everywhere
        mem.update(cold, CAM, 1.0, 0.0, 0.1)
    after, on_grid = mem.lookup(np.array([1.25, 3.25]), np.array([0.0, 0.0]))
    assert on_grid.all()
    assert after[0] == pytest.approx(before[0] * np.exp(-2.0 / 3.0), abs=0.1)  # moved 2 m back
    assert after[1] < 0.05  # and nothing left where it used to be
    mem.reset()
    assert not mem.values.any()


def test_planner_with_memory_resets_and_without_it_is_unchanged() -> None:
    A = _centre_and_left_hot()
    base = load_planner_config("social", ["social.memory_s=null"])
    with_memory = load_planner_config("social", ["social.memory_s=3.0"])
    plain = DwaPlanner(base)
    assert plain.memory is None
    plain.plan((6.0, 0.5), Twist2D(0.8, 0.0), attention=A, camera=CAM)
    cold = np.zeros_like(A)
    a = plain.plan((6.0, 0.5), Twist2D(0.8, 0.0), attention=cold, camera=CAM)
    b = DwaPlanner(base).plan((6.0, 0.5), Twist2D(0.8, 0.0), attention=cold, camera=CAM)
    np.testing.assert_array_equal(a.costs["soc"], b.costs["soc"])  # no state kept from A
    remembering = DwaPlanner(with_memory)
    first = remembering.plan((6.0, 0.5), Twist2D(0.8, 0.0), attention=A, camera=CAM)
    later = remembering.plan((6.0, 0.5), Twist2D(0.8, 0.0), attention=cold, camera=CAM)
    assert later.costs["soc"].max() > 0.3  # the hot frontiers are remembered
    remembering.reset()
    fresh = remembering.plan((6.0, 0.5), Twist2D(0.8, 0.0), attention=cold, camera=CAM)
    assert np.all(fresh.costs["soc"] == 0.0)
    assert first.command.w < 0.0


def test_the_ground_memory_fades_by_the_time_between_plans() -> None:
    """A recording's frames need not come at the control period: `elapsed_s` is what passed."""
    A, cold = _centre_and_left_hot(), np.zeros_like(_centre_and_left_hot())
    cfg = load_planner_config("social", ["social.memory_s=3.0"])

    def soc_later(elapsed: float | None) -> np.ndarray:
        p = DwaPlanner(cfg)  # standing still: the memory only fades, it does not move
        p.plan((6.0, 0.5), Twist2D(0.0, 0.0), attention=A, camera=CAM)
        out = p.plan((6.0, 0.5), Twist2D(0.0, 0.0), attention=cold, camera=CAM, elapsed_s=elapsed)
        return out.costs["soc"]

    default = soc_later(None)
    np.testing.assert_array_equal(default, soc_later(cfg.control_period_s))
    assert default.max() > 0.1
    fade = np.exp(-(1.5 - cfg.control_period_s) / 3.0)
    np.testing.assert_allclose(soc_later(1.5), default * fade, rtol=1e-4, atol=1e-6)
