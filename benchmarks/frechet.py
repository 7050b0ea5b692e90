"""Discrete Fréchet distance: `vilam_viz.metrics.discrete_frechet` (anti-diagonal numpy) against
the baseline `similaritymeasures.frechet_dist` (pure-Python O(n·m) loop), same random walks.

Prints both timings, the speed-up and the largest difference of the two results.

    .venv/bin/python benchmarks/frechet.py [--sizes 100,1000,2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import similaritymeasures

from vilam_viz.metrics import discrete_frechet, discrete_frechet_batch


def best_of(fn, repeat: int) -> tuple[float, float]:
    times, value = [], 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return min(times), value


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100,1000,2000")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(
        f"{'points':>7s} {'similaritymeasures s':>21s} {'vilam_viz s':>12s} {'speed-up':>9s} {'|diff|':>9s}"
    )
    for n in (int(s) for s in args.sizes.split(",")):
        p = np.cumsum(rng.normal(size=(n, 2)), axis=0)
        q = np.cumsum(rng.normal(size=(n, 2)), axis=0)
        t_ref, ref = best_of(
            lambda p=p, q=q: similaritymeasures.frechet_dist(p, q), 1 if n >= 1000 else 3
        )
        t_new, new = best_of(lambda p=p, q=q: discrete_frechet(p, q), 5)
        print(f"{n:7d} {t_ref:21.4f} {t_new:12.5f} {t_ref / t_new:8.0f}x {abs(ref - new):9.1e}")
    # the replay's case: every candidate rollout of one plan (231 x 30) against the human's path
    cands = np.cumsum(rng.normal(size=(231, 30, 2)), axis=1)
    human = np.cumsum(rng.normal(size=(30, 2)), axis=0)
    t_loop, _ = best_of(lambda: [similaritymeasures.frechet_dist(c, human) for c in cands], 1)
    t_batch, _ = best_of(lambda: discrete_frechet_batch(cands, human), 5)
    print(
        f"231 candidates x 30 points vs human: similaritymeasures {t_loop * 1e3:.1f} ms, "
        f"batch {t_batch * 1e3:.2f} ms, {t_loop / t_batch:.0f}x"
    )
    print("timings on a shared 2-core machine: other processes' load affects them")


if __name__ == "__main__":
    main()
