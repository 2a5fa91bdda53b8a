"""The baselines: volume removal, max regret against its definition and exact arithmetic, random acquisition.

Max regret's two exact algorithms give the same scores bit for bit, so choosing by cost changes nothing else.
"""

from __future__ import annotations

from fractions import Fraction

import exact_reference as exact
import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_arrays import random_context
from response_reference import reference_probabilities

import alignpref as ap
from alignpref.acquisition import QueryContext, RandomAcquisition, max_regret, volume_removal
from alignpref.acquisition.baselines import _favourites, _max_regret_by_sample_pairs, _max_regret_by_staircase
from alignpref.errors import InvalidInputError


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_items=st.integers(2, 14),
    n_samples=st.integers(1, 40),
    n_groups=st.integers(1, 5),
    scale=st.sampled_from([1e-3, 1.0, 1e6]),
    rounded=st.booleans(),
)
def test_the_two_max_regret_algorithms_agree_bit_for_bit(seed, n_items, n_samples, n_groups, scale, rounded):
    rng = np.random.default_rng(seed)
    rewards = scale * rng.standard_normal((n_samples, n_items))
    log_density = -30.0 * rng.random(n_samples)
    if rounded:  # ties between items and between samples
        rewards, log_density = np.round(rewards / scale, 1) * scale, np.round(log_density, 0)
    groups = rng.integers(0, n_groups, n_items)
    queries = ap.grouped_queries(groups) if np.bincount(groups).max() > 1 else ap.all_queries(n_items)
    component, favourite = _favourites(rewards, queries)
    by_pairs = _max_regret_by_sample_pairs(rewards, queries, log_density, favourite)
    by_staircase = _max_regret_by_staircase(rewards, queries, log_density, component, favourite, chunk_entries=50)
    np.testing.assert_array_equal(by_pairs, by_staircase)


@pytest.mark.parametrize("variant", ["worst_case", "expected"])
def test_volume_removal_prefers_uncertain_answers(variant):
    P = np.array([[[0.5], [0.5]], [[0.95], [0.05]]])
    scores = volume_removal(P, variant=variant)
    assert scores[0] > scores[1]
    expected = {"worst_case": [0.5, 0.05], "expected": [0.5, 1 - 0.95**2 - 0.05**2]}[variant]
    np.testing.assert_allclose(scores, expected)


def max_regret_slow(rewards: np.ndarray, queries: np.ndarray, log_density: np.ndarray) -> np.ndarray:
    """Loop over sample pairs; favourites within each connected group of items."""
    n_items = rewards.shape[1]
    parent = list(range(n_items))

    def find(x):
        while parent[x] != x:
            x = parent[x]
        return x

    for i, j in queries:
        parent[find(i)] = find(j)
    used = sorted(set(queries.ravel().tolist()))
    groups = {}
    for item in used:
        groups.setdefault(find(item), []).append(item)
    index: dict[tuple[int, ...], list[int]] = {}
    for n, q in enumerate(queries.tolist()):
        index.setdefault(tuple(sorted(q)), []).append(n)
    scores = np.full(len(queries), -np.inf)
    for members in groups.values():
        for a in range(rewards.shape[0]):
            for b in range(rewards.shape[0]):
                best_a = members[int(np.argmax(rewards[a, members]))]
                best_b = members[int(np.argmax(rewards[b, members]))]
                regret = rewards[a, best_a] - rewards[a, best_b] + rewards[b, best_b] - rewards[b, best_a]
                key = tuple(sorted((best_a, best_b)))
                if best_a != best_b and key in index and regret > 0:
                    value = log_density[a] + log_density[b] + np.log(regret)
                    for n in index[key]:
                        scores[n] = max(scores[n], value)
    return scores


@pytest.mark.parametrize("grouped", [False, True])
def test_max_regret_equals_the_pairwise_definition(rng, grouped):
    n_items, n_samples = 14, 25
    rewards = rng.standard_normal((n_samples, n_items))
    log_density = -50.0 * rng.random(n_samples)  # large magnitudes: exp() of these would underflow products
    queries = ap.grouped_queries(np.arange(n_items) // 4) if grouped else ap.all_queries(n_items)
    np.testing.assert_allclose(
        max_regret(rewards, queries, log_density), max_regret_slow(rewards, queries, log_density)
    )


@pytest.mark.parametrize("algorithm", ["sample pairs", "staircase"])
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("layout", ["all pairs", "groups", "subsampled", "duplicated"])
def test_both_max_regret_algorithms_equal_the_definition_with_ties(seed, layout, algorithm):
    generator = np.random.default_rng(seed)
    n_items, n_samples = 12, 30
    rewards = np.round(generator.standard_normal((n_samples, n_items)), 1)  # ties between items
    log_density = np.round(-5.0 * generator.random(n_samples), 0)  # ties between samples
    queries = {
        "all pairs": ap.all_queries(n_items),
        "groups": ap.grouped_queries(generator.integers(0, 4, n_items)),
        "subsampled": ap.subsample_queries(ap.all_queries(n_items), 20, generator),
        "duplicated": np.concatenate([ap.all_queries(n_items)[:10], ap.all_queries(n_items)[:10, ::-1]]),
    }[layout]
    component, favourite = _favourites(rewards, queries)
    if algorithm == "sample pairs":
        scores = _max_regret_by_sample_pairs(rewards, queries, log_density, favourite)
    else:
        scores = _max_regret_by_staircase(rewards, queries, log_density, component, favourite, chunk_entries=60)
    np.testing.assert_allclose(scores, max_regret_slow(rewards, queries, log_density))


def test_max_regret_asks_the_favourites_of_two_disagreeing_samples():
    # Two samples: one prefers item 0, the other item 2; item 1 is nobody's favourite.
    rewards = np.array([[3.0, 1.0, 0.0], [0.0, 1.0, 3.0]])
    scores = max_regret(rewards, ap.all_queries(3), np.zeros(2))
    assert np.argmax(scores) == 1  # the pair (0, 2)
    assert np.isneginf(scores[[0, 2]]).all()


def test_random_acquisition_is_reproducible_and_uniform(rng):
    context, _ = random_context(rng)
    first = RandomAcquisition()(
        QueryContext(context.queries, context.item_rewards, context.belief, 1.0, np.random.default_rng(5))
    )
    second = RandomAcquisition()(
        QueryContext(context.queries, context.item_rewards, context.belief, 1.0, np.random.default_rng(5))
    )
    np.testing.assert_array_equal(first, second)
    assert 0.4 < first.mean() < 0.6


def max_regret_exact(rewards, queries, log_density):
    """:func:`max_regret_slow` in exact arithmetic: rational regrets, mpmath logarithms."""
    n_items = rewards.shape[1]
    parent = list(range(n_items))

    def find(x):
        while parent[x] != x:
            x = parent[x]
        return x

    for i, j in queries:
        parent[find(i)] = find(j)
    groups = {}
    for item in sorted(set(queries.ravel().tolist())):
        groups.setdefault(find(item), []).append(item)
    scores = np.full(len(queries), -np.inf)
    for members in groups.values():
        for a in range(rewards.shape[0]):
            for b in range(rewards.shape[0]):
                best_a = members[int(np.argmax(rewards[a, members]))]
                best_b = members[int(np.argmax(rewards[b, members]))]
                value = [Fraction(rewards[s, t]) for s, t in ((a, best_a), (a, best_b), (b, best_b), (b, best_a))]
                regret = value[0] - value[1] + value[2] - value[3]
                if best_a == best_b or regret <= 0:
                    continue
                log_score = float(
                    mpmath.mpf(log_density[a])
                    + mpmath.mpf(log_density[b])
                    + mpmath.log(mpmath.mpf(regret.numerator) / regret.denominator)
                )
                for n, query in enumerate(queries.tolist()):
                    if sorted(query) == sorted((best_a, best_b)):
                        scores[n] = max(scores[n], log_score)
    return scores


@settings(max_examples=150, deadline=None)
@given(
    data=st.data(),
    layout=st.sampled_from(["all pairs", "groups of two"]),
    n_samples=st.integers(1, 5),
)
def test_max_regret_matches_exact_arithmetic_for_any_finite_rewards(data, layout, n_samples):
    n_items = 4
    rewards = exact.rows(data.draw, n_samples, n_items)
    log_density = np.array(
        data.draw(
            st.lists(
                st.one_of(st.floats(-50.0, 0.0), st.sampled_from([-1e308, -exact.FLOAT_MAX])),
                min_size=n_samples,
                max_size=n_samples,
            )
        )
    )
    # All pairs of one pool take the sample-pairs algorithm; pairs within groups take the staircase (M >= 4).
    queries = ap.all_queries(n_items) if layout == "all pairs" else np.array([[0, 1], [2, 3]])
    with np.errstate(all="raise", under="ignore"):
        scores = max_regret(rewards, queries, log_density)
    reference = max_regret_exact(rewards, queries, log_density)
    assert not np.isnan(scores).any()
    assert not np.isposinf(scores).any()
    np.testing.assert_array_equal(np.isneginf(scores), np.isneginf(reference))
    finite = np.isfinite(reference)
    # Three roundings of the log-densities' sum, and of log(regret) with a regret rounded to a relative 3 eps.
    tolerance = 8 * exact.EPS * np.abs(log_density).max() + 4 * exact.EPS * (np.abs(reference[finite]) + 1.0)
    assert (np.abs(scores[finite] - reference[finite]) <= tolerance).all(), (scores, reference)


def test_a_regret_beyond_the_range_keeps_a_finite_log():
    # Regret 4e308 (beyond float64) for the pair (0, 1): log(4e308) = 710.0, finite.
    rewards = np.array([[1e308, -1e308], [-1e308, 1e308]])
    score = max_regret(rewards, [[0, 1]], np.zeros(2))[0]
    assert score == pytest.approx(np.log(4.0) + np.log(1e308), rel=1e-15)


# ------------------------------------------------------------------ other response models (issue 15)
@pytest.mark.parametrize(("model", "k"), [(ap.WeakComparison(0.8), 2), (ap.Ranking(), 3)])
@pytest.mark.parametrize("variant", ["worst_case", "expected"])
def test_volume_removal_uses_the_models_answers(rng, model, k, variant):
    context, _ = random_context(rng, n_items=7, n_samples=20, k=k, feedback=model)
    P = np.stack(
        [reference_probabilities(model, context.item_rewards, query, context.beta) for query in context.queries]
    )
    mean = P @ context.belief.weights  # (N, A)
    reference = 1.0 - mean.max(axis=1) if variant == "worst_case" else 1.0 - (mean**2).sum(axis=1)
    np.testing.assert_allclose(ap.acquisition.VolumeRemoval(variant)(context), reference, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("model", [ap.WeakComparison(0.1), ap.Ranking()], ids=lambda model: model.name)
def test_max_regret_refuses_a_model_it_does_not_define(rng, model):
    context, _ = random_context(rng, n_items=6, n_samples=10, feedback=model)
    with pytest.raises(InvalidInputError, match="max regret is defined for pairwise choices") as error:
        ap.acquisition.MaxRegret()(context)
    assert error.value.argument == "feedback"
    with pytest.raises(InvalidInputError, match="max regret is defined for pairwise choices"):
        ap.acquisition.make_acquisition("max_regret", feedback=model)


def test_random_scores_any_models_candidates_from_one_draw_each(rng):
    context, _ = random_context(rng, n_items=6, n_samples=10, k=3, feedback=ap.Ranking())
    scores = RandomAcquisition()(context)
    np.testing.assert_array_equal(scores, np.random.default_rng(0).random(len(context.queries)))
