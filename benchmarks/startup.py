"""Start-up benchmark: a worker's ViLAM stack ready, and a one-frame replay of the sample, each in
a fresh process, wall and CPU time, against another checkout's tree run interleaved.

    .venv/bin/python benchmarks/startup.py                       # this tree only
    .venv/bin/python benchmarks/startup.py --baseline /tmp/base  # and a checkout of 8be69cb

Stack ready: a fresh interpreter imports the evaluation, loads its preset and builds
`MethodStacks().get(cfg, "vilam")` (the sample teacher and student, the planner), as a pool worker
does before its first episode; it also says whether peft or transformers were imported. One-frame
replay: `vilam-viz replay recordings/sample/scenario2_seed0.bag --max-frames 1` with the `.rrd`
(the command's wall time, Python start to exit). Goals (issue 25): stack ≤ 2 s, replay ≤ 3.5 s.
The machine may be shared: the CPU model and the load average are printed with each run.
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

ROOT = Path(__file__).resolve().parent.parent

_STACK = """
import json, sys, time
t0 = time.perf_counter()
from vilam_viz.config import load_config
from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
try:
    from vilam_viz.evaluate.episode import MethodStacks
    stack_of = MethodStacks().get
except ImportError:  # a baseline before the worker-owned stacks (8be69cb)
    from vilam_viz.evaluate.episode import method_stack as stack_of
cfg = load_config(EvaluateConfig, None, [], preset=EVALUATE_PRESET)
stack_of(cfg, "vilam")
print(json.dumps({"in_process_s": time.perf_counter() - t0,
                  "peft": "peft" in sys.modules, "transformers": "transformers" in sys.modules}))
"""


def _run(tree: Path, args: list[str]) -> tuple[float, float, str]:
    """(wall s, CPU s of the child, its stdout) of `python ARGS` with `tree` first on the path."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(args[:3])} failed:\n{proc.stderr[-2000:]}")
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    return wall, cpu, proc.stdout


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, help="another checkout to run interleaved")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    trees = {"this tree": ROOT}
    if args.baseline is not None:
        trees = {"baseline": args.baseline.resolve(), **trees}
    print(f"CPU: {_cpu_model()} ({os.cpu_count()} CPUs); load average {os.getloadavg()[0]:.2f}")
    best: dict[tuple[str, str], float] = {}
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as d:
        for r in range(args.rounds):
            for name, tree in trees.items():
                load = os.getloadavg()[0]
                wall, cpu, out = _run(tree, ["-c", _STACK])
                info = json.loads(out.strip().splitlines()[-1])
                best[(name, "stack")] = min(best.get((name, "stack"), 1e9), wall)
                print(
                    f"  round {r + 1} {name:10s} stack ready {wall:5.2f} s wall {cpu:5.2f} s CPU "
                    f"(peft {'yes' if info['peft'] else 'no'}, transformers "
                    f"{'yes' if info['transformers'] else 'no'}; load {load:.2f})"
                )
                load = os.getloadavg()[0]
                replay = [
                    "-m", "vilam_viz", "replay", "recordings/sample/scenario2_seed0.bag",
                    "--max-frames", "1", "--out", str(Path(d) / f"{name}{r}"),
                ]  # fmt: skip
                wall, cpu, _ = _run(tree, replay)
                best[(name, "replay")] = min(best.get((name, "replay"), 1e9), wall)
                print(
                    f"  round {r + 1} {name:10s} one-frame replay {wall:5.2f} s wall {cpu:5.2f} s "
                    f"CPU (load {load:.2f})"
                )
    for what, goal in (("stack", 2.0), ("replay", 3.5)):
        line = ", ".join(f"{n} {best[(n, what)]:.2f} s" for n in trees)
        print(f"best {what}: {line} (goal <= {goal} s)")


if __name__ == "__main__":
    main()
