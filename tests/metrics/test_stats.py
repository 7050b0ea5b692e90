"""The tables' statistics against scipy and textbook examples: Wilson intervals, the seeded
bootstrap, the exact McNemar test paired by trial seed, Holm's step-down."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from scipy import stats

from vilam_viz.metrics.stats import (
    BOOTSTRAP_SEED,
    Interval,
    PairedCounts,
    bootstrap_mean_interval,
    compare_to_reference,
    holm,
    mcnemar_exact,
    pair_outcomes,
    wilson_interval,
)


def _wilson_by_definition(k: int, n: int, z: float) -> tuple[float, float]:
    """Wilson (1927): the roots of (p̂ - p)² = z² p (1 - p) / n."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_wilson_8_of_10_is_the_textbook_interval_and_scipys() -> None:
    ci = wilson_interval(8, 10)
    assert ci is not None
    # the value quoted for 8/10 (e.g. Brown, Cai & DasGupta 2001's examples): 0.490 to 0.943
    assert ci.low == pytest.approx(0.4902, abs=1e-4) and ci.high == pytest.approx(0.9433, abs=1e-4)
    ref = stats.binomtest(8, 10).proportion_ci(confidence_level=0.95, method="wilson")
    assert (ci.low, ci.high) == (ref.low, ref.high)
    low, high = _wilson_by_definition(8, 10, stats.norm.ppf(0.975))
    assert ci.low == pytest.approx(low, rel=1e-12) and ci.high == pytest.approx(high, rel=1e-12)


@pytest.mark.parametrize(("k", "n"), [(0, 5), (5, 5), (1, 1), (3, 7), (37, 40)])
def test_wilson_equals_scipy_on_fixed_inputs(k: int, n: int) -> None:
    ci = wilson_interval(k, n, confidence=0.9)
    ref = stats.binomtest(k, n).proportion_ci(confidence_level=0.9, method="wilson")
    assert ci == Interval(float(ref.low), float(ref.high))
    assert 0.0 <= ci.low <= k / n <= ci.high <= 1.0


def test_wilson_without_trials_is_none_and_bad_counts_are_refused() -> None:
    assert wilson_interval(0, 0) is None
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(6, 5)


def test_bootstrap_equals_scipys_seeded_bca_on_the_sorted_values() -> None:
    values = [12.1, 9.7, 15.3, 11.0, 10.2, 30.5, 9.9]
    ci = bootstrap_mean_interval(values)
    ref = stats.bootstrap(
        (np.sort(values),), np.mean, method="BCa", rng=np.random.default_rng(BOOTSTRAP_SEED)
    ).confidence_interval
    assert ci == Interval(float(ref.low), float(ref.high))
    assert ci.low < float(np.mean(values)) < ci.high


def test_bootstrap_is_seeded_and_free_of_the_order() -> None:
    values = [float(x) for x in np.random.default_rng(3).gamma(2.0, 3.0, size=15)]
    first = bootstrap_mean_interval(values)
    shuffled = values[:]
    random.Random(7).shuffle(shuffled)
    assert shuffled != values
    assert bootstrap_mean_interval(shuffled) == first  # same floats, bit for bit
    assert bootstrap_mean_interval(values) == first
    assert bootstrap_mean_interval(values, seed=BOOTSTRAP_SEED + 1) != first  # the seed matters


def test_bootstrap_small_and_degenerate_samples() -> None:
    assert bootstrap_mean_interval([]) is None
    assert bootstrap_mean_interval([4.2]) is None  # one trial: no spread to resample
    assert bootstrap_mean_interval([3.0, 3.0, 3.0]) == Interval(3.0, 3.0)
    two = bootstrap_mean_interval([1.0, 2.0])  # BCa's jackknife degenerates: percentile
    assert two is not None and 1.0 <= two.low <= two.high <= 2.0
    with pytest.raises(ValueError, match="finite"):
        bootstrap_mean_interval([1.0, float("nan")])


def test_mcnemar_exact_on_textbook_examples() -> None:
    # Fagerland, Lydersen & Laake (2013), the airway hyper-responsiveness example: 1 and 7
    # discordant pairs, exact conditional p = 0.070 (= 2 · 9 / 256)
    assert mcnemar_exact(1, 7) == pytest.approx(18 / 256, rel=1e-12)
    assert mcnemar_exact(7, 1) == mcnemar_exact(1, 7)
    # Agresti (Categorical Data Analysis), presidential approval: 150 and 86 discordant pairs,
    # McNemar's z = (86 - 150) / sqrt(236) = -4.17; the exact test agrees in order of magnitude
    p = mcnemar_exact(150, 86)
    assert p == stats.binomtest(150, 236, 0.5).pvalue
    assert p == pytest.approx(2 * stats.binom.cdf(86, 236, 0.5), rel=1e-9)
    z2 = (150 - 86) ** 2 / 236
    assert z2 == pytest.approx(17.36, abs=0.01)
    assert 0.5 < p / stats.chi2.sf(z2, 1) < 2.0
    assert mcnemar_exact(0, 0) == 1.0  # no discordant pair: nothing tells them apart


def test_holm_step_down() -> None:
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4·0.005, 3·0.01, 2·0.03, max(1·0.04, 0.06)
    got = holm([0.01, 0.04, 0.03, 0.005])
    assert got == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.2, None, 0.9]) == pytest.approx([0.4, None, 0.9])
    assert holm([None]) == [None]
    assert holm([0.3, 0.6]) == pytest.approx([0.6, 0.6])  # capped, monotone in the sorted order
    with pytest.raises(ValueError):
        holm([1.5])


def test_holm_is_between_bonferroni_and_unadjusted_and_keeps_the_order() -> None:
    p = list(np.random.default_rng(1).uniform(0, 0.2, size=8))
    adj = holm(p)
    for raw, a in zip(p, adj, strict=True):
        assert raw <= a <= min(1.0, 8 * raw) + 1e-15
    in_order = [adj[i] for i in np.argsort(p)]
    assert in_order == sorted(in_order)  # a smaller p never gets a larger adjusted p


def test_pairing_is_by_trial_seed_not_by_position() -> None:
    vilam = {100: True, 101: True, 102: False, 103: True, 104: False}
    dwa = {104: True, 103: False, 102: False, 101: True, 100: False, 105: True}
    counts = pair_outcomes(vilam, dwa)
    # seed by seed: 100 only ViLAM, 101 both, 102 neither, 103 only ViLAM, 104 only DWA
    assert counts == PairedCounts(both=1, only_a=2, only_b=1, neither=1, unpaired=1)
    # pairing by position would have paired 100 with 104, 101 with 103, ...: a different table
    by_position = list(zip(vilam.values(), list(dwa.values())[:5], strict=True))
    assert sum(a and not b for a, b in by_position) != counts.only_a
    shuffled = dict(random.Random(2).sample(list(dwa.items()), len(dwa)))
    assert pair_outcomes(vilam, shuffled) == counts
    assert counts.p_value == mcnemar_exact(2, 1)
    assert counts.to_dict()["n_pairs"] == 5


def test_compare_to_reference_holm_corrects_within_each_family() -> None:
    rng = random.Random(5)
    outcomes = {
        f"Scen. {sc}": {
            m: {seed: rng.random() < rate for seed in range(30)}
            for m, rate in (("vilam", 0.9), ("dwa_lidar", 0.3), ("vanp", 0.5), ("abl", 0.7))
        }
        for sc in (1, 2)
    }
    found = compare_to_reference(
        outcomes, "vilam", lambda m: "ablations" if m == "abl" else "baselines"
    )
    assert [(c.group, c.method) for c in found] == [
        (g, m) for g in ("Scen. 1", "Scen. 2") for m in ("dwa_lidar", "vanp", "abl")
    ]
    for family in ("baselines", "ablations"):
        mine = [c for c in found if c.family == family]
        assert [c.p_holm for c in mine] == holm([c.counts.p_value for c in mine])
    base = next(c for c in found if c.method == "dwa_lidar")
    assert base.significant and base.winner == "vilam"
    assert base.counts == pair_outcomes(
        outcomes["Scen. 1"]["vilam"], outcomes["Scen. 1"]["dwa_lidar"]
    )
    # a group without the reference gives no comparison
    assert compare_to_reference({"x": {"vanp": {1: True}}}, "vilam", lambda m: "f") == []
