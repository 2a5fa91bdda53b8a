"""The log-likelihood alignment ``f^LL`` (the paper's pi^LL metric).

``g(w, w') = sum_{Q in Qset} log P(q = argmax_{xi in Q} R_{w'}(xi) | Q, R_w)`` and
``f^LL(w, w') = g(w, w') + g(w', w)``, with ``Qset`` a query set from the
*target* (deployment) domain. For whole batches, ``g`` is one matrix product:
the log-probabilities ``(Ma, |Qset| k)`` of every answer under ``a`` times the
one-hot ``(|Qset| k, Mb)`` of the answers ``b`` prefers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array, as_queries, positive_scalar
from alignpref.errors import InvalidInputError
from alignpref.metrics.base import AlignmentMetric
from alignpref.response import scaled_log_softmax
from alignpref.rewards import RewardFamily

FloatArray = NDArray[np.float64]

#: Entries of the per-chunk (samples x query answers) blocks: bounds memory for large query sets.
_BLOCK_ENTRIES = 4_000_000


def loglikelihood_matrix(rewards_a: Any, rewards_b: Any, queries: Any, beta: float) -> FloatArray:
    """``f^LL`` between two batches of rewards on the target items.

    Args:
        rewards_a: ``(Ma, n_items)`` rewards of the target items under batch a.
        rewards_b: ``(Mb, n_items)`` rewards of the same items under batch b.
        queries: ``(n_queries, k)`` target query set, indices into the items.
        beta: rationality coefficient of the response model.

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
    return _loglikelihood_matrix(a, b, checked, beta)


def _loglikelihood_matrix(a: FloatArray, b: FloatArray, queries: NDArray[np.intp], beta: float) -> FloatArray:
    n_queries, k = queries.shape
    chunk = max(1, _BLOCK_ENTRIES // (max(a.shape[0], b.shape[0]) * k))
    total = np.zeros((a.shape[0], b.shape[0]))
    with np.errstate(over="ignore"):  # sums below -1.8e308 round to -inf, their float64 value
        for start in range(0, n_queries, chunk):
            block = queries[start : start + chunk]
            forward = _g(a, b, block, beta)
            total += forward + (forward if b is a else _g(b, a, block, beta)).T
    return total


def _g(scorer: FloatArray, chooser: FloatArray, queries: NDArray[np.intp], beta: float) -> FloatArray:
    """``g[i, j] = sum_Q log P(argmax_Q R_chooser_j | Q, R_scorer_i)``, shape ``(M_scorer, M_chooser)``.

    A log-probability of ``-inf`` (its exact value is below ``-1.8e308``) must
    not meet a 0 of the one-hot in the product (``0 * -inf`` is NaN): such
    entries are summed as 0 and the pairs that prefer one of them get ``-inf``.
    """
    log_p = _answer_log_probabilities(scorer, queries, beta)
    preferred = _preferred_answers(chooser, queries).T
    impossible = np.isneginf(log_p)
    if not impossible.any():
        return log_p @ preferred
    total = np.where(impossible, 0.0, log_p) @ preferred
    total[impossible.astype(np.float64) @ preferred > 0] = -np.inf
    return total


def _answer_log_probabilities(rewards: FloatArray, queries: NDArray[np.intp], beta: float) -> FloatArray:
    """``(M, n_queries k)`` log-probability of every answer of every query (all <= 0, ``-inf`` below the range)."""
    halves = 0.5 * rewards  # halved before the gather: see alignpref.response
    return scaled_log_softmax(halves[:, queries], beta, axis=2, halved=True).reshape(rewards.shape[0], -1)


def _preferred_answers(rewards: FloatArray, queries: NDArray[np.intp]) -> FloatArray:
    """``(M, n_queries k)`` one-hot of the answer each reward ranks first in each query (ties: the first item)."""
    preferred = np.argmax(rewards[:, queries], axis=2)  # (M, n_queries)
    one_hot = np.zeros((rewards.shape[0], *queries.shape))
    np.put_along_axis(one_hot, preferred[:, :, None], 1.0, axis=2)
    return one_hot.reshape(rewards.shape[0], -1)


class LogLikelihoodAlignment(AlignmentMetric):
    """``f^LL`` on a target query set.

    Args:
        reward: the reward family.
        items: target-domain items (first axis = item).
        queries: ``(n_queries, k)`` target query set over ``items``.
        beta: rationality coefficient (the human model's).
    """

    name = "loglikelihood"

    def __init__(self, reward: RewardFamily, items: Any, queries: Any, beta: float) -> None:
        self.reward = reward
        self.items = reward.check_items(items, "items")
        self.queries = as_queries(queries, "queries", n_items=len(self.items))
        self.beta = positive_scalar(beta, "beta")

    def factors(self, params: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        """``F = L O^T + O L^T``: ``L`` the answers' log-probabilities, ``O`` the preferred ones; rank ``|Qset| k``."""
        if 2 * self.queries.size >= params.shape[0]:
            return None
        rewards = self.reward(params, self.items)
        log_p = _answer_log_probabilities(rewards, self.queries, self.beta)
        if np.isneginf(log_p).any():
            return None  # no finite factors: matrix() gives the -inf entries
        return log_p, _preferred_answers(rewards, self.queries)

    def matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        rewards_a = self.reward(params_a, self.items)
        rewards_b = rewards_a if params_b is params_a else self.reward(params_b, self.items)
        return _loglikelihood_matrix(rewards_a, rewards_b, self.queries, self.beta)
