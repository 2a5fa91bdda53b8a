"""Baseline acquisitions: volume removal, max regret and random.

Volume removal (Sadigh et al. 2017) prefers queries whose answer is
uncertain under the current belief; max regret (Wilde et al. 2020, the
paper's Eq. maximum_regret_policy) asks the optimal trajectories of two
plausible rewards that disagree the most; random is the floor.
"""

from __future__ import annotations

from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from alignpref._validation import as_float_array, as_queries
from alignpref.acquisition.base import (
    AcquisitionFunction,
    AnswerAcquisition,
    QueryContext,
    check_probabilities,
    check_weights,
)
from alignpref.errors import InvalidInputError
from alignpref.response import Choice, ResponseModel, sigmoid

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
        return cast(FloatArray, (1.0 - mean_answer).min(axis=1))
    return cast(FloatArray, 1.0 - (mean_answer**2).sum(axis=1))


class VolumeRemoval(AnswerAcquisition):
    """Volume removal; ``variant`` as in :func:`volume_removal`."""

    margin_buffers = 0

    def __init__(self, variant: VolumeVariant = "worst_case") -> None:
        self.variant = _check_variant(variant)
        self.name = f"volume_removal_{variant}" if variant != "worst_case" else "volume_removal"

    def _answer_kernel(
        self, probabilities: FloatArray, log_probabilities: FloatArray, weights: FloatArray, state: Any
    ) -> FloatArray:
        return _volume_removal(probabilities @ weights, self.variant)

    def _margin_kernel(
        self, margins: FloatArray, scratch: tuple[FloatArray, ...], weights: FloatArray, state: Any
    ) -> FloatArray:
        first = np.clip(sigmoid(margins, out=margins) @ weights, 0.0, 1.0)  # rounding: a few ulps outside
        return _volume_removal(np.stack([first, 1.0 - first], axis=1), self.variant)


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
        ``(N,)`` log-scores; the argmax is the paper's max-regret query. They
        are finite for any finite rewards: a regret beyond the float64 range
        keeps its (finite) logarithm.
    """
    rewards = as_float_array(item_rewards, "item_rewards", ndim=2, min_size=1)
    checked = as_queries(queries, "queries", n_items=rewards.shape[1])
    if checked.shape[1] != 2:
        raise InvalidInputError("queries", f"max regret is defined for pairwise queries, got k = {checked.shape[1]}")
    density = as_float_array(log_density, "log_density", ndim=1, finite=False)
    if density.shape[0] != rewards.shape[0] or np.isnan(density).any() or np.isposinf(density).any():
        raise InvalidInputError(
            "log_density", f"expected {rewards.shape[0]} values in [-inf, inf), got shape {density.shape}"
        )
    return _max_regret(rewards, checked, density)


def _favourites(rewards: FloatArray, queries: IndexArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Each sample's best item within every group of items that candidates connect.

    Returns:
        ``component (n_items,)`` group label of each item and ``favourite (M, n_groups)``,
        the first item of largest reward of each group under each sample.
    """
    n_items = rewards.shape[1]
    graph = coo_matrix((np.ones(len(queries)), (queries[:, 0], queries[:, 1])), shape=(n_items, n_items))
    _, component = connected_components(graph, directed=False)
    used = np.unique(queries)
    order = used[np.argsort(component[used], kind="stable")]  # items grouped, ascending within a group
    labels = component[order]
    starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    grouped = rewards[:, order]  # (M, n_used)
    best = np.maximum.reduceat(grouped, starts, axis=1)  # (M, n_groups)
    group_of_column = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(order)]))
    positions = np.where(grouped == best[:, group_of_column], np.arange(len(order)), len(order))
    first = np.minimum.reduceat(positions, starts, axis=1)
    dense_label = np.full(n_items, -1, dtype=np.intp)
    dense_label[order] = group_of_column
    return dense_label, order[first]


def _staircase(mask: NDArray[np.bool_], values: FloatArray) -> NDArray[np.bool_]:
    """Entries of each row, in sample order of decreasing density, whose value beats every earlier one.

    The samples that are not on it are dominated (another has at least their
    density and at least their value), so they can never make the best pair.
    """
    candidates = np.where(mask, values, -np.inf)
    previous_best = np.maximum.accumulate(
        np.concatenate([np.full((len(mask), 1), -np.inf), candidates[:, :-1]], axis=1), axis=1
    )
    return mask & (candidates > previous_best)


#: The fixed cost of one group in :func:`_max_regret_by_sample_pairs` (its per-group sorting and
#: searching), in units of the cost of one pair of samples: about 2,300 (measured on an
#: "Intel(R) Xeon(R) Processor", 2 cores, one BLAS thread; ``benchmarks/run.py`` section 7).
_GROUP_COST_IN_SAMPLE_PAIRS = 2300


def _prefers_sample_pairs(n_queries: int, n_groups: int, n_samples: int) -> bool:
    """Whether pairs of samples are cheaper than the staircase for this candidate set.

    Pairs of samples cost ``G (M^2 + c)`` for ``G`` groups (``c`` the fixed cost of a group), the
    staircase about ``N M``, at about the same cost per entry. Both are exact and give the same
    scores bit for bit; their speeds differ by 5 to 100 times either way (``benchmarks/run.py``
    section 7): all pairs of one pool, one group, favour pairs of samples (10 times faster at
    4,950 pairs and M = 500); pairs within posts, many small groups, favour the staircase (100
    times faster for 160 posts of 2-3 comments at M = 500).
    """
    return n_groups * (n_samples**2 + _GROUP_COST_IN_SAMPLE_PAIRS) < n_queries * n_samples


def _max_regret(rewards: FloatArray, queries: IndexArray, log_density: FloatArray) -> FloatArray:
    """Exact max-regret scores by the cheaper of two exact algorithms for this candidate set."""
    component, favourite = _favourites(rewards, queries)
    if _prefers_sample_pairs(queries.shape[0], favourite.shape[1], rewards.shape[0]):
        return _max_regret_by_sample_pairs(rewards, queries, log_density, favourite)
    return _max_regret_by_staircase(rewards, queries, log_density, component, favourite)


def _log_regret(a: FloatArray, b: FloatArray | float, c: FloatArray | float, d: FloatArray) -> FloatArray:
    """``log((a - b) + (c - d))`` for ``a >= b`` and ``c >= d`` (``-inf`` for a regret of 0), never overflowing.

    A regret of rewards beyond a quarter of the float64 range can overflow
    although its logarithm is finite: those entries are summed in quarters
    (exact for values that large) and ``log 4`` is added back. The others keep
    their plain float64 sum, subnormal bits included.
    """
    with np.errstate(over="ignore"):
        regret = (a - b) + (c - d)
    with np.errstate(divide="ignore"):
        log_regret = np.log(np.maximum(regret, 0.0))
    overflow = np.isposinf(regret)
    if overflow.any():
        a, b, c, d = (np.broadcast_to(x, regret.shape)[overflow] for x in (a, b, c, d))
        log_regret[overflow] = np.log((0.25 * a - 0.25 * b) + (0.25 * c - 0.25 * d)) + np.log(4.0)
    return log_regret


def _max_regret_by_sample_pairs(
    rewards: FloatArray, queries: IndexArray, log_density: FloatArray, favourites: NDArray[np.intp]
) -> FloatArray:
    """Every pair of samples, group by group: block maxima over the samples' favourite items."""
    n_items = rewards.shape[1]
    keys = np.sort(queries, axis=1) @ np.array([n_items, 1])
    key_order = np.argsort(keys, kind="stable")
    sorted_keys = keys[key_order]
    scores = np.full(queries.shape[0], -np.inf)
    for favourite in favourites.T:  # (M,) best item of each sample in one group
        distinct, group_of_sample = np.unique(favourite, return_inverse=True)
        if distinct.shape[0] < 2:
            continue  # every sample agrees on the best item: no regret to ask about
        order = np.argsort(group_of_sample, kind="stable")
        fav = favourite[order]
        best_value = rewards[order, fav]  # R_a(xi^A)
        cross = rewards[order][:, fav]  # cross[a, b] = R_a(xi^B)
        log_regret = _log_regret(best_value[:, None], cross, best_value[None, :], cross.T)
        density = log_density[order]
        with np.errstate(over="ignore"):  # log-densities below the range sum to -inf
            log_score = density[:, None] + density[None, :] + log_regret
        starts = np.searchsorted(group_of_sample[order], np.arange(distinct.shape[0]))
        block_max = np.maximum.reduceat(np.maximum.reduceat(log_score, starts, axis=0), starts, axis=1)
        first, second = np.triu_indices(distinct.shape[0], k=1)
        pair_scores = np.maximum(block_max[first, second], block_max[second, first])
        pair_keys = distinct[first] * n_items + distinct[second]
        low = np.searchsorted(sorted_keys, pair_keys, side="left")
        high = np.searchsorted(sorted_keys, pair_keys, side="right")
        # Every candidate row with this key (a candidate may be listed twice).
        counts = high - low
        rows = key_order[
            np.repeat(low, counts) + np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        ]
        np.maximum.at(scores, rows, np.repeat(pair_scores, counts))
    return scores


def _max_regret_by_staircase(
    rewards: FloatArray,
    queries: IndexArray,
    log_density: FloatArray,
    component: NDArray[np.intp],
    favourite: NDArray[np.intp],
    chunk_entries: int = 1 << 20,
) -> FloatArray:
    """Exact max-regret scores without the M x M matrix of sample pairs, in ``O(N M)``.

    For candidate ``(i, j)`` only samples whose favourite (in its group) is ``i``
    or ``j`` take part, and with ``D_a = R_a(i) - R_a(j)`` the regret of a pair
    is ``D_a - D_b`` (``D_a >= 0`` for the ``i`` side, ``D_b <= 0`` for the ``j``
    side). On each side only the samples on the density/regret staircase can
    make the best pair, and those are few.
    """
    by_density = np.argsort(-log_density, kind="stable")
    rewards, favourite, log_density = rewards[by_density], favourite[by_density], log_density[by_density]
    item_major = np.ascontiguousarray(rewards.T)
    favourite_major = np.ascontiguousarray(favourite.T)
    scores = np.full(queries.shape[0], -np.inf)
    rows_per_chunk = max(1, chunk_entries // rewards.shape[0])
    for start in range(0, queries.shape[0], rows_per_chunk):
        block = queries[start : start + rows_per_chunk]
        first, second = block[:, 0], block[:, 1]
        with np.errstate(over="ignore"):
            margin = item_major[first] - item_major[second]  # (n, M): D
        # A candidate whose margins overflow is ranked by quarter margins (exact for rewards that large).
        quarter_rows = cast(NDArray[np.bool_], np.isinf(margin).any(axis=1))
        if quarter_rows.any():
            margin[quarter_rows] = 0.25 * item_major[first[quarter_rows]] - 0.25 * item_major[second[quarter_rows]]
        group_favourite = favourite_major[component[first]]  # (n, M)
        front_first = _staircase(group_favourite == first[:, None], margin)
        front_second = _staircase(group_favourite == second[:, None], -margin)
        rows_a, samples_a = np.nonzero(front_first)
        rows_b, samples_b = np.nonzero(front_second)
        count_b = np.bincount(rows_b, minlength=len(block))
        start_b = np.cumsum(count_b) - count_b
        repeats = count_b[rows_a]
        pair_a = np.repeat(np.arange(len(rows_a)), repeats)
        offset = np.arange(len(pair_a)) - np.repeat(np.cumsum(repeats) - repeats, repeats)
        pair_b = start_b[rows_a[pair_a]] + offset
        rows = rows_a[pair_a]
        side_a, side_b = samples_a[pair_a], samples_b[pair_b]
        # D_a - D_b with D_a >= 0 >= D_b; quartered candidates add log 4 back.
        log_regret = _log_regret(margin[rows, side_a], 0.0, 0.0, margin[rows, side_b])
        log_regret[quarter_rows[rows]] += np.log(4.0)
        with np.errstate(over="ignore"):  # log-densities below the range sum to -inf
            values = log_density[side_a] + log_density[side_b] + log_regret
        block_scores = np.full(len(block), -np.inf)
        np.maximum.at(block_scores, rows, values)
        scores[start : start + len(block)] = block_scores
    return scores


def check_max_regret_feedback(feedback: ResponseModel) -> None:
    """Refuse every response model but :class:`~alignpref.response.Choice`, with an error naming ``feedback``.

    Max regret (Wilde et al. 2020) asks the optimal items of two samples and scores the pair by
    their regret; it is defined for a strict choice between them, and says nothing of what an
    "about equal" or a ranking of more items would be worth.
    """
    if not isinstance(feedback, Choice):
        raise InvalidInputError(
            "feedback", f"max regret is defined for pairwise choices (Choice()), not for answers of {feedback!r}"
        )


class MaxRegret(AcquisitionFunction):
    """Max regret over the candidate pool (pairwise choices); see :func:`max_regret`.

    When every sample agrees on the best item, all scores are ``-inf`` and the
    learner breaks the tie uniformly at random. Any response model but
    :class:`~alignpref.response.Choice` is refused (:func:`check_max_regret_feedback`).
    """

    name = "max_regret"

    def __call__(self, context: QueryContext) -> FloatArray:
        check_max_regret_feedback(context.feedback)
        if context.queries.shape[1] != 2:
            raise InvalidInputError(
                "queries", f"max regret is defined for pairwise queries, got k = {context.queries.shape[1]}"
            )
        return _max_regret(context.item_rewards, context.queries, context.belief.log_density)


class RandomAcquisition(AcquisitionFunction):
    """Uniform random scores: the floor every policy should beat."""

    name = "random"

    def __call__(self, context: QueryContext) -> FloatArray:
        return context.rng.random(int(context.queries.shape[0]))
