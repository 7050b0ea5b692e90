"""Streaming teacher + student attention maps on this CPU: latency, frames/s, cache speed-up.

For the paper configuration (ResNet-50, 98×126, n = 6; random weights: timing does not depend
on their values) and the sample configuration (the committed sample teacher when present),
frames of a 640×480, 15 Hz camera stream are fed one at a time through `StreamingAttention`:

* teacher alone; teacher + merged LoRA student sharing the unadapted ResNet stages (the
  default student adapts layer4 + the history Transformer); the same two run separately;
  students adapting every convolution, or only layer4's last block;
* the same with bfloat16 / channels-last inference;
* the feature-cache baseline: every history frame through the backbone again each step.

Each line gives wall time per frame (median, p90), frames/s, and the process CPU time per
frame (all threads): on a loaded machine the wall time includes waiting for a core, the CPU
time is what the work itself costs.

Goal (issue 4): >= 20 Hz teacher + student, paper configuration, on 2 CPU cores (the paper:
20 Hz on an i9 + RTX 2080). The machine may be shared: figures are then depressed. OpenMP's
default spin-waiting is fastest when both cores are free and far slower when another process
wants them; OMP_WAIT_POLICY=PASSIVE trades the one for the other (see docs/benchmarks.md).

    .venv/bin/python benchmarks/models.py [--frames 40] [--warmup 8] [--threads 2]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch

from vilam_viz.models import (
    PAPER_PRESET,
    SMALL_PRESET,
    StreamingAttention,
    VanpModel,
    VilamStudent,
    build_model,
    load_checkpoint,
    load_preset,
)
from vilam_viz.models.configuration_vanp import InferenceConfig, VanpPreset
from vilam_viz.models.streaming import resolve_precision

ROOT = Path(__file__).resolve().parent.parent
SAMPLE_TEACHER = ROOT / "recordings" / "models" / "sample_teacher"
CAMERA_HZ = 15.0


def camera_frames(n: int, seed: int = 0) -> list[np.ndarray]:
    """Smoothly changing 640×480 RGB frames (a moving pattern plus noise)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:480, 0:640].astype(np.float32)
    out = []
    for i in range(n):
        base = 127 + 60 * np.sin(xx / 40 + i / 5) + 40 * np.cos(yy / 30 - i / 7)
        img = np.stack([base, base[::-1], base[:, ::-1]], -1) + rng.normal(0, 10, (480, 640, 3))
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def student_of(
    teacher: VanpModel, preset: VanpPreset, targets: list[str] | None = None
) -> VilamStudent:
    """A student with non-zero adapters (so its merged weights differ from the teacher's)."""
    cfg = (
        preset.student
        if targets is None
        else preset.student.model_copy(update={"backbone_targets": targets})
    )
    student = VilamStudent(teacher, cfg).eval()
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for name, p in student.trainable_parameters().items():
            if "lora_B" in name:
                p.copy_(torch.randn(p.shape, generator=g) * 0.01)
    return student


def run_interleaved(
    variants: list[tuple[str, list[StreamingAttention]]], frames: list[np.ndarray], warmup: int
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per-frame wall and process-CPU time (s) of each variant, interleaved frame by frame so
    that load from other users of the machine falls on all variants alike."""
    times: dict[str, tuple[list[float], list[float]]] = {label: ([], []) for label, _ in variants}
    for i, img in enumerate(frames):
        t_ns = 10**9 + round(i * 1e9 / CAMERA_HZ)
        for label, streams in variants:
            t0, c0 = time.perf_counter(), time.process_time()
            for s in streams:
                s.step(img, t_ns, "bench")
            if i >= warmup:
                times[label][0].append(time.perf_counter() - t0)
                times[label][1].append(time.process_time() - c0)
    return {k: (np.asarray(w), np.asarray(c)) for k, (w, c) in times.items()}


def fmt(label: str, wall_cpu: tuple[np.ndarray, np.ndarray], base: float | None = None) -> str:
    wall, cpu = wall_cpu
    med, p90 = np.median(wall) * 1e3, np.percentile(wall, 90) * 1e3
    line = (
        f"  {label:<54} {med:7.1f} ms median {p90:7.1f} ms p90 {1.0 / np.median(wall):6.1f} "
        f"frames/s | cpu {np.median(cpu) * 1e3:6.1f} ms"
    )
    if base is not None:
        line += f"  ({base / np.median(wall):.2f}× vs recompute)"
    return line


def bench_config(
    name: str, preset: VanpPreset, teacher: VanpModel, frames: list[np.ndarray], warmup: int
) -> None:
    cfg = teacher.cfg
    print(
        f"\n{name}: ResNet-{cfg.backbone.depth} width {cfg.backbone.width}, "
        f"{cfg.image_height}×{cfg.image_width}, n = {cfg.obs_len} at {cfg.history_rate_hz:g} Hz "
        f"from a {CAMERA_HZ:g} Hz camera; student LoRA r={preset.student.rank} on "
        f"{preset.student.backbone_targets} + Transformer"
    )
    student = student_of(teacher, preset)
    every = student_of(teacher, preset, targets=["*"])
    last_block = student_of(
        teacher, preset, targets=[f"layer4.{len(teacher.visual_encoder.layer4) - 1}.*"]
    )
    fp32 = InferenceConfig(precision="float32", channels_last=True)
    bf16 = InferenceConfig(precision="bfloat16", channels_last=True)
    pair = {"teacher": teacher, "student": student}
    variants: list[tuple[str, list[StreamingAttention]]] = [
        ("teacher alone (fp32)", [StreamingAttention(teacher, inference=fp32)]),
        ("teacher + student, shared trunk (fp32)", [StreamingAttention(pair, inference=fp32)]),
        (
            "teacher + student, separate (fp32)",
            [
                StreamingAttention(teacher, inference=fp32),
                StreamingAttention(student, inference=fp32),
            ],
        ),
        ("teacher + student, shared trunk (bf16)", [StreamingAttention(pair, inference=bf16)]),
        (
            "teacher + student adapting every conv (fp32)",
            [StreamingAttention({"teacher": teacher, "student": every}, inference=fp32)],
        ),
        (
            "teacher + student adapting layer4's last block (fp32)",
            [StreamingAttention({"teacher": teacher, "student": last_block}, inference=fp32)],
        ),
        (
            "teacher + student, shared, RECOMPUTE history (fp32)",
            [StreamingAttention(pair, inference=fp32, use_cache=False)],
        ),
    ]
    print(
        f"  (ResNet units shared with the default student: {variants[1][1][0].shared_units} of "
        f"{variants[1][1][0].n_units}, stem + blocks)"
    )
    times = run_interleaved(variants, frames, warmup)
    base = float(np.median(times["teacher + student, shared, RECOMPUTE history (fp32)"][0]))
    for label, _ in variants:
        print(fmt(label, times[label], base if label.endswith("shared trunk (fp32)") else None))
    a = variants[1][1][0].step(frames[-1], 10**12, "cmp")
    b = variants[3][1][0].step(frames[-1], 10**12, "cmp")  # the bf16 pair
    diff = max(float(np.abs(a[k].map - b[k].map).max()) for k in a)
    print(f"  bf16 vs fp32 map difference (max abs, maps in [0, 1]): {diff:.3f}")


def backbone_flops(stream: StreamingAttention) -> int:
    """FLOPs of one frame's backbone pass of a stream's models (shared units counted once)."""
    from torch.utils.flop_counter import FlopCounterMode

    from vilam_viz.models.runtime import BackbonePass

    models = list(stream.models.values())
    module = BackbonePass(models, stream.shared_units)
    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        module(torch.rand(1, 3, *stream.cfg.image_size))
    return int(counter.get_total_flops())


def bench_runtimes(
    name: str,
    preset: VanpPreset,
    teacher: VanpModel,
    frames: list[np.ndarray],
    warmup: int,
    compile_too: bool,
) -> None:
    """Teacher + student (shared trunk) streamed with each backbone runtime, side by side."""
    from vilam_viz.models.runtime import AUTO_ORDER, resolve_runtime, runtime_available

    student = student_of(teacher, preset)
    pair = {"teacher": teacher, "student": student}
    fp32 = InferenceConfig(precision="float32", channels_last=True)
    options: list[tuple[str, InferenceConfig]] = [
        ("torch float32, channels-last", fp32),
        (
            "torch bfloat16 autocast-free, channels-last",
            fp32.model_copy(update={"precision": "bfloat16"}),
        ),
    ]
    if compile_too:
        options.append(
            ("torch.compile float32", fp32.model_copy(update={"runtime": "torch_compile"}))
        )
    for rt in ("onnxruntime", "openvino"):
        if runtime_available(rt):
            options.append((f"{rt} float32", fp32.model_copy(update={"runtime": rt})))
        else:
            print(
                f"  ({rt} not installed: pip install 'vilam-viz[{'onnx' if rt == 'onnxruntime' else 'openvino'}]')"
            )
    if runtime_available("openvino"):
        options.append(
            (
                "openvino bf16 hint",
                fp32.model_copy(update={"runtime": "openvino", "precision": "bfloat16"}),
            )
        )
    print(
        f"\n{name}: teacher + student (LoRA on {preset.student.backbone_targets}), shared trunk, "
        f"one backbone pass per frame, batch 1; {torch.get_num_threads()} threads; "
        f"auto = {resolve_runtime('auto')} (order {AUTO_ORDER}); load average "
        + " ".join(f"{x:.2f}" for x in os.getloadavg())
    )
    variants = []
    for label, inf in options:
        t0 = time.perf_counter()
        variants.append((label, [StreamingAttention(pair, inference=inf)]))
        print(f"  built {label} in {time.perf_counter() - t0:.1f} s")
    flops = backbone_flops(variants[0][1][0])
    print(
        f"  the pair's backbone pass: {flops / 1e9:.2f} GFLOP a frame (torch's FLOP counter); "
        f"100 frames/s needs {flops * 100 / 1e9:.0f} GFLOP/s"
    )
    times = run_interleaved(variants, frames, warmup)
    ref = variants[0][1][0].step(frames[-1], 10**12, "cmp")
    base = float(np.median(times[variants[0][0]][0]))
    for label, streams in variants:
        out = streams[0].step(frames[-1], 10**12, "cmp")
        diff = max(
            max(
                float(np.abs(ref[k].map - out[k].map).max()),
                float(np.abs(ref[k].vanp_map - out[k].vanp_map).max()),
            )
            for k in ref
        )
        tol = 1e-2 if "bf16" in label or "bfloat16" in label else 1e-4
        fps = 1.0 / float(np.median(times[label][0]))
        print(
            fmt(label, times[label])
            + f"  {base / np.median(times[label][0]):.2f}x vs torch fp32; maps max|diff| {diff:.1e} "
            f"(tol {tol:g}: {'ok' if diff <= tol else 'FAIL'}); goal >= 100 frames/s: "
            f"{'met' if fps >= 100 else 'NOT met'}"
        )
    print("  load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="Frames timed per variant.")
    ap.add_argument("--warmup", type=int, default=8, help="Frames run before timing.")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (the target: 2 cores).")
    ap.add_argument(
        "--which",
        choices=("both", "paper", "sample"),
        default="both",
        help="Configurations to run.",
    )
    ap.add_argument(
        "--runtimes", action="store_true", help="Only the runtime comparison (paper config)."
    )
    ap.add_argument("--compile", action="store_true", help="Include torch.compile (slow to build).")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads "
        f"(OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}), "
        f"{os.cpu_count()} CPUs visible; "
        f"load average {os.getloadavg()[0]:.2f} (a shared machine depresses these figures); "
        f"inference precision 'auto' means {resolve_precision('auto')} on this CPU"
    )
    frames = camera_frames(args.frames + args.warmup)
    if args.runtimes:
        paper = load_preset(preset=PAPER_PRESET)
        teacher = build_model(paper.model).eval()
        bench_runtimes("paper configuration", paper, teacher, frames, args.warmup, args.compile)
        return

    if args.which in ("both", "paper"):
        paper = load_preset(preset=PAPER_PRESET)
        teacher = build_model(paper.model).eval()
        bench_config("paper configuration", paper, teacher, frames, args.warmup)
    if args.which in ("both", "sample"):
        small = load_preset(preset=SMALL_PRESET)
        if (SAMPLE_TEACHER / "model.safetensors").is_file():
            teacher, _ = load_checkpoint(SAMPLE_TEACHER)
            label = f"sample configuration ({SAMPLE_TEACHER.relative_to(ROOT)})"
        else:
            teacher = build_model(small.model).eval()
            label = "sample configuration (random weights)"
        bench_config(label, small, teacher, frames, args.warmup)
    print("\ngoal: teacher + student >= 20 frames/s in the paper configuration on 2 cores")


if __name__ == "__main__":
    main()
