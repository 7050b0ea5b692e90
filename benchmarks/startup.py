"""Start-up benchmark: a worker's ViLAM stack ready, and a one-frame replay of the sample, each in
a fresh process, wall and CPU time, against another checkout's tree run interleaved.

    .venv/bin/python benchmarks/startup.py                       # this tree only
    .venv/bin/python benchmarks/startup.py --baseline /tmp/base  # and a checkout of 8be69cb

Stack ready: a fresh interpreter imports the evaluation, loads its preset and builds
`MethodStacks().get(cfg, "vilam")` (the sample teacher and student, the planner), as a pool worker
does before its first episode; it also says whether peft or transformers were imported. One-frame
replay: `vilam-viz replay recordings/sample/scenario2_seed0.bag --max-frames 1` with the `.rrd`
(the command's wall time, Python start to exit). And a pool worker of this tree's evaluation:
forked by the forkserver that preloads the evaluation's modules, timed from `submit` to its stack
ready, in the command's first pool ("cold": the server starts and imports first) and in a later one
("warm"). Goals (issue 25): stack ≤ 2 s, replay ≤ 3.5 s; each line says which figure is a fresh
interpreter and which a forkserver worker.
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

# A pool worker of `vilam-viz evaluate` on this tree: forked by the forkserver that preloaded the
# evaluation's modules (`executors.worker_context`), timed from `submit` to its stack built. "cold":
# the command's first pool (the server starts and imports first); "warm": a later pool of the same
# command (a worker rebuilt after one died), forked from the running server.
_FORKED = """
import json, os, resource, sys, time
from concurrent.futures import ProcessPoolExecutor
from vilam_viz.evaluate.schedule import MODEL_PRELOAD, WORKER_PRELOAD
from vilam_viz.executors import worker_context

def ready(parent):
    from vilam_viz.config import load_config
    from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
    from vilam_viz.evaluate.episode import MethodStacks
    cfg = load_config(EvaluateConfig, None, [], preset=EVALUATE_PRESET)
    MethodStacks().get(cfg, "vilam")
    ru = resource.getrusage(resource.RUSAGE_SELF)
    stat = open(f"/proc/{os.getppid()}/stat").read().rsplit(")", 1)[1].split()
    server = (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")
    return time.monotonic(), ru.ru_utime + ru.ru_stime, os.getppid() != parent, server

if __name__ == "__main__":
    ctx = worker_context(WORKER_PRELOAD + MODEL_PRELOAD)  # what a run with model methods preloads
    out = {}
    for name in ("cold", "warm"):
        with ProcessPoolExecutor(1, mp_context=ctx) as pool:
            t0 = time.monotonic()
            t1, cpu, forked, server = pool.submit(ready, os.getpid()).result()
        out[name] = {"wall_s": t1 - t0, "worker_cpu_s": cpu, "server_cpu_s": server,
                     "forked": forked}
    print(json.dumps(out))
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
                if "def worker_context" in (tree / "vilam_viz" / "executors.py").read_text():
                    load = os.getloadavg()[0]
                    script = Path(d) / "forked_worker.py"
                    script.write_text(_FORKED, encoding="utf-8")
                    _, _, out = _run(tree, [str(script)])
                    forked = json.loads(out.strip().splitlines()[-1])
                    for phase, f in forked.items():
                        key = (name, f"forkserver worker ({phase})")
                        best[key] = min(best.get(key, 1e9), f["wall_s"])
                        print(
                            f"  round {r + 1} {name:10s} forkserver worker ({phase}): submit to "
                            f"stack ready {f['wall_s']:5.2f} s wall, the worker's CPU "
                            f"{f['worker_cpu_s']:5.2f} s, the server's so far "
                            f"{f['server_cpu_s']:5.2f} s (forked: {'yes' if f['forked'] else 'no'}; "
                            f"load {load:.2f})"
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
    goals = {
        "stack": ("stack ready, a fresh interpreter", 2.0),
        "forkserver worker (cold)": ("stack ready, a pool's first forkserver worker", 2.0),
        "forkserver worker (warm)": ("stack ready, a worker forked from a running server", 2.0),
        "replay": ("one-frame replay, a fresh interpreter", 3.5),
    }
    for what, (label, goal) in goals.items():
        got = {n: best[(n, what)] for n in trees if (n, what) in best}
        if not got:
            continue
        line = ", ".join(f"{n} {v:.2f} s" for n, v in got.items())
        verdict = "met" if got.get("this tree", 1e9) <= goal else "NOT met"
        print(f"best {label}: {line} (goal <= {goal} s wall: {verdict})")


if __name__ == "__main__":
    main()
