"""Closed-loop evaluation benchmark: steps/s per method, and the wall time of a small table with
the local executor (1 process), 2 pool processes and Ray (a local instance with 2 CPUs), each
in fresh processes, plus an estimate for the full paper grid.

    .venv/bin/python benchmarks/evaluate.py                    # sample models when present
    .venv/bin/python benchmarks/evaluate.py --executors local,ray --no-steps
        # only the small table, with the local executor and with Ray (2 workers)
    .venv/bin/python benchmarks/evaluate.py --episodes runs/eval_full/episodes.jsonl
        # also: the full grid's wall time estimated from that run's episode lengths

    .venv/bin/python benchmarks/evaluate.py --only-lockstep --lockstep 8 --rounds 2
        # only the lockstep comparison below

Lockstep (issue 25): one small grid (default scenarios 1,2 × 2 trials × 5 methods, 10 s limit,
no .rrd, one worker) run with today's loop (lockstep=0) and with `--lockstep K`, alternately
for `--rounds` rounds, each a fresh `vilam-viz evaluate` command into a fresh folder (start-up
included): the wall-time ratio and how many episodes end the same (outcome, and the same path).
It prints the CPU model, its vector extensions, the measured float32 matmul peak and the load
average first. `--render-model-size` also sets render_model_size=true in the lockstep arm.
`--baseline CHECKOUT` adds an arm, that checkout's loop (e.g. `git worktree add ../base
8be69cb`, the issue's reference), in the same rotation, and prints the other loops' ratios against
it. `--runtime onnxruntime` adds today's loop with `models.runtime=onnxruntime` (opt-in for a
table: docs/evaluation.md). `--floor` adds today's loop on the grid's methods that run no model
(start-up, experts and report included): with `--baseline`, the share of the 4x goal's time budget
(the baseline's wall / 4) that the floor alone takes: what is spent even if every model
episode took no time.

Steps/s: one episode per method (scenario 2, trial 0, 10 s limit = 100 control steps at 10 Hz),
.rrd logging on, models loaded beforehand (loading is not loop speed). Small table: scenario 2 ×
2 trials × 5 methods, 10 s limit (20 episodes), fresh output folder each time. Models: the
committed sample teacher and students when present, else random/untrained stand-ins (printed).
The machine may be shared: the load average is printed with the figures.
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
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
METHODS = ("dwa_lidar", "vlm_online", "vanp", "vilam_no_history", "vilam")


def _sets() -> tuple[list[str], list[str]]:
    """--set overrides replacing sample models that are not in this checkout by stand-ins."""
    sys.path.insert(0, str(ROOT))
    from vilam_viz.config import load_config
    from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
    from vilam_viz.replay.config import resolve_path

    cfg = load_config(EvaluateConfig, None, [], preset=EVALUATE_PRESET)
    sets, notes = [], []
    p = resolve_path(cfg.models.teacher.checkpoint)
    if p is not None and not p.exists():
        sets.append("models.teacher.checkpoint=null")
        notes.append(f"sample teacher {p} missing: RANDOM teacher (same architecture)")
    for name, spec in cfg.models.students.items():
        q = resolve_path(spec.adapters)
        if q is not None and not q.exists():
            sets.append(f"models.students.{name}.adapters=null")
            notes.append(f"sample student {q} missing: {name} is an UNTRAINED stand-in")
    return sets, notes


def child_steps(sets: list[str]) -> None:
    """Steps/s of one episode per method in this process; prints one JSON line."""
    sys.path.insert(0, str(ROOT))
    from vilam_viz.config import load_config
    from vilam_viz.evaluate import EpisodeSpec, run_episode
    from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
    from vilam_viz.evaluate.episode import MethodStacks, run_expert

    cfg = load_config(EvaluateConfig, None, [*sets, "time_limit_s=10.0"], preset=EVALUATE_PRESET)
    out = Path(tempfile.mkdtemp(prefix="bench-eval-"))
    run_expert(cfg, 2, 0, 0, out)
    res = {}
    stacks = MethodStacks()
    for m in METHODS:
        stacks.get(cfg, m)  # load the models first
        rec = run_episode(cfg, EpisodeSpec(2, 0, m, 0), out, stacks)
        size = (out / rec["rrd"]).stat().st_size if rec.get("rrd") else 0
        res[m] = {
            "steps": rec["steps"],
            "steps_per_s": rec["steps_per_s"],
            "outcome": rec["metrics"]["outcome"],
            "latency_ms": rec["latency_ms"],
            "rrd_kb_per_step": size / 1024 / max(rec["steps"], 1),
        }
    print(json.dumps(res))


def table_wall(sets: list[str], workers: int, executor: str = "auto") -> float:
    """Wall time of `vilam-viz evaluate` on the small table in a fresh folder (a fresh command:
    process start, model loading and, for Ray, starting a local instance included)."""
    with tempfile.TemporaryDirectory(prefix="bench-eval-table-") as d:
        cmd = [
            sys.executable, "-m", "vilam_viz", "evaluate", "--scenarios", "2", "--trials", "2",
            "--methods", ",".join(METHODS), "--time-limit", "10", "--workers", str(workers),
            "--out", str(Path(d) / "run"),
        ]  # fmt: skip
        if executor != "auto":
            cmd += ["--executor", executor]
        for s in sets:
            cmd += ["--set", s]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"evaluate failed: {proc.stderr[-2000:]}")
        return wall


def cpu_line() -> str:
    """The CPU model, its vector extensions and the float32 matmul peak measured here."""
    model, flags = "unknown CPU", set()
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name") and model == "unknown CPU":
                model = line.split(":", 1)[1].strip()
            elif line.startswith("flags") and not flags:
                flags = set(line.split(":", 1)[1].split())
    except OSError:
        pass
    ext = [f for f in ("avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_bf16") if f in flags]
    import torch

    a, b = torch.rand(1024, 1024), torch.rand(1024, 1024)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(4):
            a @ b
        best = min(best, (time.perf_counter() - t0) / 4)
    gflops = 2 * 1024**3 / best / 1e9
    return (
        f"CPU: {model}; {', '.join(ext) or 'no AVX2'}; float32 matmul peak {gflops:.0f} GFLOP/s "
        f"({torch.get_num_threads()} threads, 1024x1024)"
    )


@dataclass(frozen=True)
class Arm:
    """One arm of the lockstep comparison: a loop (lockstep K, 0 = one at a time) of a checkout,
    with extra `--set` overrides and, for the floor arm, only some of the grid's methods."""

    label: str
    lockstep: int
    tree: Path = ROOT
    sets: tuple[str, ...] = ()
    methods: str | None = None  # None: the comparison's methods


def grid_run(out: Path, args: argparse.Namespace, sets: list[str], arm: Arm) -> tuple[float, float]:
    """Wall and CPU time (s) of one fresh `vilam-viz evaluate` of the comparison grid under
    `arm`, with the package of its tree (another checkout: its code, presets and sample models)."""
    cmd = [
        sys.executable, "-m", "vilam_viz", "evaluate", "--scenarios", args.scenarios,
        "--trials", str(args.trials), "--methods", arm.methods or args.methods, "--time-limit",
        str(args.time_limit), "--no-rrd", "--workers", "1",
        "--out", str(out), "--set", "figures.formats=[png]", "--set", "figures.all_trials=false",
    ]  # fmt: skip
    if arm.lockstep:  # (a checkout from before lockstep has no such option)
        cmd += ["--lockstep", str(arm.lockstep)]
    for s in [*sets, *arm.sets]:
        cmd += ["--set", s]
    t0 = time.perf_counter()
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    env = {**os.environ, "PYTHONPATH": str(arm.tree)}
    proc = subprocess.run(cmd, cwd=arm.tree, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"evaluate failed: {proc.stderr[-2000:]}")
    return wall, (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)


def modelless_methods(methods: str) -> str:
    """Those of `methods` (comma-separated) whose map comes from no model: the lidar-only DWA
    and the online VLM (the ground-truth oracle stand-in), in the preset's definitions."""
    sys.path.insert(0, str(ROOT))
    from vilam_viz.config import load_config
    from vilam_viz.core.config import VLM_MAP
    from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig

    specs = load_config(EvaluateConfig, None, [], preset=EVALUATE_PRESET).methods.specs
    keep = [m for m in methods.split(",") if specs[m].map in (None, VLM_MAP)]
    if not keep:
        raise SystemExit(f"--floor: every one of {methods} runs a model")
    return ",".join(keep)


def _episodes(out: Path) -> dict[str, dict]:
    """Every episode record of a run folder (with its driven path), by id."""
    recs = (json.loads(p.read_text(encoding="utf-8")) for p in (out / "episodes").glob("*.json"))
    return {r["id"]: r for r in recs}


def _arms(args: argparse.Namespace) -> list[Arm]:
    """Today's loop and the lockstep loop; then, as asked, today's loop under another runtime,
    the baseline checkout's loop and the floor (the methods that run no model, today's loop)."""
    lock_sets = ("render_model_size=true",) if args.render_model_size else ()
    arms = [Arm("today's loop", 0), Arm(f"lockstep {args.lockstep}", args.lockstep, sets=lock_sets)]
    if args.runtime:
        arms.append(
            Arm(f"today's loop, {args.runtime}", 0, sets=(f"models.runtime={args.runtime}",))
        )
    if args.baseline is not None:
        arms.append(Arm(f"baseline {args.baseline.name}", 0, args.baseline.resolve()))
    if args.floor:
        arms.append(Arm("floor (no model)", 0, methods=modelless_methods(args.methods)))
    return arms


def compare_lockstep(args: argparse.Namespace, sets: list[str]) -> None:
    """Today's loop against the lockstep loop (and, as asked, another runtime, another
    checkout's loop and the floor) on one grid, interleaved: ratios and agreement."""
    print(cpu_line())
    arms = _arms(args)
    print(
        f"\nlockstep comparison: scenarios {args.scenarios} × {args.trials} trials × "
        f"{args.methods}, {args.time_limit} s limit, no .rrd, 1 worker; "
        f"{', '.join(a.label for a in arms)}"
        f"{' (lockstep + render_model_size)' if args.render_model_size else ''}, "
        f"{args.rounds} round(s), order rotating"
    )
    walls: dict[str, list[float]] = {a.label: [] for a in arms}
    cpus: dict[str, list[float]] = {a.label: [] for a in arms}
    with tempfile.TemporaryDirectory(prefix="bench-lockstep-") as d:
        for r in range(args.rounds):
            for j in range(len(arms)):
                arm = arms[(j + r) % len(arms)]
                before = os.getloadavg()[0]
                wall, cpu = grid_run(Path(d) / f"a{arms.index(arm)}_r{r}", args, sets, arm)
                walls[arm.label].append(wall)
                cpus[arm.label].append(cpu)
                print(
                    f"  round {r + 1} {arm.label:24s} {wall:7.1f} s wall {cpu:7.1f} s CPU  (load "
                    f"average {before:.2f} before, {os.getloadavg()[0]:.2f} after)"
                )
        runs = [_episodes(Path(d) / f"a{i}_r0") for i in range(len(arms))]
    _report(args, arms, runs, walls, cpus)


def _report(
    args: argparse.Namespace,
    arms: list[Arm],
    runs: list[dict[str, dict]],
    walls: dict[str, list[float]],
    cpus: dict[str, list[float]],
) -> None:
    """Best-of-rounds ratios against today's loop, the agreement of each arm's episodes with
    its, the ratios against the baseline and how much of the 4× budget the floor takes."""
    today = arms[0].label
    base = runs[0]
    steps = sum(r["steps"] for r in base.values())
    b, bc = min(walls[today]), min(cpus[today])
    for arm, run in zip(arms[1:], runs[1:], strict=True):
        w, c = min(walls[arm.label]), min(cpus[arm.label])
        print(
            f"  best of {args.rounds}: today's loop {b:.1f} s ({steps / b:.1f} steps/s), "
            f"{arm.label} {w:.1f} s: {b / w:.2f}x today's loop in wall time, {bc / c:.2f}x in "
            "CPU time"
        )
        ids = sorted(set(base) & set(run))
        same_outcome = sum(base[i]["sim_outcome"] == run[i]["sim_outcome"] for i in ids)
        same_path = sum(base[i]["path"] == run[i]["path"] for i in ids)
        print(
            f"  outcome agreement with {arm.label}: {same_outcome}/{len(ids)} episodes end the "
            f"same (sim outcome), {same_path}/{len(ids)} drive the same path"
        )
        for i in ids:
            if base[i]["sim_outcome"] != run[i]["sim_outcome"]:
                print(f"    {i}: {base[i]['sim_outcome']} -> {run[i]['sim_outcome']}")
    if args.baseline is None:
        return
    bl = next(a.label for a in arms if a.tree != ROOT)
    wb, cb = min(walls[bl]), min(cpus[bl])
    for arm in arms:
        if arm.label == bl or arm.methods is not None:
            continue
        w, c = min(walls[arm.label]), min(cpus[arm.label])
        print(
            f"  {arm.label} against {bl}: {wb / w:.2f}x wall, {cb / c:.2f}x CPU "
            "(goal of issue 25: >= 4x)"
        )
    floor = next((a for a in arms if a.methods is not None), None)
    if floor is not None:
        w = min(walls[floor.label])
        print(
            f"  floor: the grid without its model methods ({floor.methods}; start-up, experts "
            f"and report included) takes {w:.1f} s of today's loop, {w / (wb / 4):.0%} of the "
            f"{wb / 4:.1f} s a 4x grid would take in all"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--episodes", type=Path, help="episodes.jsonl of a run: full-grid estimate")
    ap.add_argument("--no-table", action="store_true", help="steps/s only")
    ap.add_argument("--no-steps", action="store_true", help="the small table only")
    ap.add_argument(
        "--executors",
        default="local,processes,ray",
        help="small table with these, comma-separated: local (1 process), processes (2), ray (2)",
    )
    ap.add_argument("--lockstep", type=int, default=8, help="K of the lockstep comparison")
    ap.add_argument("--no-lockstep", action="store_true", help="skip the lockstep comparison")
    ap.add_argument("--only-lockstep", action="store_true", help="only the lockstep comparison")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of the lockstep comparison")
    ap.add_argument(
        "--baseline",
        type=Path,
        help="another checkout (e.g. of 8be69cb) whose loop joins the lockstep comparison",
    )
    ap.add_argument("--scenarios", default="1,2", help="scenarios of the lockstep comparison")
    ap.add_argument("--trials", type=int, default=2, help="trials of the lockstep comparison")
    ap.add_argument("--methods", default=",".join(METHODS), help="lockstep comparison methods")
    ap.add_argument("--time-limit", type=float, default=10.0, help="lockstep comparison limit")
    ap.add_argument(
        "--render-model-size",
        action="store_true",
        help="the lockstep arm also renders at the models' input size",
    )
    ap.add_argument(
        "--runtime",
        choices=("onnxruntime", "openvino", "torch_compile"),
        help="add an arm: today's loop with models.runtime=RUNTIME",
    )
    ap.add_argument(
        "--floor",
        action="store_true",
        help="add an arm: today's loop on the grid's methods that run no model (what is left "
        "of the wall time with the models' episodes free)",
    )
    args, rest = ap.parse_known_args()
    if args.child:
        child_steps(rest)
        return
    sets, notes = _sets()
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores, shared machine)")
    for n in notes:
        print(f"  NOTE: {n}")
    if args.only_lockstep:
        compare_lockstep(args, sets)
        return
    if not args.no_steps:
        _steps_table(sets, args.episodes)
    if args.no_table:
        return
    print(
        "\nsmall table: scenario 2 × 2 trials × 5 methods, 10 s limit (20 episodes), fresh folder"
    )
    runs = {"local": (1, "local"), "processes": (2, "processes"), "ray": (2, "ray")}
    first = None
    for name in [e.strip() for e in args.executors.split(",") if e.strip()]:
        if name not in runs:
            raise SystemExit(f"--executors: {name!r} is not one of {', '.join(runs)}")
        workers, executor = runs[name]
        before = os.getloadavg()[0]
        wall = table_wall(sets, workers, executor)
        first = first or wall
        label = f"{name} ({workers} {'worker' if workers == 1 else 'workers'})"
        print(
            f"  {label:22s} {wall:6.1f} s  {20 / wall:5.3f} episodes/s  vs first "
            f"{first / wall:4.2f}x  (load average {before:.2f} before, "
            f"{os.getloadavg()[0]:.2f} after)"
        )
    if not args.no_lockstep:
        compare_lockstep(args, sets)


def _steps_table(sets: list[str], episodes: Path | None) -> None:
    proc = subprocess.run(
        [sys.executable, __file__, "--child", *sets], capture_output=True, text=True, cwd=ROOT
    )
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-3000:])
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    base = res["dwa_lidar"]["steps_per_s"]
    print("\nclosed-loop steps/s (scenario 2, trial 0, 10 s limit; .rrd on; 1 process)")
    print(f"{'method':18s} {'steps':>5s} {'steps/s':>8s} {'vs dwa':>7s} {'models ms':>9s} "
          f"{'plan ms':>8s} {'rrd KB/step':>11s}  outcome")  # fmt: skip
    for m, r in res.items():
        lat = r["latency_ms"]
        print(
            f"{m:18s} {r['steps']:5d} {r['steps_per_s']:8.1f} {r['steps_per_s'] / base:6.2f}x "
            f"{lat.get('models', 0.0):9.1f} {lat.get('plan', 0.0):8.1f} "
            f"{r['rrd_kb_per_step']:11.1f}  {r['outcome']}"
        )
    if episodes is not None:
        from collections import defaultdict

        steps: dict[str, list[int]] = defaultdict(list)
        for line in episodes.read_text().splitlines():
            r = json.loads(line)
            if r.get("status") == "ok":
                steps[r["method"]].append(r["steps"])
        total = 0.0
        print(f"\nfull grid estimate from {episodes} (mean steps per episode × 40 episodes)")
        for m in METHODS:
            if steps.get(m):
                mean = sum(steps[m]) / len(steps[m])
                t = 40 * mean / res[m]["steps_per_s"]
                total += t
                print(f"  {m:18s} mean {mean:6.1f} steps -> {t / 60:5.1f} min in 1 process")
        print(f"  total {total / 60:.1f} min in 1 process (CPU-bound: ≈ half with 2 free cores)")


if __name__ == "__main__":
    main()
