"""Replay benchmark: end-to-end frames/s with and without Rerun logging, .rrd size per frame,
and peak memory for a recording twice as long (each run in a fresh process).

    .venv/bin/python benchmarks/replay.py            # the sample recording + sample models
    .venv/bin/python benchmarks/replay.py --profile  # cProfile of one run (top functions)
    .venv/bin/python benchmarks/replay.py --minute --baseline ../base --repeats 3
        # the goal of issue 25: the 60 s scenario-1 recording, this tree against a checkout
    .venv/bin/python benchmarks/replay.py --recording PATH   # any recording instead

What frames/s measures: wall (and CPU) time from the first frame's record (the `on_frame`
callback, once that frame is decoded, perceived, planned, handed to the sinks and written to
frames.jsonl) to the end of `replay_recording` (sinks closed: the `.rrd` flushed, metrics.json
written), over the frames after the first. Interpreter start-up, imports, model loading and the
first frame are not in it ("wall time after start-up"); with the pipeline the prefetch thread has
perceived the first batch (8 frames) by then, a small head start. CPU time is the process's
(every thread) plus its joined children's (a sink process). A child run's JSON line (`--child`)
also gives the CPU a frame apart (`cpu_ms`): the replay process's from the first frame, and its
children's user and system time (a sink process's from its start, its ~1 s of imports included).

`--minute`: the issue's 60 s recording of scenario 1 (trial 0, the expert driving), generated once
with this tree's simulator into `<temp dir>/vilam-replay-bench/` and reused (delete it to make it
again). Scenario 1's expert reaches its goal after 23 s (231 frames), so the goal is moved 32 m
further along the same street (`goal.x=[46,47]`, `bounds` widened, `timeout_s=80`): 60.0 s, 601
camera frames at 10 Hz, the scene's first 23 s the scenario's own.

`--baseline CHECKOUT`: only the goal setting (3 maps, 4 planners, `.rrd`, the default pipeline;
`--set` overrides apply to both trees), run `--repeats` times with this tree's package and with CHECKOUT's package first on PYTHONPATH
(the same child code, the process started in that tree so its sample models are found),
alternating which goes first; prints every run with the load average, the best and the median
of each, the ratio (median and best) and each against 60 frames/s (issue 25: >= 2x the code of
8be69cb and >= 60 frames/s, wall time after start-up, on a 60 s recording).

Models: the committed sample teacher and students when present, else stand-ins (printed).
The configuration is the default replay: three maps (teacher, VLM target, student) and four
planners (DWA-LiDAR, VLM online, VANP, ViLAM), plus the demo's two-variant setting. Each setting
runs the sequential path (`pipeline.prefetch=false`) and the default pipeline (prefetch thread,
batched backbone; the Rerun sink in a child process for a recording of 300 frames or more,
`pipeline.sink_process: auto`, so on `--minute` but not on the sample) interleaved, so both see
the same machine; `--sink-process` adds the pipeline with the Rerun sink in a child process
whatever the length (`pipeline.sink_process=true`). Goals (issue 15): at least 60
frames/s with `.rrd` and 40 for the demo's two variants on 2 cores, under 40 KB per frame, flat
memory. The machine may be shared: the load average is printed, and frames per CPU-second
beside frames per wall-second.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "recordings" / "sample" / "scenario2_seed0.bag"
GOAL_FPS = 60.0  # 3 maps, 4 planners, .rrd
GOAL_DEMO_FPS = 40.0  # the demo's two variants
GOAL_KB = 40.0
SEQUENTIAL = ["pipeline.prefetch=false", "pipeline.sink_process=false"]  # as before issue 15
SINK_PROCESS = ["pipeline.sink_process=true"]


def child(
    recording: Path,
    out: Path,
    rerun: bool,
    variants: bool,
    profile: bool,
    runtime: str = "",
    extra: list[str] | None = None,
    tree: Path = ROOT,
) -> None:
    """One replay in this process with `tree`'s package; prints a JSON line of its figures."""
    sys.path.insert(0, str(tree))
    from vilam_viz.cli.demo import fall_back_to_standins
    from vilam_viz.config import load_config
    from vilam_viz.replay.config import DEMO_PRESET, ReplayConfig
    from vilam_viz.replay.run import replay_recording
    from vilam_viz.viz import replay_sinks

    sets = ["run_variants=[]"] if not variants else []
    if not rerun:
        sets.append("rerun.enabled=false")
    if not variants:  # the default replay's image handling (the recording's own JPEG bytes)
        sets.append("rerun.image=recorded")
    if runtime:  # the models' backbone runtime (models.runtime)
        sets.append(f"models.runtime={runtime}")
    sets += extra or []
    cfg = load_config(ReplayConfig, None, sets, preset=DEMO_PRESET)
    cfg, warnings = fall_back_to_standins(cfg)
    state: dict[str, float] = {}

    def first(_: object) -> None:
        if "t0" not in state:  # time from the first frame: model loading is not replay speed
            state["t0"], state["c0"] = time.perf_counter(), time.process_time()

    prof = None
    if profile:
        import cProfile

        prof = cProfile.Profile()
        prof.enable()
    summary = replay_recording(recording, cfg, out, on_frame=first, make_sinks=replay_sinks)
    wall = time.perf_counter() - state["t0"]
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)  # the sink process (joined at close)
    own = time.process_time() - state["c0"]
    cpu = own + kids.ru_utime + kids.ru_stime
    if prof is not None:
        import pstats

        prof.disable()
        pstats.Stats(prof, stream=sys.stderr).sort_stats("tottime").print_stats(25)
    rrd = out / "replay.rrd"
    n = summary.frames - 1  # frames after the first
    print(
        json.dumps(
            {
                "frames": summary.frames,
                "fps_wall": n / wall,
                "fps_cpu": n / cpu,
                # CPU a frame: this process's (from the first frame), its children's (a sink
                # process, from its start; its user and system time)
                "cpu_ms": {
                    "replay": 1e3 * own / n,
                    "children_user": 1e3 * kids.ru_utime / n,
                    "children_sys": 1e3 * kids.ru_stime / n,
                },
                "rrd_bytes": rrd.stat().st_size if rrd.exists() else 0,
                "rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                "rss_children_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
                "stages_ms": {
                    k.removeprefix("latency/"): round(v["mean"], 2)
                    for k, v in summary.summary.items()
                    if k.startswith("latency/") and "/plan/" not in k and v.get("mean") is not None
                },
                "standins": warnings,
            }
        )
    )


def run_child(
    recording: Path,
    rerun: bool,
    variants: bool = False,
    profile: bool = False,
    runtime: str = "",
    sets: list[str] | None = None,
    tree: Path = ROOT,
) -> dict[str, Any]:
    """One replay in a fresh process (with `tree`'s package first on the path)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, __file__, "--child", str(recording), str(Path(tmp) / "run")]
        cmd += ["--tree", str(tree)]
        cmd += ["--rerun" if rerun else "--no-rerun"]
        cmd += ["--variants"] if variants else []
        cmd += ["--profile"] if profile else []
        cmd += ["--runtime", runtime] if runtime else []
        cmd += [f"--set={x}" for x in sets or []]
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), *_pythonpath()])}
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=tree, env=env)
        if res.returncode != 0:
            raise SystemExit(f"child failed:\n{res.stderr[-3000:]}")
        if profile:
            print(res.stderr[-6000:])
        return json.loads(res.stdout.strip().splitlines()[-1])


def _pythonpath() -> list[str]:
    """PYTHONPATH entries other than this tree (kept behind the tree a child runs)."""
    parts = os.environ.get("PYTHONPATH", "").split(os.pathsep)
    return [p for p in parts if p and Path(p).resolve() != ROOT]


def _fps(r: dict[str, Any]) -> float:
    return float(r["fps_wall"])


def _kid(r: dict[str, Any]) -> str:
    kb = r.get("rss_children_kb", 0)
    return f" (+ sink process {kb / 1024:.0f} MB)" if kb else ""


def _load() -> tuple[float, float, float]:
    one, five, fifteen = os.getloadavg()
    return round(one, 1), round(five, 1), round(fifteen, 1)


def long_recording(tmp: Path, duration_s: float) -> Path:
    """The sample's scenario and seed, `duration_s` long (the simulator, deterministic)."""
    sys.path.insert(0, str(ROOT))
    from vilam_viz.sim import generate_recording

    path = tmp / f"scenario2_seed0_{duration_s:g}s.bag"
    sets = ["rates.jpeg_quality=60", "rates.odom_hz=30"]  # as the sample (recordings/README.md)
    return generate_recording(2, 0, path, "ros1", duration_s=duration_s, sets=sets)


MINUTE_SETS = ["goal.x=[46.0,47.0]", "bounds=[-4.0,52.0,-6.5,6.5]", "timeout_s=80"]


def minute_recording() -> Path:
    """Scenario 1, trial 0, 60 s (the goal moved further: see the module docstring), cached."""
    path = Path(tempfile.gettempdir()) / "vilam-replay-bench" / "scenario1_seed0_60s.bag"
    if not path.exists():
        sys.path.insert(0, str(ROOT))
        from vilam_viz.sim import generate_recording

        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name("partial_" + path.name)
        generate_recording(1, 0, tmp, "ros1", duration_s=60.0, sets=MINUTE_SETS)
        tmp.replace(path)
    return path


def cpu_line() -> str:
    """The CPU model, vector extensions and float32 matmul peak (benchmarks/evaluate.py's)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "bench_evaluate", ROOT / "benchmarks" / "evaluate.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # registered first, as dataclasses there look their module up
    spec.loader.exec_module(mod)
    return str(mod.cpu_line())


def _median(xs: list[float]) -> float:
    ys = sorted(xs)
    n = len(ys)
    return ys[n // 2] if n % 2 else (ys[n // 2 - 1] + ys[n // 2]) / 2


def compare_baseline(
    recording: Path, baseline: Path, repeats: int, sets: list[str] | None = None
) -> None:
    """The goal setting with this tree and `baseline`, alternating; ratios and the goal
    (`sets`: config overrides for both trees' runs, e.g. pipeline.sink_process=true)."""
    arms = [("this tree", ROOT), (f"baseline {baseline.name}", baseline.resolve())]
    runs: dict[str, list[dict[str, Any]]] = {a: [] for a, _ in arms}
    print(
        f"goal setting: 3 maps, 4 planners, .rrd, default pipeline; {repeats} run(s) each, "
        "alternating which tree goes first"
    )
    for r in range(repeats):
        for j in range(len(arms)):
            label, tree = arms[(j + r) % len(arms)]
            before = _load()
            res = run_child(recording, True, sets=sets, tree=tree)
            runs[label].append(res)
            print(
                f"  run {r + 1} {label:18s} {res['fps_wall']:6.1f} frames/s wall "
                f"{res['fps_cpu']:6.1f} frames/CPU-s ({1e3 / res['fps_cpu']:5.1f} ms CPU a "
                f"frame), {res['frames']} frames; load {before[0]} before, {_load()[0]} after",
                flush=True,
            )
    for note in runs[arms[0][0]][0]["standins"]:
        print(f"# stand-in: {note}")
    (new, _), (old, _) = arms
    fig = {
        k: (
            _median([x["fps_wall"] for x in runs[k]]),
            max(x["fps_wall"] for x in runs[k]),
            _median([x["fps_cpu"] for x in runs[k]]),
        )
        for k in runs
    }
    for k, (med, best, cpu) in fig.items():
        print(f"{k}: median {med:.1f} frames/s wall (best {best:.1f}), {cpu:.1f} frames/CPU-s")
    (nm, nb, nc), (om, ob, oc) = fig[new], fig[old]
    print(
        f"this tree / {old}: {nm / om:.2f}x wall (median; best {nb / ob:.2f}x), "
        f"{nc / oc:.2f}x per CPU-second; goal >= 2x: {'met' if nm / om >= 2 else 'NOT met'}"
    )
    print(
        f"against {GOAL_FPS:g} frames/s: this tree {nm / GOAL_FPS:.2f}x (median wall; "
        f"{nc / GOAL_FPS:.2f}x per CPU-second), {old} {om / GOAL_FPS:.2f}x; goal: "
        f"{'met' if nm >= GOAL_FPS else 'NOT met'}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", nargs=2, metavar=("RECORDING", "OUT"))
    ap.add_argument("--rerun", dest="rerun", action="store_true", default=True)
    ap.add_argument("--no-rerun", dest="rerun", action="store_false")
    ap.add_argument("--variants", action="store_true")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--repeats", type=int, default=2, help="runs per setting (best is printed)")
    ap.add_argument("--runtime", default="", help="models.runtime for every run (default: none)")
    ap.add_argument("--set", action="append", default=[], help="a config override for the run")
    ap.add_argument("--tree", type=Path, default=ROOT, help=argparse.SUPPRESS)  # (children)
    ap.add_argument("--recording", type=Path, help="replay this recording instead of the sample")
    ap.add_argument(
        "--minute", action="store_true", help="the 60 s scenario-1 recording (generated once)"
    )
    ap.add_argument(
        "--baseline",
        type=Path,
        help="only the goal setting, this tree against CHECKOUT's package, interleaved",
    )
    ap.add_argument(
        "--sink-process",
        action="store_true",
        help="also time the pipeline with the Rerun sink in a child process (.rrd settings)",
    )
    ap.add_argument(
        "--compare-runtime",
        metavar="NAME",
        default="",
        help="only: default models vs models.runtime=NAME, interleaved (3 maps, 4 planners, .rrd)",
    )
    args = ap.parse_args()
    if args.child:
        child(
            Path(args.child[0]),
            Path(args.child[1]),
            args.rerun,
            args.variants,
            args.profile,
            args.runtime,
            args.set,
            args.tree,
        )
        return
    recording = (args.recording or (minute_recording() if args.minute else SAMPLE)).resolve()
    if not recording.exists():
        raise SystemExit(f"{recording}: no such recording")
    print(f"# {cpu_line()}; {os.cpu_count()} CPUs; load average {_load()}")
    print(f"# recording: {recording}")
    if args.baseline is not None:
        compare_baseline(recording, args.baseline, args.repeats, args.set)
        print(f"# load average {_load()}")
        return
    if args.compare_runtime:
        pairs = [
            (
                run_child(recording, True),
                run_child(recording, True, runtime=args.compare_runtime),
            )
            for _ in range(args.repeats)
        ]
        for i, (a, b) in enumerate(pairs):
            print(
                f"round {i}: torch {a['fps_wall']:.1f} frames/s ({a['fps_cpu']:.1f}/CPU-s), "
                f"models.runtime={args.compare_runtime} {b['fps_wall']:.1f} ({b['fps_cpu']:.1f}/CPU-s)"
                f", {b['fps_wall'] / a['fps_wall']:.2f}x; goal {GOAL_FPS:g} frames/s: "
                f"{'met' if b['fps_wall'] >= GOAL_FPS else 'NOT met'}; stages (ms) {b['stages_ms']}"
            )
        print(f"# load average {_load()}")
        return
    if args.profile:
        run_child(recording, True, profile=True, sets=args.set)
        return

    def modes(rerun: bool) -> list[tuple[str, list[str]]]:
        out = [("sequential", SEQUENTIAL), ("pipeline", [])]
        if args.sink_process and rerun:
            out.append(("+sink proc", SINK_PROCESS))
        return out

    def measure(rerun: bool, variants: bool = False) -> dict[str, list[dict[str, Any]]]:
        """`repeats` runs of each path, interleaved (best first)."""
        runs: dict[str, list[dict[str, Any]]] = {label: [] for label, _ in modes(rerun)}
        for _ in range(args.repeats):
            for label, sets in modes(rerun):
                runs[label].append(run_child(recording, rerun, variants, sets=sets))
        return {k: sorted(v, key=_fps, reverse=True) for k, v in runs.items()}

    rows = []
    for name, rerun, variants, goal in (
        ("3 maps, 4 planners, no Rerun logging", False, False, None),
        ("3 maps, 4 planners, Rerun .rrd", True, False, GOAL_FPS),
        ("demo: 2 variants (4 maps, 5 planners)", True, True, GOAL_DEMO_FPS),
    ):
        before = _load()
        got = measure(rerun, variants)
        rows.append((name, got, goal, before, _load()))
    for note in rows[1][1]["pipeline"][0]["standins"]:
        print(f"# stand-in: {note}")
    print(
        "\nsetting                                 path        frames/s (wall)  frames/CPU-s"
        "  KB/frame  load (1-min, before/after)  every run (wall)"
    )
    for name, got, _, before, after in rows:
        for label, runs in got.items():
            r = runs[0]
            kb = r["rrd_bytes"] / 1024 / r["frames"] if r["rrd_bytes"] else float("nan")
            every = " ".join(f"{x['fps_wall']:.1f}" for x in runs)
            print(
                f"{name:39s} {label:10s} {r['fps_wall']:16.1f} {r['fps_cpu']:13.1f} {kb:9.1f}"
                f"  {before[0]:5.1f} / {after[0]:<5.1f}              {every}"
            )
    print()
    for name, got, goal, _, _ in rows:
        seq, pipe = got["sequential"][0], got["pipeline"][0]
        line = (
            f"{name}: pipeline {pipe['fps_wall'] / seq['fps_wall']:.2f}x the sequential path "
            f"wall, {pipe['fps_cpu'] / seq['fps_cpu']:.2f}x per CPU-second"
        )
        if goal is not None:
            met = "met" if pipe["fps_wall"] >= goal else "NOT met"
            line += (
                f"; goal {goal:g} frames/s: {met} ({pipe['fps_wall'] / goal:.2f}x wall, "
                f"{pipe['fps_cpu'] / goal:.2f}x per CPU-second)"
            )
        print(line)
    without, with_rr = rows[0][1]["pipeline"][0], rows[1][1]["pipeline"][0]
    print(
        f"Rerun logging costs {without['fps_wall'] / with_rr['fps_wall']:.2f}x in wall time; "
        f"{with_rr['rrd_bytes'] / 1024 / with_rr['frames'] / GOAL_KB:.2f}x the {GOAL_KB:g} "
        "KB/frame budget"
    )
    seq_rr = rows[1][1]["sequential"][0]
    print("mean per-frame stage latency (ms, sequential, with Rerun):", seq_rr["stages_ms"])
    print("mean per-frame stage latency (ms, pipeline, with Rerun):  ", with_rr["stages_ms"])
    print("(pipeline stages overlap in two threads, so they do not add up to the wall time)")

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        one = long_recording(Path(tmp), 15.0)
        two = long_recording(Path(tmp), 30.0)  # the expert may reach the goal a little sooner
        gen = time.perf_counter() - t0
        a = run_child(one, True)
        b = run_child(two, True)
    print(f"\npeak RSS (fresh process each; recordings generated in {gen:.0f} s):")
    print(f"  {a['frames']:4d} frames: {a['rss_kb'] / 1024:.0f} MB{_kid(a)}")
    print(
        f"  {b['frames']:4d} frames: {b['rss_kb'] / 1024:.0f} MB{_kid(b)}  "
        f"(x{b['frames'] / a['frames']:.2f} "
        f"the frames, x{b['rss_kb'] / a['rss_kb']:.2f} the memory; flat = 1.0)"
    )


if __name__ == "__main__":
    main()
