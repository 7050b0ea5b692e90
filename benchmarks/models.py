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

`--runtimes` compares backbone runtimes and precisions (float32, bfloat16, int8) for the paper
pair on frames of the sample recording; `--profile` shows where a frame's backbone time goes
per ResNet stage (torch and ONNX Runtime's profiler, time against FLOPs) and times runtime
options (ORT graph level, spinning; OpenVINO hints). Every run first prints the CPU model, its
vector extensions and torch's float32 matmul peak on the same threads.

    .venv/bin/python benchmarks/models.py [--frames 40] [--warmup 8] [--threads 2]
        [--runtimes] [--profile]
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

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
from vilam_viz.models import streaming as streaming_mod
from vilam_viz.models.configuration_vanp import InferenceConfig, VanpPreset
from vilam_viz.models.streaming import (
    INT8_MAX_ABS,
    INT8_MIN_COSINE,
    CalibrationFrames,
    map_difference,
    resolve_precision,
)

ROOT = Path(__file__).resolve().parent.parent
SAMPLE_TEACHER = ROOT / "recordings" / "models" / "sample_teacher"
CAMERA_HZ = 15.0


SAMPLE_BAG = ROOT / "recordings" / "sample" / "scenario2_seed0.bag"
FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_tile", "amx_int8")


def cpu_model() -> tuple[str, list[str]]:
    """The CPU's model name and which of FLAGS it has (/proc/cpuinfo, as lscpu reads it)."""
    try:
        info = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return "unknown", []
    lines = info.splitlines()
    name = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), "?")
    flags = next((ln.split(":", 1)[1].split() for ln in lines if ln.startswith("flags")), [])
    return name, [f for f in FLAGS if f in flags]


def matmul_peak(n: int = 2048, repeats: int = 10) -> float:
    """torch's float32 matmul GFLOP/s on the current threads (best of `repeats`, n×n)."""
    a, b = torch.rand(n, n), torch.rand(n, n)
    for _ in range(3):
        a @ b
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best / 1e9


def sample_frames(n: int, every: int = 3, offset: int = 0) -> list[np.ndarray]:
    """RGB camera frames of the sample recording through the project's frame reading."""
    from vilam_viz.recording import open_recording

    out: list[np.ndarray] = []
    for i, frame in enumerate(open_recording(SAMPLE_BAG).frames()):
        if i >= offset and (i - offset) % every == 0:
            out.append(frame.image.rgb())
        if len(out) == n:
            break
    return out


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


def _flops(module: torch.nn.Module, inputs: Sequence[torch.Tensor]) -> int:
    """FLOPs of one call of `module` on `inputs` (torch's FLOP counter)."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        module(*inputs)
    return int(counter.get_total_flops())


def backbone_flops(stream: StreamingAttention) -> int:
    """FLOPs of one frame's backbone pass of a stream's models (shared units counted once)."""
    from vilam_viz.models.runtime import BackbonePass

    module = BackbonePass(list(stream.models.values()), stream.shared_units)
    return _flops(module, [torch.rand(1, 3, *stream.cfg.image_size)])


def bench_runtimes(
    name: str,
    preset: VanpPreset,
    teacher: VanpModel,
    frames: list[np.ndarray],
    warmup: int,
    compile_too: bool,
    peak: float,
) -> None:
    """Teacher + student (shared trunk) streamed with each backbone runtime and precision, side by
    side: frames/s, GFLOP/s, fraction of the float32 matmul peak, map difference vs torch fp32."""
    from vilam_viz.models.runtime import AUTO_ORDER, INT8_ORDER, resolve_runtime, runtime_available

    student = student_of(teacher, preset)
    pair = {"teacher": teacher, "student": student}
    fp32 = InferenceConfig(precision="float32", channels_last=True)
    options: list[tuple[str, InferenceConfig]] = [
        ("torch float32, channels-last", fp32),
        ("torch bfloat16, channels-last", fp32.model_copy(update={"precision": "bfloat16"})),
    ]
    if compile_too:
        options.append(
            ("torch.compile float32", fp32.model_copy(update={"runtime": "torch_compile"}))
        )
    for rt in ("onnxruntime", "openvino"):
        if runtime_available(rt):
            options.append((f"{rt} float32", fp32.model_copy(update={"runtime": rt})))
            if rt == "onnxruntime":  # its own default, off in the project's (docs/models.md)
                options.append(
                    (
                        f"{rt} float32, spinning",
                        fp32.model_copy(update={"runtime": rt, "spinning": True}),
                    )
                )
            # before the whole-frame graph: the backbone in the runtime, the heads in torch
            options.append(
                (
                    f"{rt} float32, backbone only (frame_graph off)",
                    fp32.model_copy(update={"runtime": rt, "frame_graph": False}),
                )
            )
        else:
            extra = "onnx" if rt == "onnxruntime" else "openvino"
            print(f"  ({rt} not installed: pip install 'vilam-viz[{extra}]')")
    if runtime_available("openvino"):
        options.append(
            (
                "openvino bf16 hint",
                fp32.model_copy(update={"runtime": "openvino", "precision": "bfloat16"}),
            )
        )
    if runtime_available("onnxruntime"):
        for rt in INT8_ORDER:
            if runtime_available(rt):
                options.append(
                    (f"{rt} int8", fp32.model_copy(update={"runtime": rt, "precision": "int8"}))
                )
    calib = sample_frames(24, every=5, offset=1)  # not the frames timed and compared
    # what precision auto + runtime auto (the paper preset's) runs on this CPU, decided by the
    # same load check a run makes, on these calibration frames
    options.append(("auto", fp32.model_copy(update={"precision": "auto", "runtime": "auto"})))
    print(
        f"\n{name}: teacher + student (LoRA on {preset.student.backbone_targets}), shared trunk, "
        f"one backbone pass per frame, batch 1; {torch.get_num_threads()} threads; "
        f"auto = {resolve_runtime('auto')} (order {AUTO_ORDER}; int8 {INT8_ORDER}); int8 "
        f"calibrated on {len(calib) // 2 + len(calib) % 2} and checked on {len(calib) // 2} "
        f"frames of {SAMPLE_BAG.relative_to(ROOT)}; load average "
        + " ".join(f"{x:.2f}" for x in os.getloadavg())
    )
    variants = []
    auto_note = ""
    for label, inf in options:
        t0 = time.perf_counter()
        if inf.precision == "int8":
            # timed whatever the load-time check says (no bound), so int8 is measured beside
            # float32; the check's verdict is printed (a stream outside it would run float32)
            stream = StreamingAttention(
                pair, inference=inf, calibration=calib, int8_tolerance=(float("inf"), -1.0)
            )
            chk = stream.int8_check
            assert chk is not None
            label += (
                f" (load check: max abs {chk.max_abs:.3f}, cos {chk.min_cosine:.5f}: "
                f"{'within' if chk.within() else 'OUTSIDE'} tolerance: a stream asking for "
                f"int8 {'runs int8' if chk.within() else 'falls back to float32'})"
            )
        elif label == "auto":
            stream = StreamingAttention(
                pair,
                inference=inf,
                calibration=CalibrationFrames("the benchmark's calibration frames", lambda: calib),
            )
            label = f"auto: {stream.precision} in {stream.runtime}"
            auto_note = stream.precision_note or "torch: no int8 tried"
        else:
            stream = StreamingAttention(pair, inference=inf)
        variants.append((label, [stream]))
        print(f"  built {label} in {time.perf_counter() - t0:.1f} s")
    flops = backbone_flops(variants[0][1][0])
    whole = frame_flops(variants[0][1][0])
    print(
        f"  the pair's backbone pass: {flops / 1e9:.2f} GFLOP a frame, the whole frame "
        f"(+ embeddings, history Transformers, maps) {whole / 1e9:.2f} (torch's FLOP counter); "
        f"GFLOP/s below count the backbone's only; 20 frames/s needs {flops * 20 / 1e9:.0f} "
        "GFLOP/s"
    )
    for label, (stream,) in variants:
        how = "one call a frame" if stream.frame_graph else "backbone call + torch heads"
        print(f"  {label.split(' (load check')[0]}: {how}")
    times = run_interleaved(variants, frames, warmup)
    # the peak again after the timing: on a shared machine either measurement may be depressed,
    # and the higher one makes the fraction the stricter
    after = matmul_peak()
    print(
        f"  matmul peak before {peak:.0f}, after {after:.0f} GFLOP/s: fractions below use "
        f"{max(peak, after):.0f}"
    )
    peak = max(peak, after)
    compare = sample_frames(8, every=5, offset=3)  # disjoint from calib

    def maps_of(stream: StreamingAttention) -> list[np.ndarray]:
        out = []
        for i, img in enumerate(compare):
            res = stream.step(img, 10**12 + round(i * 1e9 / CAMERA_HZ), "cmp")
            out += [m for k in sorted(res) for m in (res[k].vanp_map, res[k].history_map)]
        return out

    ref = maps_of(variants[0][1][0])
    fps_of: dict[str, float] = {}
    for label, streams in variants:
        diff = map_difference(ref, maps_of(streams[0]))
        if label.startswith("auto"):
            auto_diff = diff
        if "int8" in label:
            tol, tol_text = diff.within(), f"int8 tol {INT8_MAX_ABS:g} / cos {INT8_MIN_COSINE:g}"
        elif "bf16" in label or "bfloat16" in label:
            tol, tol_text = diff.max_abs <= 1e-2, "tol 1e-2"
        else:
            tol, tol_text = diff.max_abs <= 1e-5, "tol 1e-5"
        fps = 1.0 / float(np.median(times[label][0]))
        fps_of[label] = fps
        print(
            fmt(label.split(" (load check")[0], times[label])
            + f" | {flops * fps / 1e9:6.1f} GFLOP/s = {flops * fps / 1e9 / peak:5.1%} of peak"
            + f" | maps vs torch fp32 on {len(compare)} sample frames: max|diff| "
            f"{diff.max_abs:.1e}, cos {diff.min_cosine:.6f} ({tol_text}: "
            f"{'ok' if tol else 'FAIL'})"
        )
    best32 = max((v, k) for k, v in fps_of.items() if "float32" in k and not k.startswith("auto"))
    frac = flops * best32[0] / 1e9 / peak
    print(
        f"  goal (paper configuration, float32, batch 1): >= 40 % of peak "
        f"({0.4 * peak:.0f} GFLOP/s of {peak:.0f}): {frac:.1%} "
        f"({'met' if frac >= 0.4 else 'NOT met'}); >= 20 frames/s: {best32[0]:.1f} "
        f"({'met' if best32[0] >= 20 else 'NOT met'}), best float32 = {best32[1]}"
    )
    for k, v in fps_of.items():
        if "int8" in k and not k.startswith("auto"):
            print(f"  beside it, {k.split(' (load')[0]}: {v:.1f} frames/s ({v / best32[0]:.2f}×)")
    auto = next(k for k in fps_of if k.startswith("auto"))
    print(
        f"  precision auto + runtime auto (the paper preset) on this CPU runs {auto[6:]}: "
        f"{fps_of[auto]:.1f} frames/s ({fps_of[auto] / best32[0]:.2f}× the best float32), maps "
        f"vs torch fp32 max|diff| {auto_diff.max_abs:.1e}, cos {auto_diff.min_cosine:.6f}; "
        f"its load check: {auto_note}"
    )
    print("  load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()))


def frame_flops(stream: StreamingAttention) -> int:
    """FLOPs of one streamed frame of a stream's models: the backbone pass (shared units once),
    each model's embedding, history Transformer and maps (`FramePass`)."""
    from vilam_viz.models.runtime import FramePass, frame_example

    module = FramePass(list(stream.models.values()), stream.shared_units).eval()
    return _flops(module, frame_example(module, stream.cfg.image_size))


def stage_of(units: list[int]) -> list[str]:
    """Stage name (stem, layer1..4) of each ResNet unit index, from the blocks per stage."""
    names = ["stem"]
    for stage, count in enumerate(units, start=1):
        names += [f"layer{stage}"] * count
    return names


def bench_frame_parts(preset: VanpPreset, teacher: VanpModel, repeats: int) -> None:
    """Where a streamed frame's time goes, not only the backbone's: the paper pair in the auto
    runtime with the backbone alone compiled (heads in torch) against the whole-frame graph;
    preprocessing, the backbone call, the heads at torch's threads and at one, the frame graph's
    call and the full `step` of each, interleaved, wall and process CPU time (median)."""
    from vilam_viz.models.preprocess import prepare
    from vilam_viz.models.runtime import resolve_runtime

    rt = resolve_runtime("auto")
    if rt == "torch":
        print("\n(no compiled runtime installed: no frame breakdown)")
        return
    student = student_of(teacher, preset)
    pair = {"teacher": teacher, "student": student}
    inf = InferenceConfig(precision="float32", channels_last=True, runtime=rt)
    split = StreamingAttention(pair, inference=inf.model_copy(update={"frame_graph": False}))
    whole = StreamingAttention(pair, inference=inf)
    frames = sample_frames(16, every=3)
    size = teacher.cfg.image_size
    for i, img in enumerate(frames[:6]):
        split.step(img, 10**9 + round(i * 1e9 / CAMERA_HZ), "w")
        whole.step(img, 10**9 + round(i * 1e9 / CAMERA_HZ), "w")
    x = split._input(frames[0])
    with torch.inference_mode():
        feats, _ = split._features(x)
    threads = torch.get_num_threads()

    def heads(i: int, th: int) -> None:
        torch.set_num_threads(th)
        try:
            with torch.inference_mode():
                split._advance(x, (feats, {}), 10**11 + round(i * 1e9 / CAMERA_HZ), f"h{th}")
        finally:
            torch.set_num_threads(threads)

    parts: list[tuple[str, Any]] = [
        ("preprocess (resize, scale, layout)", lambda i: split._input(frames[i % 16])),
        ("backbone call alone", lambda i: split._features(x)),
        (f"heads in torch, {threads} threads", lambda i: heads(i, threads)),
        ("heads in torch, 1 thread", lambda i: heads(i, 1)),
        (
            "step, backbone + torch heads",
            lambda i: split.step(frames[i % 16], 10**10 + round(i * 1e9 / CAMERA_HZ), "a"),
        ),
        ("prepare for the frame graph", lambda i: prepare(frames[i % 16], size).numpy()),
        (
            "step, whole-frame graph",
            lambda i: whole.step(frames[i % 16], 10**10 + round(i * 1e9 / CAMERA_HZ), "a"),
        ),
    ]
    wall: dict[str, list[float]] = {k: [] for k, _ in parts}
    cpu: dict[str, list[float]] = {k: [] for k, _ in parts}
    for i in range(repeats + 3):
        for label, fn in parts:
            t0, c0 = time.perf_counter(), time.process_time()
            fn(i)
            if i >= 3:
                wall[label].append(time.perf_counter() - t0)
                cpu[label].append(time.process_time() - c0)
    print(
        f"\na streamed frame of the paper pair, {rt}, {threads} threads, batch 1, {repeats} runs "
        f"interleaved, median wall / process CPU (load average {os.getloadavg()[0]:.2f}):"
    )
    for label, _ in parts:
        print(
            f"    {label:<36} {np.median(wall[label]) * 1e3:8.2f} ms wall "
            f"{np.median(cpu[label]) * 1e3:8.2f} ms CPU"
        )


def bench_profile(preset: VanpPreset, teacher: VanpModel, repeats: int, peak: float) -> None:
    """Where the paper pair's backbone time goes, per ResNet stage (torch and ONNX Runtime), and
    what runtime options do to it, batch 1, interleaved."""
    from torch.utils.flop_counter import FlopCounterMode

    from vilam_viz.models.runtime import (
        BackbonePass,
        compile_backbone,
        export_onnx,
        ort_session,
        runtime_available,
    )

    student = student_of(teacher, preset).merged()
    models = [teacher, student]
    shared = streaming_mod.shared_unit_count(models)
    module = BackbonePass(models, shared).eval()
    resnet = teacher.visual_encoder
    blocks = [len(getattr(resnet, f"layer{i}")) for i in range(1, 5)]
    stages = stage_of(blocks)
    x = torch.rand(1, 3, *teacher.cfg.image_size)
    # torch, per unit: FLOPs and median time (channels-last float32, the shipped torch path)
    cl = torch.channels_last
    units = [*module.trunk, *[u for head in module.heads for u in head]]
    owner = [f"trunk.{i}" for i in range(len(module.trunk))] + [
        f"head{j}.{k}" for j, head in enumerate(module.heads) for k in range(len(head))
    ]
    ucl = [u.to(memory_format=cl) for u in units]  # type: ignore[call-overload]
    per: dict[str, list[Any]] = {}
    with torch.inference_mode():
        y = ((x - module.mean) / module.std).contiguous(memory_format=cl)
        inputs = []
        trunk_out = y
        for i, u in enumerate(ucl):
            if owner[i] == "head0.0" or (owner[i].startswith("head") and owner[i].endswith(".0")):
                y = trunk_out
            inputs.append(y)
            y = u(y)
            if i == len(module.trunk) - 1:
                trunk_out = y
        flops, shapes = [], []
        for u, inp in zip(ucl, inputs, strict=True):
            c = FlopCounterMode(display=False)
            with c:
                u(inp)
            flops.append(c.get_total_flops())
            shapes.append(tuple(inp.shape[2:]))
        times = [[] for _ in ucl]
        for _ in range(repeats):
            for i, (u, inp) in enumerate(zip(ucl, inputs, strict=True)):
                t0 = time.perf_counter()
                u(inp)
                times[i].append(time.perf_counter() - t0)
    for i, o in enumerate(owner):
        idx = int(o.split(".")[1]) + (0 if o.startswith("trunk") else shared)
        key = stages[idx] + ("" if o.startswith("trunk") else f" (model {o[4]})")
        per.setdefault(key, [0.0, 0.0, ()])
        per[key][0] += float(np.median(times[i]))
        per[key][1] += flops[i]
        if not per[key][2]:
            per[key][2] = shapes[i]  # the stage's input grid
    total_t = sum(v[0] for v in per.values())
    print(
        f"\nprofile, paper pair's backbone, batch 1, {torch.get_num_threads()} threads, "
        f"{repeats} runs, median per unit (load average {os.getloadavg()[0]:.2f}); "
        f"peak {peak:.0f} GFLOP/s"
    )
    print("  torch float32 channels-last, per stage (input grid h×w):")
    for key, (t, f, hw) in per.items():
        print(
            f"    {key:<18} {t * 1e3:7.2f} ms {t / total_t:6.1%} of time  {f / 1e9:5.3f} GFLOP "
            f"{f / sum(v[1] for v in per.values()):6.1%} of FLOPs  {f / t / 1e9:6.1f} GFLOP/s "
            f"({f / t / 1e9 / peak:5.1%} of peak)  input {hw[0]}×{hw[1]}"
        )
    if not runtime_available("onnxruntime"):
        print("  (onnxruntime not installed: no ORT profile or options)")
        return
    import json
    import re
    import tempfile

    model = export_onnx(module, x)
    arr = x.numpy()
    with tempfile.TemporaryDirectory() as tmp:
        sess = ort_session(
            model,
            torch.get_num_threads(),
            {"enable_profiling": True, "profile_file_prefix": f"{tmp}/ort"},
        )
        for _ in range(repeats):
            sess.run(None, {"images": arr})
        events = json.loads(Path(sess.end_profiling()).read_text())
    pat = re.compile(r"/(?:trunk\.(\d+)|head(\d+)\.(\d+))/")
    ort_t: dict[str, float] = {}
    for ev in events:
        if ev.get("cat") != "Node" or not ev["name"].endswith("_kernel_time"):
            continue
        m = pat.search(ev["name"])
        if m is None:
            key = "other (normalise)"
        elif m.group(1) is not None:
            key = stages[int(m.group(1))]
        else:
            key = stages[shared + int(m.group(3))] + f" (model {m.group(2)})"
        ort_t[key] = ort_t.get(key, 0.0) + ev["dur"] * 1e-6 / repeats
    total = sum(ort_t.values())
    print("  ONNX Runtime float32 (its profiler, kernel time per run):")
    for key, t in ort_t.items():
        f = per.get(key, [0.0, 0.0])[1]
        rate = f"{f / t / 1e9:6.1f} GFLOP/s ({f / t / 1e9 / peak:5.1%} of peak)" if f else ""
        print(f"    {key:<18} {t * 1e3:7.2f} ms {t / total:6.1%} of time  {rate}")
    # runtime options on the same exported model, interleaved
    threads = torch.get_num_threads()
    opts: list[tuple[str, Any]] = [
        ("ORT all, spinning (default)", ("onnxruntime", {})),
        ("ORT all, no spinning", ("onnxruntime", {"allow_spinning": False})),
        ("ORT extended", ("onnxruntime", {"graph_optimization_level": "extended"})),
        ("ORT basic", ("onnxruntime", {"graph_optimization_level": "basic"})),
        ("ORT parallel execution", ("onnxruntime", {"execution_mode": "parallel"})),
        ("ORT 1 thread", ("onnxruntime", {}, 1)),
    ]
    if runtime_available("openvino"):
        opts += [
            ("OpenVINO LATENCY (default)", ("openvino", {})),
            ("OpenVINO THROUGHPUT", ("openvino", {"PERFORMANCE_HINT": "THROUGHPUT"})),
            ("OpenVINO LATENCY, NUM_STREAMS 1", ("openvino", {"NUM_STREAMS": 1})),
            ("OpenVINO 1 thread", ("openvino", {}, 1)),
        ]
    fns = []
    for label, spec in opts:
        rt, o = spec[0], spec[1]
        th = spec[2] if len(spec) > 2 else threads
        fns.append(
            (label, compile_backbone(module, rt, x, threads=th, onnx_model=model, options=o))
        )
    # the two models' layer4 as one chain of grouped convolutions (BackbonePass(fuse_heads=True))
    fused = BackbonePass(models, shared, fuse_heads=True).eval()
    fused_model = export_onnx(fused, x)
    for rt in ("onnxruntime", "openvino"):
        if runtime_available(rt):
            fn = compile_backbone(fused, rt, x, onnx_model=fused_model)
            fns.append((f"{'ORT' if rt == 'onnxruntime' else 'OpenVINO'} fused layer4 heads", fn))
    with torch.inference_mode():
        want = module(x)
    ts: dict[str, list[float]] = {k: [] for k, _ in fns}
    for r in range(repeats + 3):
        for label, fn in fns:
            t0 = time.perf_counter()
            out = fn(x)
            if r >= 3:
                ts[label].append(time.perf_counter() - t0)
    print("  runtime options, the pair's backbone pass alone, batch 1, interleaved:")
    fl = sum(v[1] for v in per.values())
    for label, fn in fns:
        out = fn(x)
        d = max(float((a - b).abs().max() / b.abs().max()) for a, b in zip(out, want, strict=True))
        t = float(np.median(ts[label]))
        print(
            f"    {label:<34} {t * 1e3:7.2f} ms  {fl / t / 1e9:6.1f} GFLOP/s "
            f"({fl / t / 1e9 / peak:5.1%} of peak)  features max rel diff vs torch {d:.1e}"
        )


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
    ap.add_argument(
        "--profile",
        action="store_true",
        help="Per-stage backbone profile (torch, ONNX Runtime) and runtime options, paper config.",
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    name, flags = cpu_model()
    peak = matmul_peak()
    print(
        f"CPU {name}; vector extensions {', '.join(flags) or 'none of ' + str(FLAGS)}; "
        f"torch float32 matmul peak {peak:.0f} GFLOP/s on {torch.get_num_threads()} threads "
        f"(2048×2048, best of 10)"
    )
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads "
        f"(OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}), "
        f"{os.cpu_count()} CPUs visible; "
        f"load average {os.getloadavg()[0]:.2f} (a shared machine depresses these figures); "
        f"inference precision 'auto' means {resolve_precision('auto')} on this CPU"
    )
    if args.profile:
        paper = load_preset(preset=PAPER_PRESET)
        teacher = build_model(paper.model).eval()
        bench_frame_parts(paper, teacher, args.frames)
        bench_profile(paper, teacher, args.frames, peak)
        return
    if args.runtimes:
        paper = load_preset(preset=PAPER_PRESET)
        teacher = build_model(paper.model).eval()
        frames = sample_frames(args.frames + args.warmup, every=2)
        bench_runtimes(
            "paper configuration", paper, teacher, frames, args.warmup, args.compile, peak
        )
        return
    frames = camera_frames(args.frames + args.warmup)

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
