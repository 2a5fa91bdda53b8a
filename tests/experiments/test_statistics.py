"""The summaries' statistics against slow reference computations written out here."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import norm, rankdata, wilcoxon

from alignpref.errors import InvalidInputError
from alignpref.experiments.statistics import holm, paired_wilcoxon, queries_saved, reached_at, relative_gain


def _exact_signed_rank_p(differences: np.ndarray) -> float:
    """Two-sided exact p-value by enumerating all 2^n sign patterns of the ranks (no ties, no zeros)."""
    ranks = rankdata(np.abs(differences))
    observed = ranks[differences > 0].sum()
    totals = np.array(
        [
            sum(r for r, s in zip(ranks, signs, strict=True) if s)
            for signs in itertools.product((False, True), repeat=len(ranks))
        ]
    )
    return min(1.0, 2 * min(np.mean(totals <= observed), np.mean(totals >= observed)))


def _exact_signed_rank_p_by_counting(differences: np.ndarray) -> float:
    """The same p-value for larger n: count the subsets of {1..n} with each rank sum (dynamic programming)."""
    n = len(differences)
    ranks = rankdata(np.abs(differences)).astype(int)
    observed = int(ranks[differences > 0].sum())
    ways = [1] + [0] * (n * (n + 1) // 2)
    for rank in range(1, n + 1):
        for total in range(len(ways) - 1, rank - 1, -1):
            ways[total] += ways[total - rank]
    below, above = sum(ways[: observed + 1]), sum(ways[observed:])
    return min(1.0, 2 * min(below, above) / 2**n)


def _normal_approximation_p(differences: np.ndarray) -> float:
    """Zeros dropped, average ranks, tie-corrected variance, no continuity correction, two-sided."""
    kept = differences[differences != 0]
    n = len(kept)
    ranks = rankdata(np.abs(kept))
    _, tie_sizes = np.unique(np.abs(kept), return_counts=True)
    mean = n * (n + 1) / 4
    variance = n * (n + 1) * (2 * n + 1) / 24 - np.sum(tie_sizes**3 - tie_sizes) / 48
    distance = abs(ranks[kept > 0].sum() - mean)
    return float(2 * norm.sf(distance / math.sqrt(variance)))


@pytest.mark.parametrize("n", [5, 9, 12])
def test_wilcoxon_without_ties_is_the_exact_enumeration(rng, n):
    for _ in range(5):
        differences = rng.normal(0.3, 1.0, size=n)
        assert paired_wilcoxon(differences) == pytest.approx(_exact_signed_rank_p(differences), rel=1e-12)


def test_wilcoxon_on_fifty_seeds_is_the_exact_distribution(rng):
    """The study's 50 seeds: exact (scipy's default switches to the normal approximation above 50)."""
    for shift in (0.0, 0.2, 0.5):
        differences = rng.normal(shift, 1.0, size=50)
        assert paired_wilcoxon(differences) == pytest.approx(_exact_signed_rank_p_by_counting(differences), rel=1e-9)


@pytest.mark.parametrize("n", [20, 50, 80])
def test_wilcoxon_with_ties_and_zeros_is_the_corrected_normal_approximation(rng, n):
    differences = np.round(rng.normal(0.4, 1.0, size=n), 1)  # ties, and some zeros
    differences[:3] = 0.0
    assert paired_wilcoxon(differences) == pytest.approx(_normal_approximation_p(differences), rel=1e-9)


def test_wilcoxon_above_fifty_seeds_without_ties_is_the_normal_approximation(rng):
    differences = rng.normal(0.2, 1.0, size=120)
    assert paired_wilcoxon(differences) == pytest.approx(_normal_approximation_p(differences), rel=1e-9)


def test_wilcoxon_is_scipys_default(rng):
    for n in (3, 10, 30, 50, 51):
        differences = np.round(rng.normal(0.2, 1.0, size=n), 2)
        assert paired_wilcoxon(differences) == wilcoxon(differences).pvalue


def test_wilcoxon_with_nothing_to_test_is_one():
    assert paired_wilcoxon([0.0, 0.0, 0.0]) == 1.0
    assert paired_wilcoxon([2.0]) == 1.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-100, 100, allow_nan=False), min_size=2, max_size=40))
def test_wilcoxon_is_a_p_value_and_symmetric(values):
    differences = np.array(values)
    p = paired_wilcoxon(differences)
    assert 0 < p <= 1
    assert paired_wilcoxon(-differences) == pytest.approx(p, rel=1e-12)


def test_holm_on_a_hand_worked_example():
    # Sorted: 0.005 x 4 = 0.02; 0.01 x 3 = 0.03; 0.03 x 2 = 0.06; 0.04 x 1 = 0.04 -> max(0.06, 0.04) = 0.06.
    # Step-down at 0.05: 0.005 <= 0.0125 yes, 0.01 <= 0.0167 yes, 0.03 <= 0.025 no: stop.
    adjusted, rejected = holm([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(adjusted, [0.03, 0.06, 0.06, 0.02], rtol=1e-12)
    assert rejected.tolist() == [True, False, False, True]
    adjusted, rejected = holm([0.5, 0.9])  # 0.5 x 2 = 1.0 (capped), 0.9 -> max(1.0, 0.9)
    np.testing.assert_allclose(adjusted, [1.0, 1.0])
    assert not rejected.any()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=1, max_size=30), st.sampled_from([0.01, 0.05, 0.1]))
def test_holm_rejects_what_the_step_down_procedure_rejects(p_values, alpha):
    adjusted, rejected = holm(p_values, alpha)
    order = sorted(range(len(p_values)), key=lambda i: p_values[i])
    expected = [False] * len(p_values)
    for position, index in enumerate(order):
        if p_values[index] > alpha / (len(p_values) - position):
            break
        expected[index] = True
    assert rejected.tolist() == expected
    assert np.all(adjusted >= np.array(p_values))
    assert np.all(adjusted <= 1)


def test_holm_refuses_what_is_not_a_p_value():
    with pytest.raises(InvalidInputError, match=r"p_values: must lie in \[0, 1\], got 1.5"):
        holm([0.2, 1.5])


def test_reached_at_interpolates_between_query_counts():
    counts = [0, 1, 2, 3]
    curves = np.array([[0.0, 1.0, 3.0, 4.0]] * 5 + [[0.0, 3.0, 1.0, 5.0]])
    levels = np.array([2.0, 0.0, 5.0, 4.0, -1.0, 2.0])
    # 2 between counts 1 (value 1) and 2 (value 3): 1.5; at the start: 0; never: inf; exactly at 3: 3;
    # below the start: 0; the first crossing of a curve that goes up, down, up: 2/3.
    np.testing.assert_allclose(reached_at(counts, curves, levels), [1.5, 0.0, np.inf, 3.0, 0.0, 2 / 3])
    assert reached_at([0, 2, 6], [0.0, 1.0, 3.0], 2.0) == pytest.approx(4.0)  # 2 + (2 - 1) / (3 - 1) * 4


def _slow_crossing(counts, curve, level) -> float:
    for j, value in enumerate(curve):
        if value >= level:
            if j == 0:
                return float(counts[0])
            return counts[j - 1] + (level - curve[j - 1]) / (value - curve[j - 1]) * (counts[j] - counts[j - 1])
    return math.inf


def test_queries_saved_is_the_direct_bootstrap(rng):
    n_seeds, counts = 12, np.arange(11)
    baseline = np.cumsum(rng.uniform(0, 1, size=(n_seeds, 11)), axis=1)
    policy = baseline + 0.4 * counts + rng.normal(0, 0.5, size=(n_seeds, 11))
    result = queries_saved(policy, baseline, counts, 8, n_resamples=300, random_state=5)
    point = _slow_crossing(counts, policy.mean(axis=0), baseline[:, 8].mean())
    assert result.reached_at == pytest.approx(point)
    assert result.saved == pytest.approx(8 - point)
    draws = np.random.default_rng(5).integers(0, n_seeds, size=(300, n_seeds))  # the same resamples
    saved = sorted(8 - _slow_crossing(counts, policy[rows].mean(axis=0), baseline[rows, 8].mean()) for rows in draws)
    assert result.low == pytest.approx(saved[math.ceil(300 * 0.025) - 1])  # the 8th smallest of 300
    assert result.high == pytest.approx(saved[math.ceil(300 * 0.975) - 1])  # the 293rd
    assert result.reached
    assert 0 < result.low <= result.saved <= result.high


def test_queries_saved_by_a_policy_twice_as_fast_is_half_of_k():
    counts = np.arange(0, 21)
    baseline = np.tile(counts * 1.0, (6, 1)) + np.arange(6)[:, None]  # seed offsets, slope 1
    policy = np.tile(counts * 2.0, (6, 1)) + np.arange(6)[:, None]  # slope 2, same offsets
    result = queries_saved(policy, baseline, counts, 20, n_resamples=200)
    assert (result.reached_at, result.saved, result.low, result.high) == pytest.approx((10, 10, 10, 10))


def test_a_policy_that_never_gets_there_is_not_reached():
    counts = np.arange(0, 6)
    baseline = np.tile(counts * 1.0, (4, 1))
    slower = np.tile(counts * 0.5, (4, 1))
    result = queries_saved(slower, baseline, counts, 2, n_resamples=50)
    assert result.reached_at == pytest.approx(4.0)
    assert result.saved == pytest.approx(-2.0)
    assert not result.reached
    never = queries_saved(slower, baseline, counts, 5, n_resamples=50)
    assert never.reached_at == math.inf
    assert never.low == -math.inf
    assert never.high == -math.inf


def test_queries_saved_where_smaller_is_better_negates_the_curves(rng):
    counts = np.arange(8)
    baseline = -np.cumsum(rng.uniform(0, 1, size=(10, 8)), axis=1)
    policy = baseline - 0.3 * counts
    larger = queries_saved(-policy, -baseline, counts, 6, n_resamples=100)
    smaller = queries_saved(policy, baseline, counts, 6, n_resamples=100, larger_is_better=False)
    assert smaller == larger


def test_relative_gain():
    assert relative_gain(-8.0, -10.0) == pytest.approx(0.2)
    assert relative_gain(0.3, 0.2, larger_is_better=False) == pytest.approx(-0.5)
    assert relative_gain(1.0, 0.0) is None
