"""The trials-per-cell calculation: the exact McNemar test's power by enumeration and by seeded
simulation agree with each other, with a closed form where one exists, and Connor's example."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from vilam_viz.evaluate.power import (
    PairedDesign,
    connor_trials,
    exact_power,
    first_reaching,
    holm_reject,
    mcnemar_p_table,
    power_table,
    simulated_power,
)
from vilam_viz.metrics.stats import holm, mcnemar_exact


def test_connor_matches_the_published_example() -> None:
    # Connor (1987), p. 209, as the usual calculators quote it: p01 = 0.45, p10 = 0.05,
    # two-sided alpha = 0.05, power 0.8 -> 23 pairs
    assert connor_trials(0.05, 0.45, 0.05, 0.8) == 23
    assert connor_trials(0.45, 0.05) == 23  # the direction does not matter
    with pytest.raises(ValueError):
        connor_trials(0.2, 0.2)


def test_the_p_value_table_is_the_exact_mcnemar_test() -> None:
    table = mcnemar_p_table(24)
    for d in range(25):
        for b in range(d + 1):
            assert table[d, b] == pytest.approx(mcnemar_exact(b, d - b), rel=1e-12, abs=1e-15)
        assert np.isnan(table[d, d + 1 :]).all()


def test_exact_power_without_losses_has_a_closed_form() -> None:
    # p01 = 0: every discordant pair is a win, p = 2 / 2^d, below 0.05 from d = 6 on and below
    # 0.05 / 8 from d = 9 on, so power(n) = P(Binomial(n, p10) >= 6) (resp. >= 9)
    for n in range(1, 41):
        assert exact_power(n, 0.2, 0.0) == pytest.approx(stats.binom.sf(5, n, 0.2), abs=1e-12)
        assert exact_power(n, 0.2, 0.0, 0.05 / 8) == pytest.approx(
            stats.binom.sf(8, n, 0.2), abs=1e-12
        )


def test_simulation_agrees_with_enumeration_and_is_seeded() -> None:
    design = PairedDesign(0.5, 0.7, 0.3).check()
    sim = simulated_power(30, design.p10, design.p01, replicates=4000)
    exact = np.array([exact_power(n, design.p10, design.p01) for n in range(1, 31)])
    se = np.sqrt(exact * (1 - exact) / 4000)
    assert np.all(np.abs(sim - exact) <= 4 * se + 1e-9)
    again = simulated_power(30, design.p10, design.p01, replicates=4000)
    assert np.array_equal(sim, again)
    other = simulated_power(30, design.p10, design.p01, replicates=4000, seed=1)
    assert not np.array_equal(sim, other)


def test_vectorised_holm_agrees_with_metrics_holm() -> None:
    p = np.random.default_rng(0).uniform(0, 0.1, size=(200, 8, 3))
    p[::7, 2, :] = p[::7, 3, :]  # ties
    got = holm_reject(p, 0.05)
    for i in range(p.shape[0]):
        for k in range(p.shape[2]):
            want = [a < 0.05 for a in holm(list(p[i, :, k]))]  # type: ignore[operator]
            assert got[i, :, k].tolist() == want


def test_holm_power_lies_between_bonferroni_and_the_unadjusted_test() -> None:
    d = PairedDesign(0.8, 1.0)
    holm8 = simulated_power(40, d.p10, d.p01, comparisons=8, replicates=2000, chunk=250)
    alone = np.array([exact_power(n, d.p10, d.p01) for n in range(1, 41)])
    bonf = np.array([exact_power(n, d.p10, d.p01, 0.05 / 8) for n in range(1, 41)])
    se = np.sqrt(0.25 / 2000)
    assert np.all(holm8 >= bonf - 4 * se) and np.all(holm8 <= alone + 4 * se)


def test_designs_and_the_small_power_table() -> None:
    d = PairedDesign(0.3, 0.5, 0.0)
    assert (d.p10, d.p01) == pytest.approx((0.35, 0.15))  # independence
    assert PairedDesign(0.8, 1.0, 0.7).p01 == 0.0  # ViLAM always succeeds: phi cannot matter
    with pytest.raises(ValueError, match="impossible"):
        PairedDesign(0.3, 0.5, 0.9).check()
    (row,) = power_table([PairedDesign(0.8, 1.0)], n_max=60, replicates=2000)
    want = first_reaching(np.array([stats.binom.sf(5, n, 0.2) for n in range(1, 61)]))
    assert row.exact == want == row.exact_stays
    assert row.connor == connor_trials(0.2, 0.0)
    assert row.simulated is not None and abs(row.simulated - want) <= 3
    assert row.exact_bonferroni is not None and row.exact_bonferroni > row.exact
    assert row.simulated_holm is not None
    assert row.exact <= row.simulated_holm <= row.exact_bonferroni + 3
    assert first_reaching(np.array([0.1, 0.5])) is None
