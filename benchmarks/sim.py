"""Simulator speed on one core: rendered 640×480 frames per second, and seconds to write a 20 s recording.

Baselines named: the issue's goal of 60 rendered frames/s on one core, and real time (a 20 s
run written in 20 s). Run: `.venv/bin/python benchmarks/sim.py [--frames 200] [--scenarios 1 2 3 4]`.
The machine may be shared: figures are process CPU time where that is the fairer measure, and
wall-clock time is printed beside it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, before numpy/OpenCV load

import argparse
import tempfile
import time
from pathlib import Path

import cv2

cv2.setNumThreads(1)

from vilam_viz.sim import SimEnv, generate_recording  # noqa: E402
from vilam_viz.sim.render import SceneState  # noqa: E402

GOAL_FPS = 60.0


def _scenes(scenario: int, n: int) -> tuple[SimEnv, list[SceneState]]:
    """n snapshots along an expert run (people and light move), so the timing covers real views."""
    env = SimEnv(scenario, 0, render=True, scan=False)
    scenes = []
    while len(scenes) < n:
        if env.done:
            env.reset()
        scenes.append(env.scene_state())
        env.step(env.expert_command())
    return env, scenes


def bench_render(scenario: int, frames: int) -> tuple[float, float, float]:
    env, scenes = _scenes(scenario, frames)
    renderer = env.renderer
    renderer.render(scenes[0])  # warm-up
    w0, c0 = time.perf_counter(), time.process_time()
    imgs = [renderer.render(s) for s in scenes]
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    c1 = time.process_time()
    for img in imgs[:50]:
        cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 80])
    jpeg_ms = (time.process_time() - c1) / min(50, len(imgs)) * 1e3
    return len(scenes) / cpu, len(scenes) / wall, jpeg_ms


def bench_closed_loop(scenario: int, steps: int = 200) -> float:
    """Control steps per second of SimEnv with the expert, no rendering, no LiDAR."""
    env = SimEnv(scenario, 0, render=False, scan=False)
    c0 = time.process_time()
    for _ in range(steps):
        if env.done:
            env.reset()
        env.step(env.expert_command())
    return steps / (time.process_time() - c0)


def bench_recording(scenario: int, seconds: float) -> tuple[float, float, int]:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "bench.bag"
        w0, c0 = time.perf_counter(), time.process_time()
        generate_recording(scenario, 0, out, "ros1", duration_s=seconds)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        return cpu, wall, out.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--scenarios", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--record-scenario", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    print(
        f"simulator benchmark (synthetic scenarios, OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}, cv2 threads={cv2.getNumThreads()})"
    )
    print(
        f"{'scenario':>9} {'render fps (cpu)':>17} {'fps (wall)':>11} {'vs 60 fps goal':>15} {'jpeg ms':>8} {'steps/s no render':>18}"
    )
    fps_all = []
    for sc in args.scenarios:
        fps_cpu, fps_wall, jpeg_ms = bench_render(sc, args.frames)
        sps = bench_closed_loop(sc)
        fps_all.append(fps_cpu)
        print(
            f"{sc:>9} {fps_cpu:>17.1f} {fps_wall:>11.1f} {fps_cpu / GOAL_FPS:>14.2f}x {jpeg_ms:>8.2f} {sps:>18.1f}"
        )
    print(
        f"mean render rate {sum(fps_all) / len(fps_all):.1f} frames/s on one core = {sum(fps_all) / len(fps_all) / GOAL_FPS:.2f}x the 60 frames/s goal"
    )
    cpu, wall, size = bench_recording(args.record_scenario, args.seconds)
    print(
        f"write a {args.seconds:.0f} s scenario-{args.record_scenario} recording (ros1 .bag, {size / 1e6:.1f} MB): "
        f"{cpu:.2f} s cpu, {wall:.2f} s wall = {args.seconds / cpu:.1f}x real time (cpu), {args.seconds / wall:.1f}x (wall)"
    )


if __name__ == "__main__":
    main()
