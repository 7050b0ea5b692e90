"""Frame-reading throughput and memory: `open_recording(...).frames()` with `.image.rgb()` against
plain rosbags AnyReader + cv2.imdecode on the same ROS 1 bag, and peak RSS for a bag twice as long.

Writes (in a temp dir) a 2,000-frame 640×480 JPEG bag at 15 Hz with CameraInfo per frame,
odometry at 30 Hz, the teleop command at 15 Hz and a scan at 10 Hz, like a Husky run.
Goal: ratio >= 0.8 of the plain loop, and flat memory (peak RSS not growing with bag length).

    .venv/bin/python benchmarks/read_frames.py [--frames 2000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.recording import Frame, LazyImage, RecordingWriter, open_recording
from vilam_viz.types import LaserScan2D, Pose2D, Twist2D

T0 = 1_700_000_000_000_000_000
CAM_DT = 1_000_000_000 // 15


def _jpegs(n: int = 24) -> list[bytes]:
    """Textured 640×480 JPEGs of realistic size (tens of KB), encoded once and reused."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:480, 0:640]
    out = []
    for i in range(n):
        base = np.stack([(xx + 7 * i) % 256, (yy + 3 * i) % 256, (xx + yy) % 256], -1).astype(
            np.float32
        )
        noise = rng.normal(0, 18, (480, 640, 3))
        img = np.clip(base + noise, 0, 255).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
        assert ok
        out.append(buf.tobytes())
    return out


def write_bag(path: Path, n_frames: int) -> Path:
    jpegs = _jpegs()
    cam = CameraModel.from_config(CameraConfig())
    scan_ranges = np.full(720, 5.0, np.float32)
    with RecordingWriter(path) as w:
        for i in range(n_frames):
            t = T0 + i * CAM_DT
            w.write_frame(
                Frame(
                    index=i,
                    stamp_ns=t,
                    image=LazyImage(encoded=jpegs[i % len(jpegs)]),
                    camera=cam,
                    command=Twist2D(0.5, 0.1),
                )
            )
            for k in range(2):  # 30 Hz odometry
                tk = t + k * CAM_DT // 2
                w.write_odometry(tk, Pose2D(0.01 * i, 0.0, 0.001 * i), Twist2D(0.5, 0.1))
            if i % 3 != 2:  # 10 Hz scan
                w.write_scan(
                    LaserScan2D(t + 5_000_000, scan_ranges, -np.pi, 2 * np.pi / 720, 0.1, 30.0)
                )
    return path


def read_ours(path: Path) -> int:
    n = 0
    with open_recording(path) as rec:
        for f in rec.frames():
            f.image.rgb()
            n += 1
    return n


def read_plain(path: Path) -> int:
    from rosbags.highlevel import AnyReader

    n = 0
    with AnyReader([path]) as r:
        conns = [c for c in r.connections if c.topic == "/camera/color/image_raw/compressed"]
        for conn, _t, raw in r.messages(connections=conns):
            msg = r.deserialize(raw, conn.msgtype)
            img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
            assert img is not None
            n += 1
    return n


def _rss_mb() -> float:
    """Current resident set size (Linux /proc), MiB."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _child(kind: str, path: str) -> None:
    """One full read in this fresh process; peak RSS sampled every 50 frames while reading.

    ru_maxrss alone would report the import-time peak, which hides growth while reading."""
    import resource

    start = _rss_mb()
    peak = start
    n = 0
    if kind == "ours":
        with open_recording(Path(path)) as rec:
            for f in rec.frames():
                f.image.rgb()
                n += 1
                if n % 50 == 0:
                    peak = max(peak, _rss_mb())
    else:
        from rosbags.highlevel import AnyReader

        with AnyReader([Path(path)]) as r:
            conns = [c for c in r.connections if c.topic == "/camera/color/image_raw/compressed"]
            for conn, _t, raw in r.messages(connections=conns):
                msg = r.deserialize(raw, conn.msgtype)
                cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
                n += 1
                if n % 50 == 0:
                    peak = max(peak, _rss_mb())
    peak = max(peak, _rss_mb())
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"frames": n, "peak_mb": peak, "start_mb": start, "maxrss_mb": maxrss}))


def peak_rss(kind: str, path: Path) -> tuple[int, float, float]:
    """Run one full read in a fresh process: (frames, peak RSS while reading, RSS before) in MiB."""
    out = subprocess.run(
        [sys.executable, __file__, "--child", kind, str(path)],
        capture_output=True,
        text=True,
        check=True,
    )
    d = json.loads(out.stdout.strip().splitlines()[-1])
    return int(d["frames"]), float(d["peak_mb"]), float(d["start_mb"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(*args.child)
        return
    with tempfile.TemporaryDirectory(prefix="vilam-bench-") as tmp:
        bag = write_bag(Path(tmp) / "run.bag", args.frames)
        size_mb = bag.stat().st_size / 2**20
        print(
            f"bag: {args.frames} frames 640x480 JPEG + odometry/command/scan/CameraInfo, {size_mb:.0f} MiB"
        )
        read_plain(bag)  # warm the page cache
        best = {"plain": float("inf"), "ours": float("inf")}
        for _ in range(args.repeat):  # alternate, best of N: the machine is shared
            for name, fn in (("plain", read_plain), ("ours", read_ours)):
                t = time.perf_counter()
                n = fn(bag)
                best[name] = min(best[name], time.perf_counter() - t)
                assert n == args.frames, (name, n)
        fps_plain = args.frames / best["plain"]
        fps_ours = args.frames / best["ours"]
        print(f"plain rosbags AnyReader + cv2.imdecode : {fps_plain:8.1f} frames/s")
        print(f"open_recording().frames() + .rgb()     : {fps_ours:8.1f} frames/s")
        print(
            f"ratio ours / plain                     : {fps_ours / fps_plain:8.3f}  (goal >= 0.8)"
        )
        bag2 = write_bag(Path(tmp) / "run2x.bag", 2 * args.frames)
        for kind in ("ours", "plain"):
            n1, r1, i1 = peak_rss(kind, bag)
            n2, r2, _ = peak_rss(kind, bag2)
            print(
                f"peak RSS {kind:5s}: {r1:7.1f} MiB for {n1} frames, {r2:7.1f} MiB for {n2} frames "
                f"(growth {r2 - r1:+.1f} MiB; {i1:.1f} MiB before reading)"
            )


if __name__ == "__main__":
    main()
