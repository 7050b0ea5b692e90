"""One planning step of the socially aware DWA: time on one core and speed-up over a per-candidate loop.

Scene: 21 ω × 11 v samples, 30 rollout steps (3 s), a 480 × 640 attention map and a 720-beam
scan of a corridor with three pedestrians, ray-cast here. The baseline is the plain
per-candidate Python loop `reference_plan` imported from tests/planning/test_reference_loop.py
(the test that checks the two agree). Goals (issue 6): under 2 ms per step, at least 50× faster.

    .venv/bin/python benchmarks/planner.py [--repeats 400] [--profile]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, before numpy loads its BLAS

import argparse
import cProfile
import functools
import importlib.util
import pstats
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.planning import make_planner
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
    args = ap.parse_args()
    cv2.setNumThreads(1)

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
        planner = make_planner(name)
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


if __name__ == "__main__":
    main()
