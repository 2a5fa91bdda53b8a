"""Acquisition functions against slow reference computations and exact identities."""

from __future__ import annotations

from fractions import Fraction

import exact_reference as exact
import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_arrays import random_probabilities, random_weights

import alignpref as ap
from alignpref.acquisition import (
    ExpectedAlignment,
    MaxRegret,
    MutualInformation,
    QueryContext,
    RandomAcquisition,
    VolumeRemoval,
    expected_alignment,
    max_regret,
    mutual_information,
    volume_removal,
)
from alignpref.acquisition.baselines import _favourites, _max_regret_by_sample_pairs, _max_regret_by_staircase
from alignpref.errors import InvalidInputError
from alignpref.metrics import LogLikelihoodAlignment, RhoAlignment
from alignpref.metrics.base import AlignmentMetric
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


def _context(rng, n_items=12, n_samples=40, k=2, weighted=True, beta=1.5):
    samples = ap.UnitSpherePrior(3).sample(n_samples, rng)
    items = rng.standard_normal((n_items, 3)) * 2
    weights = random_weights(rng, n_samples) if weighted else np.full(n_samples, 1 / n_samples)
    belief = Belief(samples, weights, rng.standard_normal(n_samples))
    context = QueryContext(ap.all_queries(n_items, k), samples @ items.T, belief, beta, np.random.default_rng(0))
    return context, items


@pytest.mark.parametrize("weighted", [False, True])
def test_the_pairwise_fast_path_equals_the_general_formula(rng, weighted):
    context, items = _context(rng, weighted=weighted)
    metric = RhoAlignment(ap.LinearReward(), items)
    acquisition = ExpectedAlignment(metric)
    F = acquisition.alignment_matrix(context)
    P = ap.choice_probabilities(context.item_rewards, context.queries, context.beta)
    np.testing.assert_allclose(
        acquisition(context), expected_alignment(P, F, context.belief.weights), rtol=1e-10, atol=1e-12
    )


def test_pairwise_fast_path_is_accurate_for_nearly_certain_answers(rng):
    context, items = _context(rng, beta=60.0)
    acquisition = ExpectedAlignment(LogLikelihoodAlignment(ap.LinearReward(), items, ap.all_queries(12)[:20], 60.0))
    F = acquisition.alignment_matrix(context)
    P = ap.choice_probabilities(context.item_rewards, context.queries, context.beta)
    reference = greedy_objective_slow(P, F, context.belief.weights)
    np.testing.assert_allclose(acquisition(context), reference, rtol=1e-9)


def test_chunking_does_not_change_scores(rng):
    context, items = _context(rng)
    whole = ExpectedAlignment(RhoAlignment(ap.LinearReward(), items))
    chunked = ExpectedAlignment(RhoAlignment(ap.LinearReward(), items))
    chunked.max_chunk_entries = 100  # one query per chunk
    np.testing.assert_allclose(chunked(context), whole(context), rtol=1e-13)
    chunked.max_chunk_entries, chunked.product_block_entries = 3 * 80, 7 * 40  # 3 queries a chunk, 2 chunks a block
    np.testing.assert_allclose(chunked(context), whole(context), rtol=1e-13)
    mi_whole, mi_chunked = MutualInformation(), MutualInformation()
    mi_chunked.max_chunk_entries = 100
    np.testing.assert_allclose(mi_chunked(context), mi_whole(context), rtol=1e-13)


@pytest.mark.parametrize("beta", [1.5, 80.0])
def test_pairwise_mutual_information_and_volume_removal_equal_their_definitions(rng, beta):
    context, _ = _context(rng, beta=beta)
    P = ap.choice_probabilities(context.item_rewards, context.queries, context.beta)
    weights = context.belief.weights
    np.testing.assert_allclose(MutualInformation()(context), mutual_information(P, weights), rtol=1e-10, atol=1e-15)
    for variant in ("worst_case", "expected"):
        reference = volume_removal(P, weights, variant)
        np.testing.assert_allclose(VolumeRemoval(variant)(context), reference, rtol=1e-12, atol=1e-15)


def test_certain_answers_with_weights_summing_above_one_give_finite_scores(rng):
    """SMC weights sum to 1 within a few ulps; with certain answers the mean answer can round above 1."""
    items = rng.standard_normal((12, 3))
    samples = np.tile([1.0, 0.0, 0.0], (40, 1))  # every sample certain of every answer at beta = 1e4
    weights = np.full(40, 1 / 40)
    weights[0] += 4e-16
    assert np.ones(40) @ weights > 1.0
    belief = Belief(samples, weights, np.zeros(40))
    heavy = QueryContext(ap.all_queries(12), samples @ items.T, belief, 1e4, np.random.default_rng(0))
    for acquisition in (MutualInformation(), VolumeRemoval(), ExpectedAlignment(RhoAlignment(ap.LinearReward(), items))):
        scores = acquisition(heavy)
        assert np.isfinite(scores).all(), acquisition.name


def _mixed_and_float64(context, metric):
    mixed, exact = ExpectedAlignment(metric), ExpectedAlignment(metric, precision="float64")
    mixed.mixed_min_samples = 1  # use the float32 product on this small problem
    return mixed(context), exact(context)


@pytest.mark.parametrize("beta", [1.5, 60.0])
@pytest.mark.parametrize("metric_name", ["rho", "loglikelihood"])
def test_mixed_precision_keeps_the_float64_best_candidates(rng, beta, metric_name):
    context, items = _context(rng, n_items=30, n_samples=300, beta=beta)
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
    context, items = _context(rng, n_items=20, n_samples=300)
    queries = np.concatenate([context.queries, context.queries[:40]])
    doubled = QueryContext(queries, context.item_rewards, context.belief, context.beta, context.rng)
    mixed, exact = _mixed_and_float64(doubled, RhoAlignment(ap.LinearReward(), items))
    best = np.flatnonzero(mixed == mixed.max())
    assert set(best) == set(np.flatnonzero(np.isclose(exact, exact.max(), rtol=1e-13, atol=0)))


@pytest.mark.parametrize("weighted", [False, True])
def test_the_factored_loglikelihood_path_equals_the_dense_formula(rng, weighted):
    context, items = _context(rng, n_items=12, n_samples=60, weighted=weighted, beta=3.0)
    metric = LogLikelihoodAlignment(ap.LinearReward(), items, ap.all_queries(12)[::5], 3.0)  # rank 28 < 60 / 2
    acquisition = ExpectedAlignment(metric, precision="float64")
    assert acquisition.alignment_factors(context) is not None
    P = ap.choice_probabilities(context.item_rewards, context.queries, context.beta)
    reference = expected_alignment(P, acquisition.alignment_matrix(context), context.belief.weights)
    np.testing.assert_allclose(acquisition(context), reference, rtol=1e-10)


def test_factors_with_the_wrong_signs_are_rejected(rng):
    context, items = _context(rng)

    class WrongSigns(RhoAlignment):
        def factors(self, params):
            return np.ones((params.shape[0], 2)), np.ones((params.shape[0], 2))

    with pytest.raises(InvalidInputError) as error:
        ExpectedAlignment(WrongSigns(ap.LinearReward(), items))(context)
    assert error.value.argument == "metric"


def test_expected_alignment_rejects_an_unknown_precision(rng):
    _, items = _context(rng)
    with pytest.raises(InvalidInputError) as error:
        ExpectedAlignment(RhoAlignment(ap.LinearReward(), items), precision="float16")
    assert error.value.argument == "precision"


def test_generalized_objective_with_log_posterior_is_mutual_information(rng):
    """Remark 1: f(R_w, .) = log P(w | D_k) turns pi^f into pi^MI (same ranking, constant offset)."""
    n_hypotheses, k = 9, 2
    P = random_probabilities(rng, 30, k, n_hypotheses)
    prior = random_weights(rng, n_hypotheses)  # exact posterior after D_{k-1} on a finite set
    scores = np.zeros(P.shape[0])
    for n in range(P.shape[0]):
        for a in range(k):
            joint = prior * P[n, a]
            log_posterior_after = np.log(joint / joint.sum())  # log P(w | D_k), which depends on the answer
            F = np.repeat(log_posterior_after[:, None], n_hypotheses, axis=1)  # f(R_{w_i}, R_{w_j}) = log P(w_i | D_k)
            x = prior * P[n, a]  # Eq. final_objective, term of answer a
            scores[n] += (x @ F @ x) / x.sum()
    mi = mutual_information(P, prior)
    prior_entropy = -np.sum(prior * np.log(prior))
    np.testing.assert_allclose(scores, mi - prior_entropy, atol=1e-12)
    np.testing.assert_array_equal(np.argsort(scores, kind="stable"), np.argsort(mi, kind="stable"))


def test_mutual_information_equals_brute_force_entropies(rng):
    P = random_probabilities(rng, 20, 3, 15)
    weights = random_weights(rng, 15)
    reference = np.empty(20)
    for n in range(20):
        joint = P[n] * weights[None, :]  # (k, M): P(answer, w)
        marginal_answer = joint.sum(axis=1)
        reference[n] = sum(
            joint[a, i] * np.log(joint[a, i] / (marginal_answer[a] * weights[i]))
            for a in range(3)
            for i in range(15)
            if joint[a, i] > 0
        )
    np.testing.assert_allclose(mutual_information(P, weights), reference, rtol=1e-10, atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(2, 4), n_samples=st.integers(1, 30))
def test_mutual_information_lies_between_zero_and_log_k(seed, k, n_samples):
    P = random_probabilities(np.random.default_rng(seed), 10, k, n_samples)
    mi = mutual_information(P)
    assert (mi >= 0).all() and (mi <= np.log(k) + 1e-12).all()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), constant=st.floats(-1e3, 1e3), k=st.integers(2, 4))
def test_a_constant_alignment_scores_that_constant(seed, constant, k):
    generator = np.random.default_rng(seed)
    P = random_probabilities(generator, 8, k, 10)
    np.testing.assert_allclose(expected_alignment(P, np.full((10, 10), constant)), constant, rtol=1e-9, atol=1e-9)


def test_an_uninformative_query_has_zero_information(rng):
    P = np.full((1, 2, 25), 0.5)
    assert mutual_information(P)[0] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize(
    "acquisition",
    [
        MutualInformation(),
        VolumeRemoval(),
        VolumeRemoval("expected"),
        MaxRegret(),
        "rho",
        "loglikelihood",
    ],
    ids=lambda a: a if isinstance(a, str) else a.name,
)
def test_scores_do_not_depend_on_the_order_of_items_in_a_query(rng, acquisition):
    context, items = _context(rng)
    if acquisition == "rho":
        acquisition = ExpectedAlignment(RhoAlignment(ap.LinearReward(), items))
    elif acquisition == "loglikelihood":
        acquisition = ExpectedAlignment(LogLikelihoodAlignment(ap.LinearReward(), items, ap.all_queries(12)[::3], 1.5))
    flipped = QueryContext(
        context.queries[:, ::-1].copy(), context.item_rewards, context.belief, context.beta, context.rng
    )
    np.testing.assert_allclose(acquisition(flipped), acquisition(context), rtol=1e-12, atol=1e-12)


def test_scores_of_triples_do_not_depend_on_item_order(rng):
    context, items = _context(rng, n_items=7, k=3)
    permuted = QueryContext(
        context.queries[:, [2, 0, 1]].copy(), context.item_rewards, context.belief, context.beta, context.rng
    )
    for acquisition in (
        MutualInformation(),
        VolumeRemoval(),
        ExpectedAlignment(RhoAlignment(ap.LinearReward(), items)),
    ):
        np.testing.assert_allclose(acquisition(permuted), acquisition(context), rtol=1e-12, atol=1e-12)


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
    context, _ = _context(rng)
    first = RandomAcquisition()(
        QueryContext(context.queries, context.item_rewards, context.belief, 1.0, np.random.default_rng(5))
    )
    second = RandomAcquisition()(
        QueryContext(context.queries, context.item_rewards, context.belief, 1.0, np.random.default_rng(5))
    )
    np.testing.assert_array_equal(first, second)
    assert 0.4 < first.mean() < 0.6


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: mutual_information(np.ones((3, 2))), "P"),
        (lambda: mutual_information(np.full((3, 1, 4), 1.0)), "P"),
        (lambda: mutual_information(np.empty((0, 2, 4))), "P"),
        (lambda: mutual_information(np.full((3, 2, 4), 0.7)), "P"),
        (lambda: mutual_information(np.full((3, 2, 4), np.nan)), "P"),
        (lambda: mutual_information(np.full((3, 2, 4), 0.5), weights=np.ones(3) / 3), "weights"),
        (lambda: mutual_information(np.full((3, 2, 4), 0.5), weights=np.ones(4)), "weights"),
        (lambda: mutual_information(np.full((3, 2, 4), 0.5), weights=np.array([2.0, -1.0, 0.0, 0.0])), "weights"),
        (lambda: expected_alignment(np.full((3, 2, 4), 0.5), np.ones((3, 3))), "F"),
        (lambda: expected_alignment(np.full((3, 2, 4), 0.5), np.full((4, 4), np.inf)), "F"),
        (lambda: volume_removal(np.full((3, 2, 4), 0.5), variant="largest"), "variant"),
        (lambda: max_regret(np.ones((2, 4)), [[0, 1, 2]], np.zeros(2)), "queries"),
        (lambda: max_regret(np.ones((2, 4)), [[0, 1]], np.zeros(3)), "log_density"),
        (lambda: max_regret(np.ones((2, 4)), [[0, 9]], np.zeros(2)), "queries"),
    ],
)
def test_bad_input_is_named(call, argument):
    with pytest.raises(InvalidInputError) as error:
        call()
    assert error.value.argument == argument


# ------------------------------------------------------------ any magnitude (issue 11, item 9)
class FixedAlignment(AlignmentMetric):
    """A metric whose matrix among the current samples is a given ``F``."""

    name = "fixed"

    def __init__(self, F: np.ndarray) -> None:
        self.F = F

    def matrix(self, params_a, params_b):
        return self.F[: len(params_a), : len(params_b)]


@st.composite
def extreme_problems(draw):
    """Rewards of every magnitude, all queries of k items over them, sample weights and a beta up to 1e10."""
    k = draw(st.integers(2, 3))
    n_items = draw(st.integers(k, 4))
    n_samples = draw(st.integers(1, 4))
    rewards = exact.rows(draw, n_samples, n_items)
    raw = np.array(draw(st.lists(st.floats(0.05, 1.0), min_size=n_samples, max_size=n_samples)))
    return rewards, ap.all_queries(n_items, k), raw / raw.sum(), draw(exact.betas)


def _exact_probabilities(rewards, queries, beta):
    """``P[n][a][i]`` as mpmath numbers."""
    per_sample = [[exact.softmax(row[query], beta) for query in queries] for row in rewards]
    n_samples, k = len(rewards), queries.shape[1]
    return [[[per_sample[i][n][a] for i in range(n_samples)] for a in range(k)] for n in range(len(queries))]


def _context_of(rewards, queries, weights, beta):
    belief = Belief(np.arange(len(rewards), dtype=float)[:, None], weights, np.zeros(len(rewards)))
    return QueryContext(queries, rewards, belief, beta, np.random.default_rng(0))


def _entropy(probabilities):
    return -mpmath.fsum(p * mpmath.log(p) for p in probabilities if p > 0)


@settings(max_examples=150, deadline=None)
@given(problem=extreme_problems())
def test_acquisitions_match_exact_arithmetic_for_any_finite_rewards(problem):
    rewards, queries, weights, beta = problem
    context = _context_of(rewards, queries, weights, beta)
    exact_w = [mpmath.mpf(float(w)) for w in weights]
    F = -np.random.default_rng(len(rewards)).random((len(rewards), len(rewards)))
    F = (F + F.T) / 2
    with np.errstate(all="raise", under="ignore"):
        scores = {
            "mi": MutualInformation()(context),
            "worst_case": VolumeRemoval()(context),
            "expected": VolumeRemoval("expected")(context),
            "alignment": ExpectedAlignment(FixedAlignment(F), precision="float64")(context),
        }
        P = ap.choice_probabilities(rewards, queries, beta)  # the float64 definitions, for the public functions
        definitions = {
            "mi": mutual_information(P, weights),
            "worst_case": volume_removal(P, weights),
            "expected": volume_removal(P, weights, "expected"),
            "alignment": expected_alignment(P, F, weights),
        }
    references = {name: [] for name in scores}
    for answers in _exact_probabilities(rewards, queries, beta):
        mean_answer = [mpmath.fsum(w * p for w, p in zip(exact_w, answer, strict=True)) for answer in answers]
        conditional = mpmath.fsum(
            exact_w[i] * _entropy([answer[i] for answer in answers]) for i in range(len(rewards))
        )
        references["mi"].append(float(_entropy(mean_answer) - conditional))
        references["worst_case"].append(float(min(1 - p for p in mean_answer)))
        references["expected"].append(float(1 - mpmath.fsum(p**2 for p in mean_answer)))
        total = 0
        for answer, probability in zip(answers, mean_answer, strict=True):
            if probability > 0:
                x = [w * p for w, p in zip(exact_w, answer, strict=True)]
                quadratic = mpmath.fsum(x[i] * F[i, j] * x[j] for i in range(len(x)) for j in range(len(x)))
                total += quadratic / probability
        references["alignment"].append(float(total))
    for name, values in scores.items():
        assert np.isfinite(values).all(), name
        np.testing.assert_allclose(values, references[name], rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(values, definitions[name], rtol=0, atol=1e-12, err_msg=name)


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
                    mpmath.mpf(log_density[a]) + mpmath.mpf(log_density[b])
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
    assert not np.isnan(scores).any() and not np.isposinf(scores).any()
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
