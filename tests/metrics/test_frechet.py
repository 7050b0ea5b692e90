"""The vectorised discrete Fréchet distance against similaritymeasures' reference loop.

Values must be equal, not close: the DP only selects among the same Euclidean distances.
"""

from __future__ import annotations

import numpy as np
import pytest
import similaritymeasures
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vilam_viz.metrics import frechet as frechet_module
from vilam_viz.metrics.frechet import discrete_frechet, discrete_frechet_batch

coords = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False, width=64)


def curve(max_len: int = 40, dim: int = 2) -> st.SearchStrategy[np.ndarray]:
    return st.integers(1, max_len).flatmap(lambda n: arrays(np.float64, (n, dim), elements=coords))


@settings(max_examples=150, deadline=None)
@given(curve(), curve())
def test_matches_similaritymeasures_on_random_curves(p: np.ndarray, q: np.ndarray) -> None:
    assert discrete_frechet(p, q) == similaritymeasures.frechet_dist(p, q)


@settings(max_examples=30, deadline=None)
@given(curve(25, 3), curve(25, 3))
def test_matches_in_three_dimensions_and_is_symmetric(p: np.ndarray, q: np.ndarray) -> None:
    ref = similaritymeasures.frechet_dist(p, q)
    assert discrete_frechet(p, q) == ref
    assert discrete_frechet(q, p) == ref


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 30).flatmap(lambda n: arrays(np.float64, (n, 2), elements=st.integers(-3, 3))),
    st.integers(1, 30).flatmap(lambda n: arrays(np.float64, (n, 2), elements=st.integers(-3, 3))),
)
def test_many_equal_distances_match(p: np.ndarray, q: np.ndarray) -> None:
    # integer points on a small grid: ties everywhere, and both parities of n + m - 1
    assert discrete_frechet(p, q) == similaritymeasures.frechet_dist(p, q)
    batch = discrete_frechet_batch(np.stack([p, p + 1.0]), q)
    assert batch.tolist() == [
        similaritymeasures.frechet_dist(p, q),
        similaritymeasures.frechet_dist(p + 1.0, q),
    ]


def test_long_random_walks_match() -> None:
    rng = np.random.default_rng(3)
    p = np.cumsum(rng.normal(size=(300, 2)), axis=0)
    q = np.cumsum(rng.normal(size=(220, 2)), axis=0)
    assert discrete_frechet(p, q) == similaritymeasures.frechet_dist(p, q)
    # long enough that the distances are computed in several blocks of diagonals
    long_p = np.cumsum(rng.normal(size=(1000, 2)), axis=0)
    long_q = np.cumsum(rng.normal(size=(700, 2)), axis=0)
    assert discrete_frechet(long_p, long_q) == similaritymeasures.frechet_dist(long_p, long_q)


def test_known_values() -> None:
    line = np.stack([np.linspace(0, 1, 11), np.zeros(11)], axis=1)
    assert discrete_frechet(line, line) == 0.0
    assert discrete_frechet(line, line + np.array([0.0, 0.3])) == pytest.approx(0.3)
    # a single point against a curve: the farthest point of the curve
    assert discrete_frechet(np.zeros((1, 2)), line) == pytest.approx(1.0)


def test_batch_equals_single_calls() -> None:
    rng = np.random.default_rng(0)
    curves = rng.normal(size=(7, 15, 2))
    ref = rng.normal(size=(11, 2))
    got = discrete_frechet_batch(curves, ref)
    want = [similaritymeasures.frechet_dist(c, ref) for c in curves]
    assert got.tolist() == want
    per_curve_refs = rng.normal(size=(7, 9, 2))
    got2 = discrete_frechet_batch(curves, per_curve_refs)
    assert got2.tolist() == [
        similaritymeasures.frechet_dist(c, r) for c, r in zip(curves, per_curve_refs, strict=True)
    ]
    # curves longer than the reference (the shorter side spans the diagonals)
    got3 = discrete_frechet_batch(curves, ref[:4])
    assert got3.tolist() == [similaritymeasures.frechet_dist(c, ref[:4]) for c in curves]


def test_bad_shapes_are_rejected() -> None:
    with pytest.raises(ValueError, match="at least one point"):
        discrete_frechet(np.zeros((0, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="matching"):
        discrete_frechet(np.zeros((3, 2)), np.zeros((3, 3)))


@settings(max_examples=40, deadline=None)
@given(curve(30), curve(30))
def test_block_sizes_agree(p: np.ndarray, q: np.ndarray) -> None:
    whole = discrete_frechet(p, q)
    old = frechet_module.CHUNK_CELLS
    frechet_module.CHUNK_CELLS = 1  # one diagonal's distances per block: every block boundary
    try:
        one_by_one = discrete_frechet(p, q)
        batched = discrete_frechet_batch(np.stack([p, p]), q)
    finally:
        frechet_module.CHUNK_CELLS = old
    ref = similaritymeasures.frechet_dist(p, q)
    assert one_by_one == whole == ref
    assert batched.tolist() == [ref, ref]


def test_long_curves_take_the_compiled_dp_and_keep_the_bits() -> None:
    """Two long curves (>= COMPILED_MIN_CELLS cells) run the numba DP (installed by `make`),
    with the same bits as similaritymeasures and as the numpy anti-diagonal DP."""
    from vilam_viz.metrics.frechet_compiled import compiled_kernel

    kernel = compiled_kernel()
    assert kernel is not None, "numba missing: make install adds the 'fast' extra"
    rng = np.random.default_rng(25)
    for n, m, d in ((300, 250, 2), (200, 420, 3), (1, 500, 2)):
        p = np.cumsum(rng.normal(size=(n, d)), axis=0)
        q = np.cumsum(rng.normal(size=(m, d)), axis=0)
        ref = similaritymeasures.frechet_dist(p, q)
        assert n * m < frechet_module.COMPILED_MIN_CELLS or n == 1
        numpy_dp = discrete_frechet(p, q)  # below the threshold: the numpy path
        compiled = float(np.sqrt(kernel(p, q) if n <= m else kernel(q, p)))
        assert numpy_dp == ref == compiled
    p = np.cumsum(rng.normal(size=(500, 2)), axis=0)
    q = np.cumsum(rng.normal(size=(600, 2)), axis=0)
    assert frechet_module.COMPILED_MIN_CELLS <= 500 * 600
    assert discrete_frechet(p, q) == similaritymeasures.frechet_dist(p, q)
    assert discrete_frechet(q, p) == similaritymeasures.frechet_dist(q, p)


def test_a_compiled_batch_scores_each_curve_with_the_same_bits() -> None:
    """`discrete_frechet_batch(..., compiled=True)` (a long replay's chosen rollouts): numba's DP
    per curve, equal to the numpy batch and to similaritymeasures, references shared or not."""
    from vilam_viz.metrics.frechet_compiled import compiled_kernel

    assert compiled_kernel() is not None, "numba missing: make install adds the 'fast' extra"
    rng = np.random.default_rng(7)
    for b, n, m in ((4, 31, 31), (3, 40, 12), (2, 2, 2), (1, 1, 9)):
        curves = np.cumsum(rng.normal(size=(b, n, 2)), axis=1)
        shared = np.cumsum(rng.normal(size=(m, 2)), axis=0)
        own = np.cumsum(rng.normal(size=(b, m, 2)), axis=1)
        for ref in (shared, own):
            got = discrete_frechet_batch(curves, ref, compiled=True)
            assert got.dtype == np.float64 and got.shape == (b,)
            assert got.tolist() == discrete_frechet_batch(curves, ref).tolist()
            refs = np.broadcast_to(ref, (b, m, 2))
            assert got.tolist() == [
                similaritymeasures.frechet_dist(c, r) for c, r in zip(curves, refs, strict=True)
            ]
