"""Baseline acquisitions: volume removal, max regret and random.

Volume removal (Sadigh et al. 2017) prefers queries whose answer is
uncertain under the current belief; max regret (Wilde et al. 2020, the
paper's Eq. maximum_regret_policy) asks the optimal trajectories of two
plausible rewards that disagree the most; random is the floor.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from alignpref._validation import as_float_array, as_queries
from alignpref.acquisition.base import AcquisitionFunction, QueryContext, check_probabilities, check_weights
from alignpref.errors import InvalidInputError
from alignpref.response import query_log_probabilities, sigmoid

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]
VolumeVariant = Literal["worst_case", "expected"]


def volume_removal(P: Any, weights: Any = None, variant: VolumeVariant = "worst_case") -> FloatArray:
    """Volume of parameter space the answer is expected to remove.

    With ``pbar_a = sum_i weights_i P[n, a, i]``:
    ``"worst_case"`` (Sadigh et al. 2017) is ``min_a (1 - pbar_a)``;
    ``"expected"`` (Biyik et al. 2019) is ``1 - sum_a pbar_a^2``. Both are
    largest when the answer is most uncertain (``pbar`` uniform).

    Args:
        P: ``(N, k, M)`` answer probabilities.
        weights: optional ``(M,)`` sample weights summing to 1.
        variant: ``"worst_case"`` or ``"expected"``.

    Returns:
        ``(N,)`` scores in ``[0, 1 - 1/k]``.
    """
    probabilities = check_probabilities(P)
    w = check_weights(weights, probabilities.shape[2])
    return _volume_removal(probabilities @ w, _check_variant(variant))


def _check_variant(variant: str) -> VolumeVariant:
    if variant not in ("worst_case", "expected"):
        raise InvalidInputError("variant", f"expected 'worst_case' or 'expected', got {variant!r}")
    return variant  # type: ignore[return-value]


def _volume_removal(mean_answer: FloatArray, variant: VolumeVariant) -> FloatArray:
    if variant == "worst_case":
        return (1.0 - mean_answer).min(axis=1)
    return 1.0 - (mean_answer**2).sum(axis=1)


class VolumeRemoval(AcquisitionFunction):
    """Volume removal; ``variant`` as in :func:`volume_removal`."""

    def __init__(self, variant: VolumeVariant = "worst_case") -> None:
        self.variant = _check_variant(variant)
        self.name = f"volume_removal_{variant}" if variant != "worst_case" else "volume_removal"

    def __call__(self, context: QueryContext) -> FloatArray:
        queries, weights = context.queries, context.belief.weights
        scores = np.empty(queries.shape[0])
        if queries.shape[1] == 2:
            for rows, (margins,) in self._pairwise_margin_chunks(context):
                first = np.clip(sigmoid(margins, out=margins) @ weights, 0.0, 1.0)  # rounding: a few ulps outside
                scores[rows] = _volume_removal(np.stack([first, 1.0 - first], axis=1), self.variant)
            return scores
        for rows in self._chunks(*queries.shape, weights.shape[0]):
            P = np.exp(query_log_probabilities(context.item_major_rewards, queries[rows], context.beta))
            scores[rows] = _volume_removal(P @ weights, self.variant)
        return scores


def max_regret(item_rewards: Any, queries: Any, log_density: Any) -> FloatArray:
    """Max-regret log-scores of pairwise candidates (Wilde et al. 2020, difference form).

    For samples ``a, b`` let ``xi^A, xi^B`` be their best items among the items
    connected to each other by candidate queries (the whole pool for all
    pairs; one post for queries within posts). The pair's regret is
    ``R_a(xi^A) - R_a(xi^B) + R_b(xi^B) - R_b(xi^A) >= 0``, weighted by both
    samples' posterior densities in log space:
    ``log p(a) + log p(b) + log regret``. A candidate's score is the largest
    log-score of a sample pair that proposes it, ``-inf`` if none does.

    Args:
        item_rewards: ``(M, n_items)`` rewards of the pool under each sample.
        queries: ``(N, 2)`` candidate pairs.
        log_density: ``(M,)`` unnormalized log posterior density of each sample.

    Returns:
        ``(N,)`` log-scores; the argmax is the paper's max-regret query.
    """
    rewards = as_float_array(item_rewards, "item_rewards", ndim=2, min_size=1)
    checked = as_queries(queries, "queries", n_items=rewards.shape[1])
    if checked.shape[1] != 2:
        raise InvalidInputError("queries", f"max regret is defined for pairwise queries, got k = {checked.shape[1]}")
    density = as_float_array(log_density, "log_density", ndim=1, finite=False)
    if density.shape[0] != rewards.shape[0] or np.isnan(density).any() or np.isposinf(density).any():
        raise InvalidInputError("log_density", f"expected {rewards.shape[0]} values in [-inf, inf), got shape {density.shape}")
    return _max_regret(rewards, checked, density)


def _max_regret(rewards: FloatArray, queries: IndexArray, log_density: FloatArray) -> FloatArray:
    n_items = rewards.shape[1]
    keys = np.sort(queries, axis=1) @ np.array([n_items, 1])
    key_order = np.argsort(keys)
    sorted_keys = keys[key_order]
    scores = np.full(queries.shape[0], -np.inf)
    graph = coo_matrix((np.ones(len(queries)), (queries[:, 0], queries[:, 1])), shape=(n_items, n_items))
    _, component = connected_components(graph, directed=False)
    used = np.unique(queries)
    for label in np.unique(component[used]):
        members = used[component[used] == label]
        favourite = members[np.argmax(rewards[:, members], axis=1)]  # (M,) best item of each sample
        distinct, group_of_sample = np.unique(favourite, return_inverse=True)
        if distinct.shape[0] < 2:
            continue  # every sample agrees on the best item: no regret to ask about
        order = np.argsort(group_of_sample, kind="stable")
        fav = favourite[order]
        best_value = rewards[order, fav]  # R_a(xi^A)
        cross = rewards[order][:, fav]  # cross[a, b] = R_a(xi^B)
        regret = best_value[:, None] - cross + best_value[None, :] - cross.T
        density = log_density[order]
        with np.errstate(divide="ignore"):
            log_score = density[:, None] + density[None, :] + np.log(np.maximum(regret, 0.0))
        starts = np.searchsorted(group_of_sample[order], np.arange(distinct.shape[0]))
        block_max = np.maximum.reduceat(np.maximum.reduceat(log_score, starts, axis=0), starts, axis=1)
        first, second = np.triu_indices(distinct.shape[0], k=1)
        pair_scores = np.maximum(block_max[first, second], block_max[second, first])
        pair_keys = distinct[first] * n_items + distinct[second]
        position = np.minimum(np.searchsorted(sorted_keys, pair_keys), len(sorted_keys) - 1)
        found = sorted_keys[position] == pair_keys
        target = key_order[position[found]]
        scores[target] = np.maximum(scores[target], pair_scores[found])
    return scores


class MaxRegret(AcquisitionFunction):
    """Max regret over the candidate pool (pairwise queries); see :func:`max_regret`.

    When every sample agrees on the best item, all scores are ``-inf`` and the
    learner breaks the tie uniformly at random.
    """

    name = "max_regret"

    def __call__(self, context: QueryContext) -> FloatArray:
        if context.queries.shape[1] != 2:
            raise InvalidInputError("queries", f"max regret is defined for pairwise queries, got k = {context.queries.shape[1]}")
        return _max_regret(context.item_rewards, context.queries, context.belief.log_density)


class RandomAcquisition(AcquisitionFunction):
    """Uniform random scores: the floor every policy should beat."""

    name = "random"

    def __call__(self, context: QueryContext) -> FloatArray:
        return context.rng.random(context.queries.shape[0])
