"""Batches chosen jointly: the exact joint objectives against brute force, greedy against them, the baselines."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_arrays import random_context, random_probabilities, random_weights

import alignpref as ap
from alignpref.acquisition import (
    ExpectedAlignment,
    MutualInformation,
    QueryContext,
    expected_alignment,
    mutual_information,
)
from alignpref.acquisition.baselines import RandomAcquisition
from alignpref.acquisition.batch import (
    BATCH_STRATEGIES,
    DPPBatch,
    ExhaustiveBatch,
    GreedyBatch,
    MedoidsBatch,
    TopScoresBatch,
    _available,
    batch_objective,
    joint_expected_alignment,
    joint_mutual_information,
    query_distances,
    query_log_probabilities_of,
)
from alignpref.errors import InvalidInputError
from alignpref.metrics import RhoAlignment
from alignpref.metrics.base import AlignmentMetric
from alignpref.posterior import Belief
from alignpref.queries import query_codes


class SquaredDistance(AlignmentMetric):
    """``f(w, w') = -||w - w'||^2``: a metric computed here, independent of the metrics package."""

    name = "squared_distance"

    def matrix(self, params_a: np.ndarray, params_b: np.ndarray) -> np.ndarray:
        return -((params_a[:, None, :] - params_b[None, :, :]) ** 2).sum(axis=2)


def joint_distribution_slow(P: np.ndarray) -> dict[tuple[int, ...], np.ndarray]:
    """Joint answer -> ``(M,)`` probability of that joint answer under each sample, by explicit products."""
    n_queries, k, n_samples = P.shape
    joint = {}
    for answers in itertools.product(range(k), repeat=n_queries):
        joint[answers] = np.array([math.prod(P[j, answers[j], i] for j in range(n_queries)) for i in range(n_samples)])
    return joint


def joint_alignment_slow(P: np.ndarray, F: np.ndarray, weights: np.ndarray) -> float:
    """Expected alignment after the batch: for each joint answer, reweight the samples and average f over pairs."""
    total = 0.0
    for likelihood in joint_distribution_slow(P).values():
        mass = float(np.sum(weights * likelihood))
        if mass == 0:
            continue
        posterior = weights * likelihood / mass
        total += mass * sum(
            posterior[i] * posterior[j] * F[i, j] for i in range(len(weights)) for j in range(len(weights))
        )
    return total


def joint_information_slow(P: np.ndarray, weights: np.ndarray) -> float:
    """``H(joint answer) - E_w H(joint answer | w)``, both entropies taken over the joint distribution itself."""
    joint = joint_distribution_slow(P)
    predictive = np.array([float(np.sum(weights * likelihood)) for likelihood in joint.values()])
    marginal = -sum(p * math.log(p) for p in predictive if p > 0)
    conditional = 0.0
    for i, weight in enumerate(weights):
        conditional -= weight * sum(lik[i] * math.log(lik[i]) for lik in joint.values() if lik[i] > 0)
    return marginal - conditional


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_queries=st.integers(1, 3),
    k=st.integers(2, 3),
    n_samples=st.integers(1, 7),
)
def test_the_joint_objectives_equal_brute_force_enumeration(seed, n_queries, k, n_samples):
    rng = np.random.default_rng(seed)
    P = random_probabilities(rng, n_queries, k, n_samples)
    F = rng.standard_normal((n_samples, n_samples))
    weights = random_weights(rng, n_samples)
    with np.errstate(divide="ignore"):
        logs = np.log(P)
    np.testing.assert_allclose(
        joint_expected_alignment(logs, F, weights), joint_alignment_slow(P, F, weights), rtol=1e-10, atol=1e-12
    )
    np.testing.assert_allclose(
        joint_mutual_information(logs, weights), joint_information_slow(P, weights), rtol=1e-9, atol=1e-12
    )


def test_a_batch_of_one_is_the_single_query_objective(rng):
    P = random_probabilities(rng, 6, 3, 9)
    F = rng.standard_normal((9, 9))
    weights = random_weights(rng, 9)
    logs = np.log(P)
    singles_f = [joint_expected_alignment(logs[n : n + 1], F, weights) for n in range(6)]
    singles_mi = [joint_mutual_information(logs[n : n + 1], weights) for n in range(6)]
    np.testing.assert_allclose(singles_f, expected_alignment(P, F, weights), rtol=1e-12)
    np.testing.assert_allclose(singles_mi, mutual_information(P, weights), rtol=1e-10, atol=1e-14)


def _policies(items: np.ndarray) -> list:
    return [
        MutualInformation(),
        ExpectedAlignment(SquaredDistance()),
        ExpectedAlignment(RhoAlignment(ap.LinearReward(), items)),
    ]


@pytest.mark.parametrize("policy", [0, 1, 2])
@pytest.mark.parametrize("k", [2, 3])
def test_a_greedy_step_scores_each_candidate_by_the_joint_objective(rng, policy, k):
    context, items = random_context(rng, n_items=7, n_samples=30, k=k)
    acquisition = _policies(items)[policy]
    given_queries = context.queries[[0, 5]]
    scores = GreedyBatch().conditional_scores(acquisition, context, given_queries)
    joint = np.array(
        [batch_objective(acquisition, context, np.vstack([given_queries, query[None]])) for query in context.queries]
    )
    if isinstance(acquisition, MutualInformation):  # the chain rule: I(S + c) = I(S) + I(c | answers of S)
        joint -= batch_objective(acquisition, context, given_queries)
    np.testing.assert_allclose(scores, joint, rtol=1e-9, atol=1e-12)


class GenericInformation(MutualInformation):
    """pi^MI through the generic path of greedy (one acquisition call per joint answer)."""


@pytest.mark.parametrize("k", [2, 3])
@pytest.mark.parametrize("sampled", [False, True])
def test_greedy_information_in_one_product_equals_one_call_per_joint_answer(rng, k, sampled):
    context, _ = random_context(rng, n_items=7, n_samples=30, k=k)
    given_queries = context.queries[[0, 3, 8]]
    greedy = GreedyBatch(max_answer_combinations=1 if sampled else 32, n_answer_samples=50)
    fast = greedy.conditional_scores(MutualInformation(), replace(context, rng=np.random.default_rng(1)), given_queries)
    generic = greedy.conditional_scores(
        GenericInformation(), replace(context, rng=np.random.default_rng(1)), given_queries
    )
    np.testing.assert_allclose(fast, generic, rtol=1e-9, atol=1e-13)


def test_sampled_joint_answers_estimate_the_exact_mixture(rng):
    context, _ = random_context(rng, n_items=8, n_samples=30)
    acquisition = ExpectedAlignment(SquaredDistance())
    given_queries = context.queries[[1, 9, 20]]
    exact = GreedyBatch().conditional_scores(acquisition, context, given_queries)
    # The spread of the conditional scores over the 8 joint answers, for each candidate (its standard deviation).
    logs = query_log_probabilities_of(context, given_queries)
    conditional, masses = [], []
    for answers in itertools.product(range(2), repeat=3):
        likelihood = np.exp(sum(logs[j, answers[j]] for j in range(3)))
        mass = float(context.belief.weights @ likelihood)
        posterior = context.belief.weights * likelihood / mass
        belief = Belief(context.belief.samples, posterior, context.belief.log_density)
        conditional.append(acquisition(replace(context, belief=belief)))
        masses.append(mass)
    conditional, masses = np.array(conditional), np.array(masses)
    np.testing.assert_allclose(masses @ conditional, exact, rtol=1e-10)
    spread = np.sqrt(masses @ (conditional - exact) ** 2)
    n_draws = 4000
    sampled = GreedyBatch(max_answer_combinations=1, n_answer_samples=n_draws).conditional_scores(
        acquisition, context, given_queries
    )
    assert not np.allclose(sampled, exact, rtol=1e-12, atol=0)  # it did sample
    assert np.all(np.abs(sampled - exact) <= 5 * spread / math.sqrt(n_draws) + 1e-12)


@pytest.mark.parametrize("policy", [0, 1, 2])
def test_greedy_against_the_exhaustive_optimum_on_small_problems(policy):
    gains = []
    for seed in range(6):
        context, items = random_context(np.random.default_rng(seed), n_items=6, n_samples=25, beta=3.0)
        acquisition = _policies(items)[policy]
        pending = np.empty((0, 2), dtype=np.intp)
        best = ExhaustiveBatch().select(acquisition, context, 3, pending)
        greedy = GreedyBatch().select(acquisition, context, 3, pending)
        optimum = batch_objective(acquisition, context, context.queries[best])
        reached = batch_objective(acquisition, context, context.queries[greedy])
        weights = context.belief.weights
        slow = joint_information_slow if isinstance(acquisition, MutualInformation) else None
        # The exhaustive batch is the best of every subset, each scored by the slow reference.
        brute = max(
            slow(np.exp(query_log_probabilities_of(context, context.queries[list(subset)])), weights)
            if slow is not None
            else joint_alignment_slow(
                np.exp(query_log_probabilities_of(context, context.queries[list(subset)])),
                acquisition.alignment_matrix(context),
                weights,
            )
            for subset in itertools.combinations(range(context.queries.shape[0]), 3)
        )
        np.testing.assert_allclose(optimum, brute, rtol=1e-9)
        # Gains over asking nothing: J = 0 for MI, the current expected alignment v^T F v for pi^f.
        now = 0.0 if slow is not None else float(weights @ acquisition.alignment_matrix(context) @ weights)
        gains.append((reached - now) / (optimum - now))
    assert max(gains) <= 1 + 1e-12
    if policy == 0:  # MI of answers independent given w is monotone submodular: greedy is within 1 - 1/e
        assert min(gains) >= 1 - 1 / math.e
    else:  # pi^f has no such guarantee; greedy still gains (docs/batch.md gives the measured ratios)
        assert min(gains) > 0


def test_the_joint_objective_needs_mi_or_pi_f(rng):
    context, _ = random_context(rng)
    with pytest.raises(InvalidInputError, match="acquisition"):
        batch_objective(RandomAcquisition(), context, context.queries[:2])


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    strategy=st.sampled_from(sorted(BATCH_STRATEGIES)),
    n=st.integers(1, 5),
    n_pending=st.integers(0, 3),
)
def test_every_strategy_returns_distinct_queries_none_pending(seed, strategy, n, n_pending):
    rng = np.random.default_rng(seed)
    context, _ = random_context(rng, n_items=6 if strategy == "exhaustive" else 9, n_samples=20)
    pending = context.queries[rng.choice(context.queries.shape[0], n_pending, replace=False)]
    chosen = BATCH_STRATEGIES[strategy]().select(MutualInformation(), context, n, pending)
    assert chosen.shape == (n,)
    keys = [tuple(sorted(q)) for q in context.queries[chosen].tolist()]
    assert len(set(keys)) == n
    assert not set(keys) & {tuple(sorted(q)) for q in pending.tolist()}


def test_a_reversed_pair_is_the_same_question(rng):
    context, _ = random_context(rng, n_items=5)
    queries = np.array([[0, 1], [1, 0], [2, 3]])
    distances = query_distances(context, queries)
    assert distances[0, 1] == pytest.approx(0.0, abs=1e-6)  # the square root of a rounding of the squared distance
    assert distances[0, 2] > 1e-3
    with_reverse = replace(context, queries=queries)
    for strategy in BATCH_STRATEGIES.values():
        if strategy is ExhaustiveBatch:
            continue
        chosen = strategy().select(MutualInformation(), with_reverse, 2, np.empty((0, 2), dtype=np.intp))
        assert sorted(chosen.tolist()) in ([0, 2], [1, 2])


def test_dpp_and_medoids_skip_a_twin_that_top_scores_takes(rng):
    items = rng.standard_normal((8, 3)) * 0.3
    items[0], items[1] = (3.0, 0.0, 0.0), (-3.0, 0.0, 0.0)
    items[7] = items[0]  # item 7 is item 0 again: (0, 1) and (7, 1) are the same question, the most informative
    samples = ap.UnitSpherePrior(3).sample(40, rng)
    belief = Belief(samples, np.full(40, 1 / 40), np.zeros(40))
    context = QueryContext(ap.all_queries(8), samples @ items.T, belief, 1.5, np.random.default_rng(0))
    twins = {int(np.flatnonzero((context.queries == pair).all(axis=1))[0]) for pair in ([0, 1], [1, 7])}
    pending = np.empty((0, 2), dtype=np.intp)
    assert set(TopScoresBatch().select(MutualInformation(), context, 2, pending).tolist()) == twins
    # DPP starts from the best quality, then takes the largest gain in log det: never the twin (similarity 1).
    assert len(set(DPPBatch().select(MutualInformation(), context, 2, pending).tolist()) & twins) == 1
    # Medoids start from the best and move to the clusters' centres: one twin at most.
    assert len(set(MedoidsBatch().select(MutualInformation(), context, 2, pending).tolist()) & twins) <= 1


def test_bad_batch_requests_are_named(rng):
    context, _ = random_context(rng, n_items=4)
    pending = np.empty((0, 2), dtype=np.intp)
    with pytest.raises(InvalidInputError, match="only 6 candidates"):
        GreedyBatch().select(MutualInformation(), context, 7, pending)
    with pytest.raises(InvalidInputError, match="max_batches"):
        ExhaustiveBatch(max_batches=3).select(MutualInformation(), context, 2, pending)
    with pytest.raises(InvalidInputError, match="max_answer_combinations"):
        GreedyBatch(max_answer_combinations=0)


def _available_by_loop(queries: np.ndarray, pending: np.ndarray) -> np.ndarray:
    """The slow reference: a candidate is available unless pending or an earlier candidate's repeat (any order)."""
    seen = {tuple(sorted(int(i) for i in row)) for row in pending}
    available = np.ones(queries.shape[0], dtype=bool)
    for row, query in enumerate(queries):
        key = tuple(sorted(int(i) for i in query))
        available[row] = key not in seen
        seen.add(key)
    return available


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 3).flatmap(
        lambda k: st.tuples(
            st.lists(st.lists(st.integers(0, 5), min_size=k, max_size=k), min_size=1, max_size=25),
            st.lists(st.lists(st.integers(0, 5), min_size=k, max_size=k), max_size=6),
        ).map(lambda lists: (k, *lists))
    )
)
def test_available_candidates_are_the_distinct_ones_not_pending_in_any_order(drawn) -> None:  # type: ignore[no-untyped-def]
    k, queries, pending = drawn
    candidates = np.array(queries, dtype=np.intp)
    out = np.array(pending, dtype=np.intp).reshape(len(pending), k)
    context = replace(random_context(np.random.default_rng(0), n_items=6, k=k)[0], queries=candidates)
    np.testing.assert_array_equal(_available(context, out), _available_by_loop(candidates, out))


def test_available_candidates_of_item_indices_beyond_one_code_are_found_row_by_row() -> None:
    """Rows whose base-n codes would pass 62 bits (3 items of indices near 2^21) take the row-wise path."""
    big = 3_000_000
    candidates = np.array([[big, 1, 2], [2, big, 1], [5, 6, big], [7, 8, 9], [9, 8, 7]], dtype=np.intp)
    pending = np.array([[9, 7, 8]], dtype=np.intp)
    context = replace(random_context(np.random.default_rng(0), n_items=6, k=3)[0], queries=candidates)
    assert query_codes(np.sort(candidates, axis=1), big + 1) is None
    np.testing.assert_array_equal(_available(context, pending), _available_by_loop(candidates, pending))
    np.testing.assert_array_equal(_available(context, pending), [True, False, True, False, False])


@pytest.mark.parametrize("chunk_entries", [None, 4 * 60])
def test_kept_candidate_answers_give_the_scores_of_the_uncached_path_to_the_last_bit(
    monkeypatch, chunk_entries
) -> None:
    """pi^MI's greedy steps reuse the candidates' answer terms while the samples stay: same scores, same batches
    (the kept terms computed in chunks of 4 candidates on two worker threads too)."""
    import alignpref.acquisition.batch as batch

    if chunk_entries is not None:
        monkeypatch.setattr(batch, "DEFAULT_CHUNK_ENTRIES", chunk_entries)
        monkeypatch.setattr(batch, "default_threads", lambda requested: 2)
    rng = np.random.default_rng(5)
    contexts = [random_context(rng, n_items=9, n_samples=60)[0] for _ in range(2)]  # two sample sets, alternating
    pending = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [1, 8], [0, 2]], dtype=np.intp)  # 2^6 > 32: drawn answers

    def run() -> list[np.ndarray]:
        out = []
        for context in (*contexts, *contexts):
            for out_now in (pending[:2], pending):
                fresh = replace(context, rng=np.random.default_rng(1))
                out.append(GreedyBatch().conditional_scores(MutualInformation(), fresh, out_now))
            fresh = replace(context, rng=np.random.default_rng(2))
            out.append(GreedyBatch().select(MutualInformation(), fresh, 3, pending[:1]).astype(float))
        return out

    kept = run()
    monkeypatch.setattr(batch, "MAX_KEPT_ANSWER_ENTRIES", 0)  # nothing kept: every step computes its terms
    for with_cache, without in zip(kept, run(), strict=True):
        np.testing.assert_array_equal(with_cache, without)
