"""How many trials per cell the paired comparison needs: the power of the exact McNemar test by
seeded simulation and by exact enumeration, beside Connor's (1987) normal approximation."""

# The design is the table's: n trial seeds per scenario, every method run on each, ViLAM against a
# baseline tested with the exact McNemar test on the discordant pairs (`metrics.stats`), two-sided,
# alone (alpha) or within the Holm family of 4 scenarios × 2 baselines. One trial's two outcomes
# are a 2 × 2 draw: p10 = P(only ViLAM succeeds), p01 = P(only the baseline does), set by the two
# success rates and the correlation phi of the two outcomes on one trial (the same seed gives both
# methods the same world, so positive phi is expected; phi = 0 is independence, the most
# discordance and so the most trials). With p_v, p_b the rates, q = 1 - p and
# s = sqrt(p_b q_b p_v q_v): p10 = p_v q_b - phi s, p01 = p_b q_v - phi s (SAS PROC POWER's
# conversion; e.g. p_v = 1 leaves p01 = 0 and p10 = p_v - p_b whatever phi is).
#
# Holm's power for one comparison depends on the other seven: it lies between Bonferroni's (each
# p against alpha/8: Holm rejects at least what that rejects; the case where the other seven are
# true nulls and stay unrejected), computed exactly, and the case where all eight carry the same
# effect, independently, simulated (`simulated_power(comparisons=8)`).
#
# Speed: the simulation draws each replicate's trials once, in order, and reads the counts after
# n = 1, 2, ... trials from their running sums (common random numbers, so the power curve over n is
# one smooth draw rather than a new noise per n), and looks p-values up in a table of every
# (discordant pairs, ViLAM's wins): 2 · binom.cdf(min(b, d - b); d, 1/2) capped at 1, which is
# what scipy's `binomtest` returns at 1/2 (the null is symmetric), computed at once instead of
# calling `binomtest` (3 ms a call here) 80,000 times; the tests check the table equals
# `metrics.stats.mcnemar_exact` cell by cell.

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from vilam_viz.metrics.stats import ALPHA

__all__ = [
    "DOC_DESIGNS",
    "POWER_SEED",
    "PairedDesign",
    "PowerRow",
    "connor_trials",
    "exact_power",
    "first_reaching",
    "holm_reject",
    "mcnemar_p_table",
    "power_table",
    "simulated_power",
]

POWER_SEED = 24  # the simulation's seed (issue 24), so the docs' table reproduces


@dataclass(frozen=True)
class PairedDesign:
    """Two methods' success rates on one scenario and the correlation of their outcomes on one
    trial seed; `p10`/`p01` are the discordant cells (only ViLAM / only the baseline)."""

    p_baseline: float
    p_vilam: float
    phi: float = 0.0

    def _spread(self) -> float:
        pb, pv = self.p_baseline, self.p_vilam
        return math.sqrt(pb * (1 - pb) * pv * (1 - pv))

    @property
    def p10(self) -> float:
        """P(ViLAM succeeds and the baseline fails) on one trial."""
        return self.p_vilam * (1 - self.p_baseline) - self.phi * self._spread()

    @property
    def p01(self) -> float:
        """P(the baseline succeeds and ViLAM fails) on one trial."""
        return self.p_baseline * (1 - self.p_vilam) - self.phi * self._spread()

    @property
    def discordant(self) -> float:
        """The share of discordant trials, p10 + p01."""
        return self.p10 + self.p01

    def check(self) -> PairedDesign:
        """Itself, or ValueError where phi makes a cell of the 2 × 2 table negative."""
        p11 = self.p_baseline - self.p01
        p00 = 1 - self.p_vilam - self.p01
        if min(self.p10, self.p01, p11, p00) < -1e-12:
            raise ValueError(
                f"phi={self.phi} is impossible with success rates {self.p_baseline} and "
                f"{self.p_vilam} (a cell of the 2 x 2 table would be negative)"
            )
        return self


def connor_trials(p10: float, p01: float, alpha: float = ALPHA, power: float = 0.8) -> int:
    """Connor's (1987) normal approximation of the pairs a two-sided McNemar test needs:
    n = (z_(1-alpha/2) sqrt(psi) + z_power sqrt(psi - delta^2))^2 / delta^2, psi = p10 + p01,
    delta = p10 - p01, rounded up."""
    psi, delta = p10 + p01, p10 - p01
    if delta == 0:
        raise ValueError("no difference to detect (p10 == p01)")
    za, zb = stats.norm.ppf(1 - alpha / 2), stats.norm.ppf(power)
    return math.ceil((za * math.sqrt(psi) + zb * math.sqrt(psi - delta**2)) ** 2 / delta**2)


def mcnemar_p_table(n_max: int) -> np.ndarray:
    """(n_max + 1, n_max + 1): [d, b] the two-sided exact McNemar p-value of b wins of d discordant
    pairs (NaN for b > d; 1 for d = 0); see the module comment for why a table."""
    d = np.arange(n_max + 1)[:, None]
    b = np.arange(n_max + 1)[None, :]
    with np.errstate(invalid="ignore"):
        p = np.minimum(1.0, 2.0 * stats.binom.cdf(np.minimum(b, d - b), d, 0.5))
    p = np.where(b <= d, p, np.nan)
    p[0, 0] = 1.0
    p.setflags(write=False)
    return p


def exact_power(
    n: int, p10: float, p01: float, alpha: float = ALPHA, table: np.ndarray | None = None
) -> float:
    """The exact power of the two-sided exact McNemar test at level `alpha` with `n` pairs:
    the sum over every (discordant d, ViLAM's wins b) of its probability where p < alpha.
    `table`: a `mcnemar_p_table` of at least `n` (the caller's, reused over many n)."""
    psi = p10 + p01
    if psi <= 0:
        return 0.0
    if table is None or len(table) <= n:
        table = mcnemar_p_table(n)
    d = np.arange(n + 1)
    p_d = stats.binom.pmf(d, n, psi)  # (n+1,)
    b = np.arange(n + 1)
    p_b = stats.binom.pmf(b[None, :], d[:, None], p10 / psi)  # (n+1, n+1), 0 where b > d
    reject = np.nan_to_num(table[: n + 1, : n + 1], nan=1.0) < alpha
    return float(np.sum(p_d[:, None] * p_b * reject))


def holm_reject(p: np.ndarray, alpha: float) -> np.ndarray:
    """Holm's step-down over axis 1 of `p` (..., m, ...): which are rejected at `alpha`
    (vectorised `metrics.stats.holm`; the tests check they agree)."""
    m = p.shape[1]
    order = np.argsort(p, axis=1, kind="stable")
    ranked = np.take_along_axis(p, order, axis=1)
    factor = (m - np.arange(m)).reshape((1, m) + (1,) * (p.ndim - 2))
    adjusted_sorted = np.maximum.accumulate(np.minimum(1.0, factor * ranked), axis=1)
    adjusted = np.empty_like(p)
    np.put_along_axis(adjusted, order, adjusted_sorted, axis=1)
    return adjusted < alpha


def simulated_power(
    n_max: int,
    p10: float,
    p01: float,
    alpha: float = ALPHA,
    *,
    comparisons: int = 1,
    replicates: int = 20_000,
    seed: int = POWER_SEED,
    chunk: int = 1_000,
) -> np.ndarray:
    """(n_max,) the simulated power with n = 1 ... n_max pairs: the share of rejections of one
    comparison, Holm-adjusted over `comparisons` independent comparisons that all carry the same
    (p10, p01) (1: the test alone). Seeded: the same arguments give the same curve."""
    if replicates % chunk:
        raise ValueError(f"replicates ({replicates}) must be a multiple of chunk ({chunk})")
    table = mcnemar_p_table(n_max)
    rng = np.random.default_rng(seed)
    rejected = np.zeros(n_max)
    for _ in range(replicates // chunk):
        u = rng.random((chunk, comparisons, n_max))
        wins = np.cumsum(u < p10, axis=2, dtype=np.int32)  # ViLAM only, after 1..n_max trials
        losses = np.cumsum((u >= p10) & (u < p10 + p01), axis=2, dtype=np.int32)
        p = table[wins + losses, wins]  # (chunk, comparisons, n_max)
        reject = holm_reject(p, alpha) if comparisons > 1 else p < alpha
        rejected += reject.sum(axis=(0, 1))
    return rejected / (replicates * comparisons)


def first_reaching(power: np.ndarray, target: float = 0.8) -> int | None:
    """The smallest n (power[n - 1]) whose power reaches `target`; None if none does."""
    hit = np.flatnonzero(np.asarray(power) >= target)
    return int(hit[0]) + 1 if len(hit) else None


@dataclass(frozen=True)
class PowerRow:
    """Trials per cell for one design: Connor's approximation, the exact enumeration (first n
    reaching the power, and the n from which it stays there up to `n_max`) and the simulation,
    alone at alpha, with Bonferroni's alpha/m, and with Holm over m all carrying the effect."""

    design: PairedDesign
    connor: int
    exact: int | None
    exact_stays: int | None
    simulated: int | None
    connor_bonferroni: int
    exact_bonferroni: int | None
    simulated_holm: int | None


def power_table(
    designs: list[PairedDesign],
    *,
    alpha: float = ALPHA,
    power: float = 0.8,
    comparisons: int = 8,
    n_max: int = 300,
    replicates: int = 20_000,
    seed: int = POWER_SEED,
) -> list[PowerRow]:
    """A `PowerRow` per design (the docs' "How many trials" table comes from this)."""
    rows = []
    table = mcnemar_p_table(n_max)  # every n of every design reads its corner
    for d in designs:
        d.check()
        curve = np.array([exact_power(n, d.p10, d.p01, alpha, table) for n in range(1, n_max + 1)])
        bonf = np.array(
            [exact_power(n, d.p10, d.p01, alpha / comparisons, table) for n in range(1, n_max + 1)]
        )
        below = np.flatnonzero(curve < power)
        stays = int(below[-1]) + 2 if len(below) else 1
        sim = simulated_power(n_max, d.p10, d.p01, alpha, replicates=replicates, seed=seed)
        holm_curve = simulated_power(
            n_max,
            d.p10,
            d.p01,
            alpha,
            comparisons=comparisons,
            replicates=replicates // 4,
            seed=seed,
            chunk=250,
        )
        rows.append(
            PowerRow(
                design=d,
                connor=connor_trials(d.p10, d.p01, alpha, power),
                exact=first_reaching(curve, power),
                exact_stays=stays if stays <= n_max else None,
                simulated=first_reaching(sim, power),
                connor_bonferroni=connor_trials(d.p10, d.p01, alpha / comparisons, power),
                exact_bonferroni=first_reaching(bonf, power),
                simulated_holm=first_reaching(holm_curve, power),
            )
        )
    return rows


def _markdown(rows: list[PowerRow]) -> str:
    head = (
        "| p baseline | p ViLAM | φ | p10 | p01 | discordant | Connor | exact (stays) | simulated "
        "| Connor α/8 | exact α/8 | simulated Holm, 8 |"
    )
    lines = [head, "|" + "---:|" * 12]
    for r in rows:
        d = r.design
        phi = "any" if d.p_vilam in (0.0, 1.0) or d.p_baseline in (0.0, 1.0) else f"{d.phi:.1f}"
        lines.append(
            f"| {d.p_baseline:.1f} | {d.p_vilam:.1f} | {phi} | {d.p10:.3f} | {d.p01:.3f} "
            f"| {d.discordant:.3f} | {r.connor} | {r.exact} ({r.exact_stays}) | {r.simulated} "
            f"| {r.connor_bonferroni} | {r.exact_bonferroni} | {r.simulated_holm} |"
        )
    return "\n".join(lines) + "\n"


# The docs' designs: baseline 0.3 / 0.5 / 0.8 with ViLAM 20 points above, outcomes independent
# (phi 0) or positively correlated (0.3, 0.5); at ViLAM = 1 phi cannot matter.
DOC_DESIGNS = [
    PairedDesign(0.3, 0.5, 0.0),
    PairedDesign(0.3, 0.5, 0.3),
    PairedDesign(0.3, 0.5, 0.5),
    PairedDesign(0.5, 0.7, 0.0),
    PairedDesign(0.5, 0.7, 0.3),
    PairedDesign(0.5, 0.7, 0.5),
    PairedDesign(0.8, 1.0, 0.0),
]

if __name__ == "__main__":  # python -m vilam_viz.evaluate.power: the docs' table
    print(_markdown(power_table(DOC_DESIGNS)), end="")
