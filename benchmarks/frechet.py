"""Discrete Fréchet distance: `vilam_viz.metrics.discrete_frechet` (anti-diagonal numpy) against
the baseline `similaritymeasures.frechet_dist` (pure-Python O(n·m) loop), same random walks.

Timing is interleaved: each round runs the baseline once and ours `--inner` times right after it,
so both see the same machine load; the ratio is the median over rounds of baseline / our median.
Wall-clock and CPU-time (process_time) ratios are both printed, with the load average, the goal
(issue 15: >= 100x at 1,000 and 2,000 points, judged on CPU time) and whether the values are bit-identical.

    .venv/bin/python benchmarks/frechet.py [--sizes 100,1000,2000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import numpy as np
import similaritymeasures

from vilam_viz.metrics import discrete_frechet, discrete_frechet_batch

GOAL = 100.0
GOAL_SIZES = (1000, 2000)


def timed(fn: Callable[[], object]) -> tuple[float, float, object]:
    """(wall s, CPU s, value) of one call."""
    w0, c0 = time.perf_counter(), time.process_time()
    value = fn()
    return time.perf_counter() - w0, time.process_time() - c0, value


def interleaved(
    ref: Callable[[], object], new: Callable[[], object], rounds: int, inner: int
) -> dict[str, float | bool]:
    """Baseline once, ours `inner` times, `rounds` times; medians of the per-round ratios."""
    wall_ratios, cpu_ratios, ref_walls, new_walls = [], [], [], []
    identical = True
    for _ in range(rounds):
        rw, rc, rv = timed(ref)
        runs = [timed(new) for _ in range(inner)]
        nw = statistics.median(r[0] for r in runs)
        nc = statistics.median(r[1] for r in runs)
        identical = identical and all(np.array_equal(r[2], rv) for r in runs)
        wall_ratios.append(rw / nw)
        cpu_ratios.append(rc / max(nc, 1e-9))
        ref_walls.append(rw)
        new_walls.append(nw)
    return {
        "ref_s": statistics.median(ref_walls),
        "new_s": statistics.median(new_walls),
        "wall_x": statistics.median(wall_ratios),
        "cpu_x": statistics.median(cpu_ratios),
        "identical": identical,
    }


def load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,1000,2000")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds per size")
    ap.add_argument("--inner", type=int, default=5, help="our runs per round")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"start: {load()}")
    print(
        f"{'points':>7s} {'similaritymeasures s':>21s} {'vilam_viz s':>12s} "
        f"{'wall x':>8s} {'CPU x':>8s} {'identical':>9s}  goal"
    )
    met = []
    for n in (int(s) for s in args.sizes.split(",")):
        p = np.cumsum(rng.normal(size=(n, 2)), axis=0)
        q = np.cumsum(rng.normal(size=(n, 2)), axis=0)
        r = interleaved(
            lambda p=p, q=q: similaritymeasures.frechet_dist(p, q),
            lambda p=p, q=q: discrete_frechet(p, q),
            args.rounds,
            args.inner,
        )
        goal = ""
        if n in GOAL_SIZES:
            # judged on CPU time: a seconds-long baseline call is preempted more than ours on
            # a loaded machine, which inflates the wall ratio
            ok = r["cpu_x"] >= GOAL and bool(r["identical"])
            met.append(ok)
            goal = f">= {GOAL:.0f}x CPU: {'met' if ok else 'NOT met'}"
        print(
            f"{n:7d} {r['ref_s']:21.4f} {r['new_s']:12.5f} {r['wall_x']:7.0f}x "
            f"{r['cpu_x']:7.0f}x {'yes' if r['identical'] else 'NO':>9s}  {goal}"
        )
    # the replay's case: every candidate rollout of one plan (231 x 30) against the human's path
    cands = np.cumsum(rng.normal(size=(231, 30, 2)), axis=1)
    human = np.cumsum(rng.normal(size=(30, 2)), axis=0)
    r = interleaved(
        lambda: np.array([similaritymeasures.frechet_dist(c, human) for c in cands]),
        lambda: discrete_frechet_batch(cands, human),
        args.rounds,
        args.inner,
    )
    print(
        f"231 candidates x 30 points vs human: similaritymeasures {r['ref_s'] * 1e3:.1f} ms, "
        f"batch {r['new_s'] * 1e3:.2f} ms, {r['wall_x']:.0f}x wall, {r['cpu_x']:.0f}x CPU, "
        f"identical {'yes' if r['identical'] else 'NO'}"
    )
    print(f"end: {load()} (2-core machine shared with other work: wall figures include its load)")
    if met:
        print(
            f"goal (>= {GOAL:.0f}x CPU time at {', '.join(map(str, GOAL_SIZES))} points, "
            "bit-identical): "
            f"{'met' if all(met) else 'NOT met'}"
        )


if __name__ == "__main__":
    main()
