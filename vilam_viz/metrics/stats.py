"""How sure a table is: Wilson intervals of success rates, seeded bootstrap intervals of means, the
exact McNemar test of two methods paired by trial seed, and Holm's step-down correction."""

# Every interval and test is scipy.stats' own (`binomtest(...).proportion_ci(method="wilson")`,
# `bootstrap`, `binomtest` on the discordant pairs); only Holm's step-down is written here, because
# scipy has none (`false_discovery_control` is Benjamini-Hochberg/Yekutieli, a different error rate)
# and statsmodels, which has it, is not a dependency for six lines.
#
# Reproducibility: a bootstrap interval is a function of the values alone. The values are sorted
# before resampling (the mean does not depend on their order, the resampled indices do) and every
# call starts a fresh generator from `BOOTSTRAP_SEED`, so the same episodes give the same interval
# in any order, in any cell, run after run, byte for byte.

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, TypeVar

import numpy as np
from scipy import stats

__all__ = [
    "ALPHA",
    "BOOTSTRAP_RESAMPLES",
    "BOOTSTRAP_SEED",
    "CONFIDENCE",
    "Comparison",
    "Interval",
    "PairedCounts",
    "bootstrap_mean_interval",
    "compare_to_reference",
    "holm",
    "mcnemar_exact",
    "pair_outcomes",
    "wilson_interval",
]

CONFIDENCE = 0.95  # every interval in the tables
ALPHA = 0.05  # the significance level the tables mark
BOOTSTRAP_SEED = 24  # fixed (issue 24) so that a table reproduces; see the module comment
BOOTSTRAP_RESAMPLES = 9999  # scipy's default

K = TypeVar("K", bound=Hashable)  # a trial's key: its seed, or (scenario, seed)


@dataclass(frozen=True)
class Interval:
    """A two-sided confidence interval [low, high]."""

    low: float
    high: float


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> Interval | None:
    """The Wilson score interval of a proportion `successes`/`n` (scipy's `binomtest(...)
    .proportion_ci(method="wilson")`), as fractions; None without a trial."""
    if n <= 0:
        return None
    if not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, {n}]; got {successes}")
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(
        confidence_level=confidence, method="wilson"
    )
    return Interval(float(ci.low), float(ci.high))


def bootstrap_mean_interval(
    values: Sequence[float],
    *,
    confidence: float = CONFIDENCE,
    seed: int = BOOTSTRAP_SEED,
    n_resamples: int = BOOTSTRAP_RESAMPLES,
) -> Interval | None:
    """A bootstrap interval of the mean of `values` (scipy's `bootstrap`, BCa, seeded).

    None with fewer than two values (one value says nothing of the spread); [v, v] when every value
    is v (every resample has that mean; scipy's BCa would divide by zero there). Where BCa is
    undefined on a small sample (its jackknife acceleration degenerates, scipy returns NaN), the
    percentile interval of the same resamples is returned instead. Order-free: see the module
    comment.
    """
    x = np.sort(np.asarray([float(v) for v in values], dtype=np.float64))
    if not np.all(np.isfinite(x)):
        raise ValueError(f"bootstrap_mean_interval needs finite values; got {x.tolist()}")
    if len(x) < 2:
        return None
    if x[0] == x[-1]:
        return Interval(float(x[0]), float(x[0]))
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # scipy's DegenerateDataWarning; NaN is checked below
            res = stats.bootstrap(
                (x,),
                np.mean,
                n_resamples=n_resamples,
                confidence_level=confidence,
                method=method,
                rng=np.random.default_rng(seed),
            )
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if math.isfinite(low) and math.isfinite(high):
            return Interval(low, high)
    return None  # pragma: no cover - the percentile interval of finite data is finite


@dataclass(frozen=True)
class PairedCounts:
    """Two methods' successes on the trials both finished, paired by trial seed: both succeeded,
    only `a`, only `b`, neither; `unpaired` trials finished by one method only are left out."""

    both: int
    only_a: int
    only_b: int
    neither: int
    unpaired: int = 0

    @property
    def n_pairs(self) -> int:
        """How many trials were paired."""
        return self.both + self.only_a + self.only_b + self.neither

    @property
    def p_value(self) -> float:
        """The exact McNemar test of the pairs (`mcnemar_exact` of the discordant counts)."""
        return mcnemar_exact(self.only_a, self.only_b)

    def to_dict(self) -> dict[str, Any]:
        """The counts by name, with `n_pairs` and `p_value`."""
        return {**asdict(self), "n_pairs": self.n_pairs, "p_value": self.p_value}


def pair_outcomes(a: Mapping[K, bool], b: Mapping[K, bool]) -> PairedCounts:
    """Pair two methods' outcomes by key (the trial seed, or (scenario, seed)), never by position:
    each mapping holds one outcome per trial, and a trial only one method finished is unpaired."""
    shared = set(a) & set(b)
    both = sum(1 for k in shared if a[k] and b[k])
    only_a = sum(1 for k in shared if a[k] and not b[k])
    only_b = sum(1 for k in shared if b[k] and not a[k])
    return PairedCounts(
        both=both,
        only_a=only_a,
        only_b=only_b,
        neither=len(shared) - both - only_a - only_b,
        unpaired=len(set(a) ^ set(b)),
    )


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value: the binomial test of `only_a` successes in the
    `only_a + only_b` discordant pairs at 1/2 (scipy's `binomtest`); 1.0 without a discordant pair
    (nothing tells the methods apart)."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"discordant counts must be >= 0; got {only_a}, {only_b}")
    n = int(only_a) + int(only_b)
    if n == 0:
        return 1.0
    return float(stats.binomtest(int(only_a), n, 0.5, alternative="two-sided").pvalue)


def holm(p_values: Sequence[float | None]) -> list[float | None]:
    """Holm's (1979) step-down adjusted p-values, in the input's order; None stays None and does
    not count as a hypothesis.

    With the m p-values sorted, p_(1) <= ... <= p_(m), the adjusted value of the i-th is
    max over j <= i of min(1, (m - j + 1) p_(j)); rejecting where it is below alpha controls the
    family-wise error rate at alpha. Written here because scipy has no Holm (see the module
    comment).
    """
    idx = [i for i, p in enumerate(p_values) if p is not None]
    if not idx:
        return [None] * len(p_values)
    p = np.asarray([float(p_values[i]) for i in idx])  # type: ignore[arg-type]
    if np.any(~np.isfinite(p)) or np.any((p < 0) | (p > 1)):
        raise ValueError(f"p-values must lie in [0, 1]; got {p.tolist()}")
    order = np.argsort(p, kind="stable")
    m = len(p)
    stepped = np.minimum(1.0, (m - np.arange(m)) * p[order])
    adjusted = np.empty(m)
    adjusted[order] = np.maximum.accumulate(stepped)
    out: list[float | None] = [None] * len(p_values)
    for i, v in zip(idx, adjusted, strict=True):
        out[i] = float(v)
    return out


@dataclass(frozen=True)
class Comparison:
    """The reference method against one other in one group (a scenario), paired by trial seed:
    `counts.only_a` are the reference's wins, `counts.only_b` the other's; `p_holm` is the p-value
    Holm-adjusted within the comparison's `family`."""

    group: str
    method: str
    reference: str
    family: str
    counts: PairedCounts
    p_holm: float | None
    alpha: float = ALPHA

    @property
    def significant(self) -> bool:
        """Whether the Holm-adjusted p-value is below `alpha`."""
        return self.p_holm is not None and self.p_holm < self.alpha

    @property
    def winner(self) -> str | None:
        """The method with more wins among the discordant pairs, where `significant`."""
        if not self.significant:
            return None
        return self.reference if self.counts.only_a > self.counts.only_b else self.method

    def to_dict(self) -> dict[str, Any]:
        """A flat record (summary.json, comparisons.csv)."""
        return {
            "group": self.group,
            "method": self.method,
            "reference": self.reference,
            "family": self.family,
            **self.counts.to_dict(),
            "p_holm": self.p_holm,
            "significant": self.significant,
            "winner": self.winner,
        }


def compare_to_reference(
    outcomes: Mapping[str, Mapping[str, Mapping[K, bool]]],
    reference: str,
    family_of: Callable[[str], str],
    *,
    alpha: float = ALPHA,
) -> list[Comparison]:
    """The reference against every other method of every group, paired by trial (`outcomes`:
    group -> method -> trial key (the seed) -> success), the exact McNemar p-values Holm-adjusted
    over all (group, method) of one family (`family_of(method)`). Groups without the reference
    or without a pair give no comparison; the order is the input's."""
    found: list[tuple[str, str, str, PairedCounts]] = []
    for group, methods in outcomes.items():
        if reference not in methods:
            continue
        for method, trials in methods.items():
            if method == reference:
                continue
            counts = pair_outcomes(methods[reference], trials)
            if counts.n_pairs:
                found.append((group, method, family_of(method), counts))
    adjusted: dict[int, float | None] = {}
    for family in dict.fromkeys(f for _, _, f, _ in found):
        idx = [i for i, x in enumerate(found) if x[2] == family]
        for i, p in zip(idx, holm([found[i][3].p_value for i in idx]), strict=True):
            adjusted[i] = p
    return [
        Comparison(g, m, reference, f, c, adjusted[i], alpha)
        for i, (g, m, f, c) in enumerate(found)
    ]
