"""Annotation throughput: the real `openai` client against a loopback chat-completions server
with a fixed answer delay, at 1 and 16 requests in flight, and the ground-truth oracle.

Baseline named: the ideal rate of a concurrency-bound client, concurrency / server delay. A
measured/ideal ratio near 1 means the client is not the bottleneck. The server runs in its own
process so it does not share the client's GIL. Run: .venv/bin/python benchmarks/annotate.py
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from vilam_viz.camera import CameraConfig, CameraModel
from vilam_viz.groundtruth import GroundTruth, PersonGT
from vilam_viz.recording.frame import Frame, LazyImage
from vilam_viz.vlm.annotate import OpenAIAnnotator, OracleAnnotator, annotate_frames
from vilam_viz.vlm.cache import AnnotationCache
from vilam_viz.vlm.client import ChatClient
from vilam_viz.vlm.config import OpenAIConfig, VlmConfig
from vilam_viz.vlm.oracle import oracle_scores
from vilam_viz.vlm.prompt import build_messages


def jpeg_frames(n: int, people: int = 8, seed: int = 0) -> list[Frame]:
    """`n` 640×480 frames, each its own JPEG (decoded once, as in a real stream), with people."""
    cam = CameraModel.from_config(CameraConfig())
    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    base = cv2.GaussianBlur(noise, (0, 0), 2.0)
    frames = []
    for i in range(n):
        img = np.roll(base, 3 * i, axis=1)
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        assert ok
        t = 1_000_000_000 + i * 250_000_000
        ppl = [
            PersonGT(k, *rng.uniform([0, -6], [10, 6]), *rng.uniform(-1.5, 1.5, 2), 0.3)
            for k in range(people)
        ]
        gt = GroundTruth(t, "bench", (0.0, 0.0, 0.0), (0.5, 0.0), None, ppl)
        frames.append(
            Frame(i, t, LazyImage(buf.tobytes()), camera=cam, ground_truth=gt, recording_id="bench")
        )
    return frames


def start_server(delay_s: float) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "vilam_viz.vlm.loopback", "--delay", str(delay_s)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    return proc, proc.stdout.readline().strip()


def bench_client(url: str, delay_s: float, concurrency: int, n: int, tmp: Path) -> float:
    cfg = VlmConfig(
        backend="openai",
        every_s=0.25,
        openai=OpenAIConfig(base_url=url, model="loopback", concurrency=concurrency, timeout_s=10),
    )
    annotator = OpenAIAnnotator(cfg, ChatClient(cfg.openai, api_key="bench"))
    # warm-up: connection pool, frontier masks
    with AnnotationCache(tmp / f"warm{concurrency}-{delay_s}.jsonl") as cache:
        annotate_frames(jpeg_frames(concurrency, seed=1), "warm", annotator, cache, 0.25)
    frames = jpeg_frames(n)
    t0 = time.perf_counter()
    with AnnotationCache(tmp / f"c{concurrency}-{delay_s}.jsonl") as cache:
        stats = annotate_frames(frames, "bench", annotator, cache, 0.25)
    dt = time.perf_counter() - t0
    assert stats.done == n, stats
    rate = n / dt
    ideal = concurrency / delay_s
    print(
        f"openai client, {concurrency:2d} in flight: {rate:7.1f} annotations/s   "
        f"ideal {ideal:6.1f}/s (concurrency / {delay_s * 1e3:.0f} ms)   ratio {rate / ideal:.2f}   "
        f"[{n} frames in {dt:.2f} s]"
    )
    return rate


def bench_requests(url: str, delay_s: float, concurrency: int, n: int) -> None:
    """The HTTP path alone: the same marked image, already encoded, sent n times."""
    from concurrent.futures import ThreadPoolExecutor

    cfg = VlmConfig(backend="openai", openai=OpenAIConfig(base_url=url, model="loopback"))
    annotator = OpenAIAnnotator(cfg, ChatClient(cfg.openai, api_key="bench"))
    msgs = build_messages(annotator.prompt, cfg.frontiers, annotator.marked_jpeg(jpeg_frames(1)[0]))
    with ThreadPoolExecutor(concurrency) as pool:
        list(pool.map(lambda _: annotator.client.complete(msgs), range(concurrency)))  # warm-up
        t0 = time.perf_counter()
        list(pool.map(lambda _: annotator.client.complete(msgs), range(n)))
        dt = time.perf_counter() - t0
    ideal = concurrency / delay_s
    print(
        f"  requests only (image pre-encoded), {concurrency:2d} in flight: {n / dt:7.1f} req/s   "
        f"ideal {ideal:6.1f}/s   ratio {n / dt / ideal:.2f}"
    )


def bench_prepare(n: int) -> None:
    """Client-side CPU per frame: decode the JPEG, draw the frontiers, encode, base64."""
    cfg = VlmConfig(backend="openai", openai=OpenAIConfig(base_url="http://127.0.0.1:9/v1"))
    annotator = OpenAIAnnotator(cfg, ChatClient(cfg.openai, api_key="bench"))
    frames = jpeg_frames(n)
    annotator.marked_jpeg(frames[0])
    t0 = time.perf_counter()
    for f in frames[1:]:
        annotator.marked_jpeg(f)
    per = (time.perf_counter() - t0) / (n - 1)
    print(
        f"client CPU per frame (decode + draw frontiers + JPEG encode): {per * 1e3:.2f} ms "
        f"-> at most {1 / per:.0f} frames/s per core"
    )


def oracle_frames(n: int) -> tuple[list[Frame], str]:
    """Frames of a generated recording when the simulator is available, else hand-made ones."""
    try:
        from vilam_viz.recording import open_recording
        from vilam_viz.sim import generate_recording
    except ImportError:
        return jpeg_frames(n), f"{n} hand-made frames with 8 people each (simulator not available)"
    with tempfile.TemporaryDirectory() as d:
        path = generate_recording(4, 0, Path(d) / "bench.bag")  # until the goal or the time-out
        with open_recording(path) as rec:
            frames = [f for f in rec.frames() if f.ground_truth is not None]
    people = np.mean([len(f.ground_truth.people) for f in frames if f.ground_truth])
    return frames, (
        f"{len(frames)} frames of a generated recording, scenario 4 seed 0, "
        f"{people:.1f} people per frame on average"
    )


def bench_oracle(n: int, tmp: Path) -> None:
    frames, what = oracle_frames(n)
    annotator = OracleAnnotator(VlmConfig())
    gts = [f.ground_truth for f in frames if f.ground_truth is not None]
    t0 = time.perf_counter()
    for gt in gts:
        oracle_scores(gt, annotator.cfg.frontiers, annotator.cfg.oracle)
    dt = time.perf_counter() - t0
    print(f"oracle scores only:                  {len(frames) / dt:8.0f} frames/s   [{what}]")
    for every in (1.0, 0.0):
        label = "fsync every 1 s" if every else "fsync every line"
        t0 = time.perf_counter()
        with AnnotationCache(tmp / f"oracle{every}.jsonl", fsync_every_s=every) as cache:
            stats = annotate_frames(frames, "oracle-bench", annotator, cache, 1e-6)
        dt = time.perf_counter() - t0
        print(
            f"oracle + cache ({label:16}): {stats.done / dt:8.0f} annotations/s   "
            "(oracle = ground truth, not a VLM)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--delay", type=float, default=0.05, help="server answer delay, s")
    ap.add_argument("--frames", type=int, default=320, help="frames for the 16-in-flight run")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    print(f"machine: {os.cpu_count()} CPUs (shared with other work; figures vary with load)")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bench_prepare(40)
        proc, url = start_server(args.delay)
        try:
            for c in (1, 16):
                bench_client(url, args.delay, c, max(20, args.frames * c // 16), tmp)
                bench_requests(url, args.delay, c, max(20, args.frames * c // 16))
        finally:
            proc.terminate()
            proc.wait()
        # a real VLM answers in seconds: with a slower server the same client is concurrency-bound
        slow = 10 * args.delay
        proc, url = start_server(slow)
        try:
            bench_client(url, slow, 16, args.frames // 2, tmp)
        finally:
            proc.terminate()
            proc.wait()
        bench_oracle(2000, tmp)


if __name__ == "__main__":
    main()
