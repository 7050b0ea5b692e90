"""One planning step of the socially aware DWA: time on one core and speed-up over baselines.

Scene: 21 ω × 11 v samples, 30 rollout steps (3 s), a 480 × 640 attention map and a 720-beam
scan of a corridor with three pedestrians, ray-cast here. Baselines:

- the plain per-candidate Python loop `reference_plan` imported from
  tests/planning/test_reference_loop.py (the test that checks the two agree; issue 6: >= 50×);
- PythonRobotics' `dwa_control` (AtsushiSakai/PythonRobotics, dynamic_window_approach.py),
  re-typed below as `pythonrobotics_plan`: the same 231 (v, ω) samples, its `motion` model
  stepped 30 times per candidate, its goal-angle, speed and 1/r obstacle costs and its circle
  test (robot_radius 1 m), on its own 15-point obstacle field and on the 720-beam scan, against
  our `dwa_lidar` step on the same points. Timed interleaved (baseline, then ours, per round).
  Issue 15's goals: >= 50× on the 15-point field, >= 100× on the scan, and a step with no
  obstacle (the fixed cost) <= 0.15 ms, judged on CPU time. Ours is timed from the same current
  velocity each step (the planner then reuses its candidate grid and rollouts) and from a new
  one each step (nothing reused: what a replay with changing odometry pays). The loop
  comparison above repeats one velocity.

    .venv/bin/python benchmarks/planner.py [--repeats 400] [--profile]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, before numpy loads its BLAS

import argparse
import cProfile
import functools
import importlib.util
import math
import pstats
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.planning import RolloutCache, make_planner
from vilam_viz.types import LaserScan2D, Twist2D

ROOT = Path(__file__).resolve().parent.parent


def load_reference() -> Callable[..., dict[str, Any]]:
    """The per-candidate loop from the test module (tests/ is not a package, so load by path)."""
    path = ROOT / "tests" / "planning" / "test_reference_loop.py"
    spec = importlib.util.spec_from_file_location("planner_reference_loop", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    fn: Callable[..., dict[str, Any]] = mod.reference_plan
    return fn


# --- PythonRobotics' DWA, re-typed (MIT licence, AtsushiSakai/PythonRobotics,
# PathPlanning/DynamicWindowApproach/dynamic_window_approach.py); only the (v, ω) grid is ours.
PR_DT = 0.1  # its Config.dt, s
PR_ROBOT_RADIUS = 1.0  # its Config.robot_radius for RobotType.circle, m
PR_TO_GOAL, PR_SPEED, PR_OBSTACLE = 0.15, 1.0, 1.0  # its cost gains
PR_MAX_SPEED = 1.0  # its Config.max_speed (the speed cost's reference), m/s
# its Config.ob: the 15-point obstacle field, world frame; its start pose (0, 0, π/8), goal (10, 10)
PR_OBSTACLES = np.array(
    [[-1, -1], [0, 2], [4.0, 2.0], [5.0, 4.0], [5.0, 5.0], [5.0, 6.0], [5.0, 9.0], [8.0, 9.0],
     [7.0, 9.0], [8.0, 10.0], [9.0, 11.0], [12.0, 13.0], [12.0, 12.0], [15.0, 15.0], [13.0, 13.0]]
)  # fmt: skip
PR_START_YAW = np.pi / 8.0
PR_GOAL = (10.0, 10.0)


def _pr_motion(x: np.ndarray, u: list[float], dt: float) -> np.ndarray:
    x[2] += u[1] * dt
    x[0] += u[0] * math.cos(x[2]) * dt
    x[1] += u[0] * math.sin(x[2]) * dt
    x[3] = u[0]
    x[4] = u[1]
    return x


def _pr_predict_trajectory(x_init: np.ndarray, v: float, y: float, steps: int) -> np.ndarray:
    x = np.array(x_init)
    trajectory = np.array(x)
    for _ in range(steps):  # its `while time <= predict_time` loop, fixed to our step count
        x = _pr_motion(x, [v, y], PR_DT)
        trajectory = np.vstack((trajectory, x))
    return trajectory


def _pr_to_goal_cost(trajectory: np.ndarray, goal: tuple[float, float]) -> float:
    dx = goal[0] - trajectory[-1, 0]
    dy = goal[1] - trajectory[-1, 1]
    error_angle = math.atan2(dy, dx)
    cost_angle = error_angle - trajectory[-1, 2]
    return abs(math.atan2(math.sin(cost_angle), math.cos(cost_angle)))


def _pr_obstacle_cost(trajectory: np.ndarray, ob: np.ndarray) -> float:
    dx = trajectory[:, 0] - ob[:, 0][:, None]
    dy = trajectory[:, 1] - ob[:, 1][:, None]
    r = np.hypot(dx, dy)
    if np.array(r <= PR_ROBOT_RADIUS).any():  # its circle test
        return float("inf")
    return float(1.0 / np.min(r))


def pythonrobotics_plan(
    x: np.ndarray, samples: np.ndarray, goal: tuple[float, float], ob: np.ndarray, steps: int
) -> tuple[list[float], np.ndarray]:
    """Its calc_control_and_trajectory over our (v, ω) samples (its own grid is far denser)."""
    min_cost, best_u, best_trajectory = float("inf"), [0.0, 0.0], np.array([x])
    for v, y in samples:
        trajectory = _pr_predict_trajectory(x, float(v), float(y), steps)
        to_goal_cost = PR_TO_GOAL * _pr_to_goal_cost(trajectory, goal)
        speed_cost = PR_SPEED * (PR_MAX_SPEED - trajectory[-1, 3])
        ob_cost = PR_OBSTACLE * _pr_obstacle_cost(trajectory, ob)
        final_cost = to_goal_cost + speed_cost + ob_cost
        if min_cost >= final_cost:
            min_cost, best_u, best_trajectory = final_cost, [float(v), float(y)], trajectory
    return best_u, best_trajectory


def interleaved(
    base: Callable[[], object], ours: Callable[[], object], rounds: int, inner: int
) -> tuple[float, float, float, float]:
    """Median (baseline wall, ours wall, baseline CPU, ours CPU) s over `rounds` rounds of one
    baseline call followed by `inner` calls of ours (so both see the same machine load)."""
    ours()
    bw, bc, ow, oc = [], [], [], []
    for _ in range(rounds):
        w0, c0 = time.perf_counter(), time.thread_time()
        base()
        bw.append(time.perf_counter() - w0)
        bc.append(time.thread_time() - c0)
        for _ in range(inner):
            w0, c0 = time.perf_counter(), time.thread_time()
            ours()
            ow.append(time.perf_counter() - w0)
            oc.append(time.thread_time() - c0)
    return (
        float(np.median(bw)),
        float(np.median(ow)),
        float(np.median(bc)),
        float(np.median(oc)),
    )


def corridor_scan(n_beams: int = 720) -> LaserScan2D:
    """A 360° scan in a 4 m corridor (walls at y = ±2, ends at x = 8 and x = -3) with people."""
    ang = -np.pi + 2 * np.pi * np.arange(n_beams) / n_beams
    d = np.stack([np.cos(ang), np.sin(ang)], 1)
    r = np.full(n_beams, np.inf)
    with np.errstate(divide="ignore"):
        for axis, planes in ((1, (2.0, -2.0)), (0, (8.0, -3.0))):
            for p in planes:
                t = p / d[:, axis]
                r = np.where(t > 0, np.minimum(r, t), r)
    for cx, cy, rad in ((2.5, 0.8, 0.25), (3.5, -1.0, 0.3), (1.6, -1.4, 0.25)):
        b = d @ np.array([cx, cy])
        disc = b * b - (cx * cx + cy * cy - rad * rad)
        t = b - np.sqrt(np.maximum(disc, 0.0))
        r = np.where((disc >= 0) & (t > 0), np.minimum(r, t), r)
    return LaserScan2D(0, r.astype(np.float32), float(ang[0]), 2 * np.pi / n_beams, 0.1, 30.0)


def attention_map(h: int = 480, w: int = 640) -> np.ndarray:
    """A smooth map in [0, 1]: a few Gaussian blobs, as an upsampled attention map looks."""
    yy, xx = np.mgrid[0:h, 0:w]
    a = np.zeros((h, w))
    for cx, cy, s, amp in ((200, 330, 60, 1.0), (470, 300, 40, 0.8), (330, 420, 80, 0.5)):
        a += amp * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * s * s))
    return (a / a.max()).astype(np.float32)


def timed(fn: Callable[[], object], repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and this thread's CPU seconds per call (CPU time discounts other processes'
    load on a shared machine; wall time is what a robot sees)."""
    fn()  # warm-up
    wall, cpu = np.empty(repeats), np.empty(repeats)
    for i in range(repeats):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        wall[i], cpu[i] = time.perf_counter() - t0, time.thread_time() - c0
    return wall, cpu


def _ms(a: np.ndarray) -> str:
    return f"median {np.median(a) * 1e3:.3f} ms (p10 {np.percentile(a, 10) * 1e3:.3f}, p90 {np.percentile(a, 90) * 1e3:.3f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=400)
    ap.add_argument("--reference-repeats", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="print where a step's time goes")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved PythonRobotics rounds")
    ap.add_argument("--only-pythonrobotics", action="store_true", help="skip the loop baseline")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if args.only_pythonrobotics:
        pythonrobotics_section(args.rounds, 20)
        return

    cam = CameraModel.from_config(CameraConfig())
    scan, attention = corridor_scan(), attention_map()
    goal, velocity = (6.0, 0.5), Twist2D(0.6, 0.1)
    points = scan.points()
    reference_plan = load_reference()
    load = os.getloadavg()[0]
    print(
        f"load average {load:.2f} on {os.cpu_count()} CPUs (a shared machine inflates wall times)"
    )
    print(
        f"scene: {len(scan.ranges)} beams ({len(points)} returns), map {attention.shape}, "
        f"camera {cam.width}x{cam.height}; numpy {np.__version__}, OpenCV {cv2.__version__}, "
        f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}, cv2 threads {cv2.getNumThreads()}"
    )

    for name in ("social", "dwa_lidar"):
        planner = make_planner(name)  # no cache: time the work, not a reuse of the last scan
        cfg = planner.config
        kw = {"attention": attention} if name == "social" else {}
        res = planner.plan(goal, velocity, camera=cam, scan=scan, **kw)
        n, t = res.trajectories.shape[:2]
        step = functools.partial(planner.plan, goal, velocity, camera=cam, scan=scan, **kw)
        wall, cpu = timed(step, args.repeats)
        samples = np.asarray(res.samples)
        att = attention if name == "social" else None
        loop = functools.partial(reference_plan, cfg, samples, goal, velocity, att, cam, points)
        ref_out = loop()
        ref_wall, ref_cpu = timed(loop, args.reference_repeats)
        same = ref_out["chosen"] == res.chosen and np.array_equal(
            ref_out["admissible"], res.admissible
        )
        print(
            f"{name}: {n} candidates x {t} steps; admissible {int(res.admissible.sum())}/{n}, "
            f"LiDAR hits {int((res.hit_step >= 0).sum())}, chosen ({res.command.v:.2f}, "
            f"{res.command.w:.2f}); same choice and V_r as the loop: {same}\n"
            f"  vectorised step  wall {_ms(wall)}, CPU {_ms(cpu)}  [goal < 2 ms]\n"
            f"  per-candidate loop wall median {np.median(ref_wall) * 1e3:.1f} ms, CPU median "
            f"{np.median(ref_cpu) * 1e3:.1f} ms ({args.reference_repeats} runs)\n"
            f"  speed-up (loop / vectorised, medians): wall {np.median(ref_wall) / np.median(wall):.0f}x, "
            f"CPU {np.median(ref_cpu) / np.median(cpu):.0f}x  [goal >= 50x]"
        )
        if args.profile:
            prof = cProfile.Profile()
            prof.enable()
            for _ in range(200):
                planner.plan(goal, velocity, camera=cam, scan=scan, **kw)
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(12)
    pythonrobotics_section(args.rounds, 20)
    replay_frame_section(cam, scan, attention, goal)


def replay_frame_section(
    cam: CameraModel, scan: LaserScan2D, attention: np.ndarray, goal: tuple[float, float]
) -> None:
    """A replay frame's planning as `MethodStack` does it (dwa_lidar, then a `social` planner of
    its own for each of three maps), a new velocity each frame, with and without sharing the
    LiDAR work."""
    maps = [attention, attention[::-1].copy(), attention[:, ::-1].copy()]
    out = {}
    for share in (False, True):
        cache = RolloutCache() if share else None
        dwa = make_planner("dwa_lidar", cache=cache)
        socials = [make_planner("social", cache=cache) for _ in maps]
        vels = iter([Twist2D(0.6 + 1e-4 * i, 0.1) for i in range(10**4)])

        def frame(dwa: Any = dwa, socials: Any = socials, vels: Any = vels) -> None:
            vel = next(vels)
            dwa.plan(goal, vel, camera=cam, scan=scan)
            for social, amap in zip(socials, maps, strict=True):
                social.plan(goal, vel, attention=amap, camera=cam, scan=scan)

        out[share] = timed(frame, 100)
    print(
        "\nreplay frame (dwa_lidar + social for 3 maps, one scan, a new velocity each frame): "
        f"CPU median {np.median(out[False][1]) * 1e3:.2f} ms computing each planner's LiDAR "
        f"test, {np.median(out[True][1]) * 1e3:.2f} ms sharing it; {load_line()}"
    )


def pythonrobotics_section(rounds: int, inner: int) -> None:
    """Our dwa_lidar step against PythonRobotics' dwa_control on the same samples and points."""
    planner = make_planner("dwa_lidar")  # no cache: time the work, not a reuse of the last scan
    velocity = Twist2D(0.6, 0.1)
    c, s = np.cos(PR_START_YAW), np.sin(PR_START_YAW)
    to_robot = np.array([[c, s], [-s, c]])  # world -> robot frame at its start pose
    goal_r = tuple(to_robot @ np.asarray(PR_GOAL))
    fields = {
        "its 15-point field": (PR_OBSTACLES @ to_robot.T, 50.0),
        "720-beam corridor scan": (corridor_scan().points(), 100.0),
    }
    x0 = np.array([0.0, 0.0, 0.0, velocity.v, velocity.w])  # its state, robot frame
    print(
        "\nPythonRobotics dwa_control (re-typed, circle test) vs our dwa_lidar step, same "
        f"samples and points; interleaved, {rounds} rounds x {inner}; {load_line()}"
    )
    for label, (points, goal_x) in fields.items():
        samples = np.asarray(planner.plan(goal_r, velocity, scan=points).samples)
        steps = planner.config.steps
        base = functools.partial(pythonrobotics_plan, x0, samples, goal_r, points, steps)
        # ours from the same velocity each step (the planner reuses its candidate grid and
        # rollouts, as PythonRobotics cannot), and from a new one each step (1e-4 m/s and
        # rad/s apart: the same amount of work, nothing reused)
        reuse = functools.partial(planner.plan, goal_r, velocity, scan=points)
        fresh = iter([Twist2D(velocity.v + 1e-4 * i, velocity.w - 1e-4 * i) for i in range(10**5)])
        anew = functools.partial(_new_velocity_step, planner, goal_r, fresh, {}, points)
        print(
            f"  {label} ({len(points)} points, {len(samples)} samples x {steps} steps), "
            f"PythonRobotics vs ours:"
        )
        for how, ours in (("same velocity", reuse), ("new velocity each step", anew)):
            bw, ow, bc, oc = interleaved(base, ours, rounds, inner)
            # the verdict on CPU time: a long baseline call is preempted more often than a
            # short one on a loaded machine, which inflates the wall ratio
            verdict = "met" if bc / oc >= goal_x else "NOT met"
            print(
                f"    {how}: PythonRobotics {bw * 1e3:.1f} ms wall ({bc * 1e3:.1f} ms CPU), "
                f"ours {ow * 1e3:.3f} ms wall ({oc * 1e3:.3f} ms CPU); {bw / ow:.0f}x wall, "
                f"{bc / oc:.0f}x CPU [goal >= {goal_x:.0f}x CPU: {verdict}]"
            )
    # the fixed cost: a step with nothing to avoid, from the same current velocity each step
    # (the planner reuses its candidate grid and rollouts) and from a new one each step
    empty = np.zeros((0, 2))
    cam = CameraModel.from_config(CameraConfig())
    fresh = [Twist2D(0.6 + 1e-4 * i, 0.1 - 1e-4 * i) for i in range(4000)]
    for label, kw in (("no camera", {}), ("with camera (pixels)", {"camera": cam})):
        for how in ("same velocity", "new velocity each step"):
            if how == "same velocity":
                step = functools.partial(planner.plan, goal_r, velocity, scan=empty, **kw)
            else:
                step = functools.partial(_new_velocity_step, planner, goal_r, iter(fresh), kw)
            wall, cpu = timed(step, 400)
            verdict = "met" if np.median(cpu) <= 0.15e-3 else "NOT met"
            print(
                f"  fixed cost, no obstacle, {label}, {how}: wall {_ms(wall)}, CPU {_ms(cpu)} "
                f"[goal CPU <= 0.15 ms: {verdict}]"
            )
    print(f"  {load_line()}")


def _new_velocity_step(
    planner: Any,
    goal: tuple[float, ...],
    velocities: Any,
    kw: dict[str, Any],
    scan: np.ndarray | None = None,
) -> object:
    """One step from the next current velocity (a new candidate grid each time)."""
    return planner.plan(
        goal, next(velocities), scan=np.zeros((0, 2)) if scan is None else scan, **kw
    )


def load_line() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


if __name__ == "__main__":
    main()
