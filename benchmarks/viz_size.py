"""Size and logging time per frame of the Rerun recording layer (`vilam_viz.viz`).

Logs N synthetic frames through the real planner's PlanResults (four DWA planners on a scan and
an attention map) and prints KB/frame and ms/frame for: the camera budget of issue 8 (JPEG image
+ three low-res heat maps + projected candidates of three planners), with every rollout point and
thinned to `--max-points`, and the full frame (plus top-down world, scan, people, time series).
The camera image is a synthetic 640×480 render-like frame (flat-shaded ground, sky, boxes and
sensor noise); its JPEG size is printed separately because it depends on the scene. Goal: the
camera budget under 40 KB/frame.

    .venv/bin/python benchmarks/viz_size.py [--frames 300] [--max-points 8] [--recording BAG]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.figures.style import method_color
from vilam_viz.groundtruth import PersonGT
from vilam_viz.planning import make_planner
from vilam_viz.types import Twist2D
from vilam_viz.viz import (
    CandidateSet,
    RrdSink,
    RunContents,
    build_blueprint,
    encode_jpeg,
    log_agreement,
    log_attention_overlay,
    log_camera_image,
    log_candidates_2d,
    log_candidates_3d,
    log_commands,
    log_cost_terms,
    log_errors,
    log_latency,
    log_people,
    log_polyline_2d,
    log_robot_pose,
    log_scan,
    log_series_styles,
)
from vilam_viz.vlm.config import FrontierConfig, MapConfig
from vilam_viz.vlm.frontiers import FrontierScores
from vilam_viz.vlm.maps import vlm_map

PANEL_METHODS = {"teacher": "vanp", "vlm": "vlm_online", "vilam": "vilam"}


def synthetic_image(rng: np.random.Generator, k: int) -> np.ndarray:
    h, w = 480, 640
    img = np.zeros((h, w, 3), np.float32)
    rows = np.arange(h)[:, None, None]
    img[:] = np.where(rows < 200, [150, 185, 230], [110, 105, 95])
    ground = np.clip((rows - 200) / 280.0, 0, 1)
    img *= 0.8 + 0.2 * ground
    for i in range(5):
        x0 = int((90 * i + 7 * k) % (w - 60))
        cv2.rectangle(
            img,
            (x0, 150 + 20 * i),
            (x0 + 50 + 10 * i, 260 + 25 * i),
            (60 + 30 * i, 90, 140 - 20 * i),
            -1,
        )
    img += rng.normal(0, 6, img.shape)  # sensor noise
    return np.clip(img, 0, 255).astype(np.uint8)


def smooth_map(rng: np.random.Generator, shape: tuple[int, int], k: int) -> np.ndarray:
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]] / np.array(shape)[:, None, None]
    cx = 0.5 + 0.3 * np.sin(0.05 * k)
    a = np.exp(-((xx - cx) ** 2 + (yy - 0.6) ** 2) / 0.05) + 0.05 * rng.random(shape)
    return (a / a.max()).astype(np.float32)


def recording_jpegs(path: Path) -> list[bytes]:
    """The camera frames of a recording as recorded (JPEG bytes, logged without re-encoding)."""
    from vilam_viz.recording import open_recording

    with open_recording(path) as rec:
        return [f.image.encoded for f in rec.frames() if f.image.encoded]


def make_frames(n: int, seed: int = 0, jpegs: list[bytes] | None = None) -> list[dict]:
    rng = np.random.default_rng(seed)
    cam = CameraModel.from_config(CameraConfig())
    social = make_planner("social")
    lidar = make_planner("dwa_lidar")
    frames = []
    for k in range(n):
        ang = np.linspace(-np.pi, np.pi, 360, endpoint=False)
        r = 4.0 + 1.5 * np.sin(3 * ang + 0.02 * k)
        scan = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
        scores = FrontierScores(*(0.5 + 0.5 * np.sin(0.1 * (k // 10) + np.array([0.0, 2.0, 4.0]))))
        vlm = vlm_map(
            cam, scores, FrontierConfig(), MapConfig()
        )  # held for 10 frames, as annotated
        maps = {
            "teacher": smooth_map(rng, (4, 4), k),
            "vlm": vlm,
            "vilam": smooth_map(rng, (4, 4), k),
        }
        vel = Twist2D(0.6, 0.1 * np.sin(0.03 * k))
        plans = {
            m: social.plan((8.0, 0.5), vel, attention=maps[key], camera=cam, scan=scan)
            for key, m in PANEL_METHODS.items()
        }
        plans["dwa_lidar"] = lidar.plan((8.0, 0.5), vel, scan=scan)
        image = jpegs[k % len(jpegs)] if jpegs else encode_jpeg(synthetic_image(rng, k))
        frames.append(
            {
                "image": image,
                "maps": maps,
                "plans": plans,
                "scan": scan,
            }
        )
    return frames


def log_frames(
    path: Path, frames: list[dict], *, full: bool, max_points: int | None, thin: bool = False
) -> float:
    """Log the frames; `thin`: the recommended settings (a held VLM target logged once, one
    method's top-down fan of 60 candidates, the chosen rollout of the others, every 2nd scan
    point)."""
    contents = RunContents()
    t0 = time.perf_counter()
    with RrdSink(path, blueprint=build_blueprint(contents)) as sink:
        rec, p = sink.rec, sink.paths
        if full:
            log_series_styles(rec, p, contents)
        for k, fr in enumerate(frames):
            sink.set_time(k, 1_700_000_000_000_000_000 + k * 66_666_666)
            log_camera_image(rec, p.camera_image, fr["image"])
            for key, method in PANEL_METHODS.items():
                # the VLM target is held between annotations: log it only when it changes
                if not thin or sink.changed(p.attention(key), fr["maps"][key]):
                    log_attention_overlay(rec, p.attention(key), fr["maps"][key], (640, 480))
                cs = CandidateSet.from_plan(fr["plans"][method])
                log_candidates_2d(rec, p.camera_plan(method), cs, max_points=max_points)
            if not full:
                continue
            chosen = fr["plans"]["vilam"]
            log_polyline_2d(
                rec,
                p.camera_human_future,
                chosen.pixels[max(chosen.chosen, 0)],
                chosen.pixels_valid[max(chosen.chosen, 0)],
            )
            log_robot_pose(rec, p.robot, (0.05 * k, 0.0, 0.0))
            log_scan(rec, p.scan, fr["scan"], max_points=180 if thin else None)
            for method, plan in fr["plans"].items():
                log_candidates_3d(
                    rec,
                    p.world_plan(method),
                    CandidateSet.from_plan(plan),
                    max_points=6 if thin else max_points,
                    max_candidates=60 if thin else None,
                    show_all=method == "vilam" or not thin,
                    chosen_color=method_color(method),
                )
                log_cost_terms(
                    rec,
                    p,
                    method,
                    {"goal": float(plan.costs["goal"][max(plan.chosen, 0)]), "social": 0.1},
                )
                log_errors(rec, p, method, {"dv": 0.1, "dw": 0.05, "frechet": 0.3})
            log_people(
                rec,
                p.people,
                [
                    PersonGT(1, 3.0 + 0.01 * k, 1.0, 0.3, 0.0, 0.3),
                    PersonGT(2, 5.0, -1.0, 0.0, 0.0, 0.3, "standing"),
                ],
            )
            log_commands(
                rec, p, {m: plan.command for m, plan in fr["plans"].items()}, human=(0.6, 0.0)
            )
            log_agreement(rec, p, "vilam_vs_vlm", {"cosine": 0.8, "ssim": 0.5})
            log_latency(rec, p, {"planner": 3.0, "total": 40.0})
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--max-points", type=int, default=8)
    ap.add_argument("--recording", type=Path, help="take the camera JPEGs from this recording")
    args = ap.parse_args()
    t0 = time.perf_counter()
    jpegs = recording_jpegs(args.recording) if args.recording else None
    frames = make_frames(args.frames, jpegs=jpegs)
    print(
        f"prepared {args.frames} frames (4 real DWA plans each) in {time.perf_counter() - t0:.1f} s"
    )
    plan = frames[0]["plans"]["vilam"]
    print(f"candidates per planner: N = {plan.pixels.shape[0]}, T = {plan.pixels.shape[1]}")
    jpeg_kb = np.mean([len(f["image"]) for f in frames]) / 1024
    source = (
        f"{args.recording}, as recorded" if jpegs else "synthetic 640x480 with sensor noise, q85"
    )
    print(f"camera JPEG ({source}): {jpeg_kb:.1f} KB/frame")
    with tempfile.TemporaryDirectory() as d:
        rows = [
            ("camera budget, every rollout point", False, None, False),
            (f"camera budget, max_points={args.max_points}", False, args.max_points, False),
            ("full frame, every point of every fan", True, None, False),
            (
                f"full frame, max_points={args.max_points}, recommended thinning",
                True,
                args.max_points,
                True,
            ),
        ]
        print(f"{'variant':52s} {'KB/frame':>9s} {'minus JPEG':>11s} {'ms/frame':>9s}")
        for name, full, mp, thin in rows:
            path = Path(d) / "run.rrd"
            secs = log_frames(path, frames, full=full, max_points=mp, thin=thin)
            kb = path.stat().st_size / 1024 / args.frames
            print(f"{name:52s} {kb:9.1f} {kb - jpeg_kb:11.1f} {1000 * secs / args.frames:9.2f}")
    print("goal: camera budget < 40 KB/frame (2-core shared machine: timings vary with load)")


if __name__ == "__main__":
    main()
