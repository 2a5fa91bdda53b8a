"""The log-likelihood alignment ``f^LL`` (the paper's pi^LL metric), under any response model.

``g(w, w') = sum_{Q in Qset} log P(q = argmax_{xi in Q} R_{w'}(xi) | Q, R_w)`` and
``f^LL(w, w') = g(w, w') + g(w', w)``, with ``Qset`` a query set from the
*target* (deployment) domain. Under a response model with other answers, the answer ``w'``
gives is the mode of its answer distribution, ``q = argmax_a P(a | Q, R_{w'})``
(:meth:`~alignpref.response.ResponseModel.mode`): for a choice that is the paper's
``argmax_{xi in Q} R_{w'}(xi)`` (for any beta), for a ranking the items sorted by ``R_{w'}``,
for a weak comparison the preferred item or "about equal". For whole batches, ``g`` is one
matrix product: the log-probabilities ``(Ma, |Qset| A)`` of every answer under ``a`` times the
one-hot ``(|Qset| A, Mb)`` of the answers ``b`` gives (``A`` answers per query, ``k`` for choices).

For choices between two items (the common case, :meth:`~alignpref.response.ResponseModel.has_margins`)
the same sum is taken from the margins ``m = beta (R(q_0) - R(q_1))`` alone: with
``a = log(1 + exp(-|m|))``, the scorer's preferred item has log-probability ``-a`` and the other
``-a - |m|``, so ``g = -sum_Q a - L^T O`` with ``L (2|Qset|, Ma)`` the ``|m|`` the scorer loses where the
chooser picks its second, then its first item, and ``O (2|Qset|, Mb)`` those picks' one-hot. Every term of
the product is ``>= 0``: no cancellation, the accuracy of the general path, with less elementwise work
and item-major gathers (see docs/performance-log.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array, as_queries, positive_scalar
from alignpref.errors import InvalidInputError
from alignpref.metrics.base import AlignmentMetric
from alignpref.response import FeedbackSpec, ResponseModel, pairwise_margins, response_model
from alignpref.rewards import RewardFamily

FloatArray = NDArray[np.float64]

#: Entries of the per-chunk (samples x query answers) blocks: bounds memory for large query sets.
_BLOCK_ENTRIES = 4_000_000


def loglikelihood_matrix(
    rewards_a: Any, rewards_b: Any, queries: Any, beta: float, feedback: FeedbackSpec = "choice"
) -> FloatArray:
    """``f^LL`` between two batches of rewards on the target items.

    Args:
        rewards_a: ``(Ma, n_items)`` rewards of the target items under batch a.
        rewards_b: ``(Mb, n_items)`` rewards of the same items under batch b.
        queries: ``(n_queries, k)`` target query set, indices into the items.
        beta: rationality coefficient of the response model.
        feedback: the response model the target queries are answered under (default choices).

    Returns:
        ``(Ma, Mb)``: ``F[i, j] = g(a_i, b_j) + g(b_j, a_i)`` (<= 0; ties in the
        preferred answer go to the first item of the query).
    """
    a = as_float_array(rewards_a, "rewards_a", ndim=2, min_size=1)
    b = as_float_array(rewards_b, "rewards_b", ndim=2, min_size=1)
    if a.shape[1] != b.shape[1]:
        raise InvalidInputError("rewards_b", f"expected {a.shape[1]} items like rewards_a, got {b.shape[1]}")
    checked = as_queries(queries, "queries", n_items=a.shape[1])
    beta = positive_scalar(beta, "beta")
    model = response_model(feedback)
    model.check_k(checked.shape[1], "queries")
    return _loglikelihood_matrix(a, b, checked, beta, model)


def _loglikelihood_matrix(
    a: FloatArray, b: FloatArray, queries: NDArray[np.intp], beta: float, feedback: ResponseModel
) -> FloatArray:
    n_queries, k = queries.shape
    chunk = max(1, _BLOCK_ENTRIES // (max(a.shape[0], b.shape[0]) * feedback.n_answers(k)))
    total = np.zeros((a.shape[0], b.shape[0]))
    pairs = feedback.has_margins(k)
    a_major = np.ascontiguousarray(a.T) if pairs else a  # (n_items, Ma): the pair path gathers items' rows
    b_major = a_major if b is a else np.ascontiguousarray(b.T) if pairs else b
    with np.errstate(over="ignore"):  # sums below -1.8e308 round to -inf, their float64 value
        for start in range(0, n_queries, chunk):
            block = queries[start : start + chunk]
            forward = _g_of_pairs(a_major, b_major, block, beta) if pairs else None
            backward = forward if b is a or forward is None else _g_of_pairs(b_major, a_major, block, beta)
            if forward is None or backward is None:
                forward = _g(a, b, block, beta, feedback)
                backward = forward if b is a else _g(b, a, block, beta, feedback)
            total += forward + backward.T
    return total


def _g_of_pairs(scorer: FloatArray, chooser: FloatArray, queries: NDArray[np.intp], beta: float) -> FloatArray | None:
    """:func:`_g` of choices between two items from item-major rewards ``(n_items, M)`` (the module doc).

    ``None`` where a margin is beyond the float64 range (its log-probability is ``-inf``: :func:`_g` sums it).
    """
    margins = pairwise_margins(scorer, queries, beta)  # (Q, Ms)
    if not np.isfinite(margins).all():
        return None
    n_queries = queries.shape[0]
    lost = np.empty((2 * n_queries, scorer.shape[1]))
    magnitudes = np.abs(margins, out=lost[n_queries:])
    normalizers = np.log1p(np.exp(-magnitudes))  # (Q, Ms) a = log(1 + exp(-|m|))
    np.multiply(magnitudes, margins >= 0.0, out=lost[:n_queries])  # the first preferred: lost where 2nd picked
    magnitudes -= lost[:n_queries]  # exact: |m| - |m| or |m| - 0
    second = chooser[queries[:, 1]] > chooser[queries[:, 0]]  # (Q, Mc): the mode, ties to the first item
    picks = np.empty((2 * n_queries, chooser.shape[1]))
    picks[:n_queries], picks[n_queries:] = second, ~second
    g: FloatArray = lost.T @ picks
    np.subtract(-normalizers.sum(axis=0)[:, None], g, out=g)
    return g


def _g(
    scorer: FloatArray, chooser: FloatArray, queries: NDArray[np.intp], beta: float, feedback: ResponseModel
) -> FloatArray:
    """``g[i, j] = sum_Q log P(mode_Q(R_chooser_j) | Q, R_scorer_i)``, shape ``(M_scorer, M_chooser)``.

    A log-probability of ``-inf`` (its exact value is below ``-1.8e308``) must
    not meet a 0 of the one-hot in the product (``0 * -inf`` is NaN): such
    entries are summed as 0 and the pairs that prefer one of them get ``-inf``.
    """
    log_p = _answer_log_probabilities(scorer, queries, beta, feedback)
    preferred = _preferred_answers(chooser, queries, beta, feedback).T
    impossible = np.isneginf(log_p)
    if not impossible.any():
        return log_p @ preferred
    total = np.where(impossible, 0.0, log_p) @ preferred
    total[impossible.astype(np.float64) @ preferred > 0] = -np.inf
    return total


def _answer_log_probabilities(
    rewards: FloatArray, queries: NDArray[np.intp], beta: float, feedback: ResponseModel
) -> FloatArray:
    """``(M, n_queries A)`` log-probability of every answer of every query (all <= 0, ``-inf`` below the range)."""
    halves = 0.5 * rewards  # halved before the gather: see alignpref.response
    return feedback.sample_major_log_probabilities(halves, queries, beta).reshape(rewards.shape[0], -1)


def _preferred_answers(
    rewards: FloatArray, queries: NDArray[np.intp], beta: float, feedback: ResponseModel
) -> FloatArray:
    """``(M, n_queries A)`` one-hot of the answer each reward makes most likely (choices: ties go to the first item)."""
    preferred = feedback.sample_major_mode(rewards, queries, beta)  # (M, n_queries)
    one_hot = np.zeros((rewards.shape[0], queries.shape[0], feedback.n_answers(queries.shape[1])))
    np.put_along_axis(one_hot, preferred[:, :, None], 1.0, axis=2)
    return one_hot.reshape(rewards.shape[0], -1)


class LogLikelihoodAlignment(AlignmentMetric):
    """``f^LL`` on a target query set.

    Args:
        reward: the reward family.
        items: target-domain items (first axis = item).
        queries: ``(n_queries, k)`` target query set over ``items``.
        beta: rationality coefficient (the human model's).
        feedback: the response model the target queries are answered under (default choices).
    """

    name = "loglikelihood"

    def __init__(
        self, reward: RewardFamily, items: Any, queries: Any, beta: float, feedback: FeedbackSpec = "choice"
    ) -> None:
        self.reward = reward
        self.items = reward.check_items(items, "items")
        self.queries = as_queries(queries, "queries", n_items=len(self.items))
        self.beta = positive_scalar(beta, "beta")
        self.feedback = response_model(feedback)
        self.feedback.check_k(self.queries.shape[1], "queries")

    def factors(self, params: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        """``F = L O^T + O L^T``: ``L`` the answers' log-probabilities, ``O`` the modes' one-hot; rank ``|Qset| A``."""
        n_answers = self.feedback.n_answers(self.queries.shape[1])
        if 2 * self.queries.shape[0] * n_answers >= params.shape[0]:
            return None
        rewards = self.reward(params, self.items)
        log_p = _answer_log_probabilities(rewards, self.queries, self.beta, self.feedback)
        if np.isneginf(log_p).any():
            return None  # no finite factors: matrix() gives the -inf entries
        return log_p, _preferred_answers(rewards, self.queries, self.beta, self.feedback)

    def matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        rewards_a = self.reward(params_a, self.items)
        rewards_b = rewards_a if params_b is params_a else self.reward(params_b, self.items)
        return _loglikelihood_matrix(rewards_a, rewards_b, self.queries, self.beta, self.feedback)
