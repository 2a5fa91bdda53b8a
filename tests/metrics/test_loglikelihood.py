"""f^LL against its definition, its factors, exact arithmetic and large rewards."""

from __future__ import annotations

import exact_reference as exact
import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from response_reference import reference_probabilities

import alignpref as ap
from alignpref.metrics import LogLikelihoodAlignment, loglikelihood, loglikelihood_matrix, rho_matrix


def loglikelihood_slow(a: np.ndarray, b: np.ndarray, queries: np.ndarray, beta: float) -> np.ndarray:
    def g(scorer, chooser):
        total = 0.0
        for query in queries:
            preferred = query[int(np.argmax(chooser[query]))]
            logits = beta * scorer[query]
            total += beta * scorer[preferred] - np.log(np.sum(np.exp(logits - logits.max()))) - logits.max()
        return total

    return np.array([[g(x, y) + g(y, x) for y in b] for x in a])


@pytest.mark.parametrize("k", [2, 3])
def test_loglikelihood_matrix_matches_its_definition(rng, k):
    a, b = rng.standard_normal((6, 10)), rng.standard_normal((4, 10))
    queries = ap.all_queries(10, k)[:25]
    np.testing.assert_allclose(
        loglikelihood_matrix(a, b, queries, 2.0), loglikelihood_slow(a, b, queries, 2.0), rtol=1e-12
    )


def test_loglikelihood_matrix_is_symmetric_and_chunk_free(rng, monkeypatch):
    a = rng.standard_normal((7, 12))
    queries = ap.all_queries(12)
    full = loglikelihood_matrix(a, a, queries, 1.0)
    np.testing.assert_allclose(full, full.T)
    assert (full <= 0).all()
    monkeypatch.setattr("alignpref.metrics.loglikelihood._BLOCK_ENTRIES", 20)
    np.testing.assert_allclose(loglikelihood_matrix(a, a, queries, 1.0), full, rtol=1e-12)


def test_loglikelihood_factors_reproduce_the_matrix(rng):
    items = rng.standard_normal((15, 4))
    params = rng.standard_normal((50, 4))
    metric = LogLikelihoodAlignment(ap.LinearReward(), items, ap.all_queries(15)[::9], 2.5)  # 12 queries, rank 24
    A, B = metric.factors(params)
    assert A.shape == B.shape == (50, 24)
    assert (A <= 0).all()
    assert (B >= 0).all()
    np.testing.assert_allclose(A @ B.T + B @ A.T, metric.matrix(params, params), rtol=1e-12)
    assert metric.factors(params[:40]) is None  # 2 r >= M: the dense matrix is as cheap


@settings(max_examples=40, deadline=None)
@given(magnitude=st.floats(1.0, 1e4), seed=st.integers(0, 2**32 - 1))
def test_rho_and_loglikelihood_stay_finite_for_large_rewards(magnitude, seed):
    generator = np.random.default_rng(seed)
    a, b = magnitude * generator.standard_normal((4, 9)), magnitude * generator.standard_normal((5, 9))
    assert np.isfinite(rho_matrix(a, b)).all()
    assert np.isfinite(loglikelihood_matrix(a, b, ap.all_queries(9), beta=10.0)).all()


def test_reward_of_magnitude_1e4_gives_finite_metrics():
    a = np.array([[1e4, -1e4, 0.0], [-1e4, 1e4, 5e3]])
    assert np.isfinite(rho_matrix(a, a)).all()
    ll = loglikelihood_matrix(a, a, ap.all_queries(3), 1.0)
    assert np.isfinite(ll).all()
    assert ll.min() < -1e3  # opposite rankings are maximally unlikely, yet finite


@settings(max_examples=150, deadline=None)
@given(batches=exact.reward_batches())
def test_loglikelihood_matrix_matches_exact_arithmetic_for_any_finite_rewards(batches):
    a, b, queries, beta = batches
    with np.errstate(all="raise", under="ignore"):
        F = loglikelihood_matrix(a, b, queries, beta)
    assert not np.isnan(F).any()
    assert (F <= 0).all()

    def g(scorer, chooser):
        terms, bound = [], 0.0
        for query in queries:
            preferred = int(np.argmax(chooser[query]))  # ties: the first item of the query
            reference, gaps = exact.log_softmax(scorer[query], beta), exact.gaps(scorer[query], beta)
            terms.append(reference[preferred])
            bound += exact.log_tolerance(reference[preferred], gaps, preferred)
        return terms, bound

    for i, x in enumerate(a):
        for j, y in enumerate(b):
            forward, backward = g(x, y), g(y, x)
            total = mpmath.fsum(forward[0] + backward[0])
            if exact.to_float(total) == -np.inf or F[i, j] == -np.inf:
                assert float(total / exact.FLOAT_MAX) < -(1 - 1e-12)
                assert F[i, j] / exact.FLOAT_MAX < -(1 - 1e-12)
            else:
                bound = forward[1] + backward[1] + 4 * exact.EPS * 2 * len(queries) * abs(float(total))
                assert abs(F[i, j] - exact.to_float(total)) <= bound


def test_the_issues_examples_are_finite_and_exact():
    # Were NaN: beta * 1e308 overflows, and inf - inf is NaN.
    second = 1 / (1 + np.exp(-10.0))  # rho of [0, 1] at beta 10 is (1 - second, second); of [1e308, 0], (1, 0)
    assert rho_matrix([[1e308, 0]], [[0, 1]], 10)[0, 0] == pytest.approx(-np.sqrt(2) * second, rel=1e-14)
    assert loglikelihood_matrix([[1e308, 0]], [[1e308, 0]], [[0, 1]], 10)[0, 0] == 0.0
    # The exact value, -10 * 1e308, is beyond the range: -inf, the float64 rounding, not NaN.
    assert loglikelihood_matrix([[1e308, 0]], [[0, 1]], [[0, 1]], 10)[0, 0] == -np.inf


# ------------------------------------------------------------------ other response models (issue 15)
def _loglikelihood_under(model, a, b, queries, beta):
    """``g(x, y) + g(y, x)``, ``g(x, y) = sum_Q log P(y's most likely answer | Q, x)``, answer by answer."""

    def g(scorer, chooser):
        total = 0.0
        for query in queries:
            told = int(np.argmax(reference_probabilities(model, chooser[None, :], query, beta)[:, 0]))
            total += np.log(reference_probabilities(model, scorer[None, :], query, beta)[told, 0])
        return total

    return np.array([[g(x, y) + g(y, x) for y in b] for x in a])


@pytest.mark.parametrize(("model", "k"), [(ap.WeakComparison(0.4), 2), (ap.WeakComparison(4.0), 2), (ap.Ranking(), 3)])
def test_loglikelihood_under_another_model_scores_its_most_likely_answers(rng, model, k):
    a, b = rng.standard_normal((5, 9)), rng.standard_normal((4, 9))
    queries = ap.all_queries(9, k)[:15]
    expected = _loglikelihood_under(model, a, b, queries, 1.5)
    np.testing.assert_allclose(loglikelihood_matrix(a, b, queries, 1.5, model), expected, rtol=1e-10)
    items = rng.standard_normal((9, 3))
    params = rng.standard_normal((60, 3))
    metric = LogLikelihoodAlignment(ap.LinearReward(), items, queries[:4], 1.5, feedback=model)
    factors = metric.factors(params)
    assert factors is not None
    left, right = factors
    np.testing.assert_allclose(left @ right.T + right @ left.T, metric.matrix(params, params), rtol=1e-10, atol=1e-10)


def test_the_loglikelihood_of_rankings_of_two_is_that_of_choices(rng):
    a = rng.standard_normal((6, 8))
    queries = ap.all_queries(8)
    # Choices of two take the margins' path, rankings the general one: equal to their roundings.
    np.testing.assert_allclose(
        loglikelihood_matrix(a, a, queries, 2.0, "ranking"), loglikelihood_matrix(a, a, queries, 2.0), rtol=1e-14
    )


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1e-3, 1.0, 30.0, 1e3]),
    beta=st.sampled_from([0.1, 2.0, 50.0]),
    same=st.booleans(),
)
def test_the_pairs_path_of_loglikelihood_is_the_general_path(seed, scale, beta, same):
    """The margins' sum for choices of two (module doc) equals the one-hot product of every answer's log-probability,
    with ties (repeated items and samples) and agreeing samples, whose small g would show a cancellation."""
    generator = np.random.default_rng(seed)
    a = scale * generator.standard_normal((7, 9))
    a[:, 3] = a[:, 4]  # tied items: the mode is the first of a query
    a[5] = a[2] + 1e-9 * scale  # a sample nearly agreeing with another on every query
    b = a if same else scale * generator.standard_normal((4, 9))
    queries = ap.all_queries(9)
    general = loglikelihood._g(a, b, queries, beta, ap.Choice())
    general = general + (general if same else loglikelihood._g(b, a, queries, beta, ap.Choice())).T
    np.testing.assert_allclose(loglikelihood_matrix(a, b, queries, beta), general, rtol=1e-13, atol=1e-300)


def test_an_infinite_margin_takes_the_general_path():
    # beta * 1e308 is beyond the range: the pair path declines and the general path's -inf handling sums it.
    rewards = np.array([[1e308, 0.0, -1e308], [0.0, 1.0, 2.0]])
    matrix = loglikelihood_matrix(rewards, rewards, ap.all_queries(3), 10.0)
    assert np.isneginf(matrix[0, 1])
    assert np.isneginf(matrix[1, 0])
    assert np.isfinite(matrix[1, 1])
    assert not np.isnan(matrix).any()
