"""pi^f (expected alignment) against the greedy objective, its pairwise and factored paths, mixed precision."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_arrays import random_context, random_probabilities, random_weights
from response_reference import reference_probabilities

import alignpref as ap
from alignpref.acquisition import ExpectedAlignment, QueryContext, expected_alignment
from alignpref.errors import InvalidInputError
from alignpref.metrics import LogLikelihoodAlignment, RhoAlignment
from alignpref.posterior import Belief


def greedy_objective_slow(P: np.ndarray, F: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The paper's Eq. greedy_objective: reweight the samples by each answer, average f over pairs."""
    scores = np.zeros(P.shape[0])
    for n in range(P.shape[0]):
        for a in range(P.shape[1]):
            answer_probability = float(np.sum(weights * P[n, a]))
            if answer_probability == 0:
                continue
            posterior = weights * P[n, a] / answer_probability
            pair_average = sum(
                posterior[i] * posterior[j] * F[i, j] for i in range(len(weights)) for j in range(len(weights))
            )
            scores[n] += answer_probability * pair_average
    return scores


@pytest.mark.parametrize("k", [2, 3])
@pytest.mark.parametrize("weighted", [False, True])
def test_expected_alignment_equals_the_greedy_objective(rng, k, weighted):
    n_samples = 12
    P = random_probabilities(rng, 15, k, n_samples)
    F = rng.standard_normal((n_samples, n_samples))
    weights = random_weights(rng, n_samples) if weighted else None
    reference = greedy_objective_slow(P, F, np.full(n_samples, 1 / n_samples) if weights is None else weights)
    np.testing.assert_allclose(expected_alignment(P, F, weights), reference, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("weighted", [False, True])
def test_the_pairwise_fast_path_equals_the_general_formula(rng, weighted):
    context, items = random_context(rng, weighted=weighted)
    metric = RhoAlignment(ap.LinearReward(), items)
    acquisition = ExpectedAlignment(metric)
    F = acquisition.alignment_matrix(context)
    P = ap.choice_probabilities(context.item_rewards, context.queries, context.beta)
    np.testing.assert_allclose(
        acquisition(context), expected_alignment(P, F, context.belief.weights), rtol=1e-10, atol=1e-12
    )


def test_pairwise_fast_path_is_accurate_for_nearly_certain_answers(rng):
    context, items = random_context(rng, beta=60.0)
    acquisition = ExpectedAlignment(LogLikelihoodAlignment(ap.LinearReward(), items, ap.all_queries(12)[:20], 60.0))
    F = acquisition.alignment_matrix(context)
    P = ap.choice_probabilities(context.item_rewards, context.queries, context.beta)
    reference = greedy_objective_slow(P, F, context.belief.weights)
    np.testing.assert_allclose(acquisition(context), reference, rtol=1e-9)


def _mixed_and_float64(context, metric):
    mixed, exact = ExpectedAlignment(metric), ExpectedAlignment(metric, precision="float64")
    mixed.mixed_min_samples = 1  # use the float32 product on this small problem
    return mixed(context), exact(context)


@pytest.mark.parametrize("beta", [1.5, 60.0])
@pytest.mark.parametrize("metric_name", ["rho", "loglikelihood"])
def test_mixed_precision_keeps_the_float64_best_candidates(rng, beta, metric_name):
    context, items = random_context(rng, n_items=30, n_samples=300, beta=beta)
    if metric_name == "rho":
        metric = RhoAlignment(ap.LinearReward(), items)
    else:
        metric = LogLikelihoodAlignment(ap.LinearReward(), items, ap.all_queries(30)[::7], beta)
    mixed, exact = _mixed_and_float64(context, metric)
    blocked = ExpectedAlignment(metric)
    blocked.mixed_min_samples, blocked.max_chunk_entries, blocked.product_block_entries = 1, 20 * 600, 50 * 300
    np.testing.assert_allclose(blocked(context), mixed, rtol=1e-6)  # chunks and blocks change only rounding
    assert np.argmax(mixed) == np.argmax(exact)
    best = mixed >= np.sort(mixed)[-1]
    np.testing.assert_allclose(mixed[best], exact[best], rtol=1e-12)
    # The others carry the float32 error, inside the documented bounds: about 4 M 2^-24 max|F - shift| for a
    # dense F, 2 (2M + r) 2^-24 max|F| for f^LL's factored F (rank r = |Qset| k).
    F = ExpectedAlignment(metric).alignment_matrix(context)
    if metric_name == "rho":
        bound = 4 * 300 * 2.0**-24 * (F.max() - F.min()) / 2
    else:
        bound = 2 * (2 * 300 + metric.queries.size + 5) * 2.0**-24 * np.abs(F).max()
    assert np.abs(mixed - exact).max() <= bound
    assert not np.array_equal(mixed, exact)  # the float32 product was used


def test_mixed_precision_rescores_every_candidate_that_might_be_best(rng):
    """Near-ties: candidates scored twice (a duplicated query) must both be rescored and stay tied."""
    context, items = random_context(rng, n_items=20, n_samples=300)
    queries = np.concatenate([context.queries, context.queries[:40]])
    doubled = QueryContext(queries, context.item_rewards, context.belief, context.beta, context.rng)
    mixed, exact = _mixed_and_float64(doubled, RhoAlignment(ap.LinearReward(), items))
    best = np.flatnonzero(mixed == mixed.max())
    assert set(best) == set(np.flatnonzero(np.isclose(exact, exact.max(), rtol=1e-13, atol=0)))


@pytest.mark.parametrize("weighted", [False, True])
def test_the_factored_loglikelihood_path_equals_the_dense_formula(rng, weighted):
    context, items = random_context(rng, n_items=12, n_samples=60, weighted=weighted, beta=3.0)
    metric = LogLikelihoodAlignment(ap.LinearReward(), items, ap.all_queries(12)[::5], 3.0)  # rank 28 < 60 / 2
    acquisition = ExpectedAlignment(metric, precision="float64")
    assert acquisition.alignment_factors(context) is not None
    P = ap.choice_probabilities(context.item_rewards, context.queries, context.beta)
    reference = expected_alignment(P, acquisition.alignment_matrix(context), context.belief.weights)
    np.testing.assert_allclose(acquisition(context), reference, rtol=1e-10)


def test_factors_with_the_wrong_signs_are_rejected(rng):
    context, items = random_context(rng)

    class WrongSigns(RhoAlignment):
        def factors(self, params):
            return np.ones((params.shape[0], 2)), np.ones((params.shape[0], 2))

    with pytest.raises(InvalidInputError) as error:
        ExpectedAlignment(WrongSigns(ap.LinearReward(), items))(context)
    assert error.value.argument == "metric"


def test_expected_alignment_rejects_an_unknown_precision(rng):
    _, items = random_context(rng)
    with pytest.raises(InvalidInputError) as error:
        ExpectedAlignment(RhoAlignment(ap.LinearReward(), items), precision="float16")
    assert error.value.argument == "precision"


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), constant=st.floats(-1e3, 1e3), k=st.integers(2, 4))
def test_a_constant_alignment_scores_that_constant(seed, constant, k):
    generator = np.random.default_rng(seed)
    P = random_probabilities(generator, 8, k, 10)
    np.testing.assert_allclose(expected_alignment(P, np.full((10, 10), constant)), constant, rtol=1e-9, atol=1e-9)


def test_alignments_beyond_the_float64_range_are_a_clear_error_not_nan(rng):
    # f^LL between rewards 1e300 apart at beta 1e10 is about -1e310: -inf in float64, no score to compute.
    items = np.array([[1e300, 0.0], [-1e300, 0.0], [0.0, 1.0]])
    samples = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    belief = Belief(samples, np.full(3, 1 / 3), np.zeros(3))
    context = QueryContext(ap.all_queries(3), samples @ items.T, belief, 1e10, np.random.default_rng(0))
    acquisition = ExpectedAlignment(LogLikelihoodAlignment(ap.LinearReward(), items, [[0, 1]], 1e10))
    with pytest.raises(InvalidInputError, match="beyond the float64 range") as error:
        acquisition(context)
    assert error.value.argument == "metric"
    assert np.isfinite(ExpectedAlignment(RhoAlignment(ap.LinearReward(), items))(context)).all()  # rho is bounded


# ------------------------------------------------------------------ other response models (issue 15)
@pytest.mark.parametrize(
    ("model", "k"), [(ap.WeakComparison(0.5), 2), (ap.WeakComparison(3.0), 2), (ap.Ranking(), 3), (ap.Ranking(), 4)]
)
@pytest.mark.parametrize("metric_name", ["loglikelihood", "rho"])
def test_expected_alignment_equals_the_greedy_objective_over_the_models_answers(rng, model, k, metric_name):
    context, _ = random_context(rng, n_items=7, n_samples=14, k=k, feedback=model)
    target_items = rng.standard_normal((6, 3))
    if metric_name == "loglikelihood":
        metric = LogLikelihoodAlignment(ap.LinearReward(), target_items, ap.all_queries(6, k), 1.5, model)
    else:
        metric = RhoAlignment(ap.LinearReward(), target_items)
    acquisition = ExpectedAlignment(metric, precision="float64")
    F = metric.matrix(context.belief.samples, context.belief.samples)
    P = np.stack(
        [reference_probabilities(model, context.item_rewards, query, context.beta) for query in context.queries]
    )
    reference = greedy_objective_slow(P, F, context.belief.weights)
    np.testing.assert_allclose(acquisition(context), reference, rtol=1e-9, atol=1e-11)
    mixed = ExpectedAlignment(metric)(context)
    assert np.argmax(mixed) == np.argmax(reference)
