"""Mutual information between the answer and the reward parameters (pi^MI, Biyik et al. 2019).

``I(q; w | Q) = H(mean_i P[:, i]) - mean_i H(P[:, i])`` in nats, with the
sample means weighted by the posterior weights.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import xlogy

from alignpref.acquisition.base import AcquisitionFunction, QueryContext, check_probabilities, check_weights
from alignpref.response import query_log_probabilities, sigmoid

FloatArray = NDArray[np.float64]
_FLOAT_MAX = float(np.finfo(np.float64).max)


def mutual_information(P: Any, weights: Any = None) -> FloatArray:
    """Mutual information of each query's answer with the parameters.

    Args:
        P: ``(N, k, M)`` answer probabilities, ``P[n, a, i] = P(a | Q_n, w_i)``.
        weights: optional ``(M,)`` sample weights summing to 1 (default equal).

    Returns:
        ``(N,)`` mutual information in nats, in ``[0, log k]``.
    """
    probabilities = check_probabilities(P)
    w = check_weights(weights, probabilities.shape[2])
    return _mutual_information(probabilities, xlogy(probabilities, probabilities), w)


def _mutual_information(P: FloatArray, p_log_p: FloatArray, weights: FloatArray) -> FloatArray:
    mean_answer = P @ weights  # (N, k)
    marginal_entropy = -xlogy(mean_answer, mean_answer).sum(axis=1)
    conditional_entropy = -(p_log_p @ weights).sum(axis=1)
    return np.maximum(marginal_entropy - conditional_entropy, 0.0)


class MutualInformation(AcquisitionFunction):
    """pi^MI: the query whose answer is most informative about the parameters."""

    name = "mutual_information"

    def __call__(self, context: QueryContext) -> FloatArray:
        queries, weights = context.queries, context.belief.weights
        if queries.shape[1] == 2:
            return self._pairwise(context)
        scores = np.empty(queries.shape[0])
        for rows in self._chunks(*queries.shape, weights.shape[0]):
            log_p = query_log_probabilities(context.item_major_rewards, queries[rows], context.beta)
            P = np.exp(log_p)
            # P log P -> 0 as P -> 0: a log-probability of -inf (beyond the range) must not give 0 * -inf.
            scores[rows] = _mutual_information(P, P * np.maximum(log_p, -_FLOAT_MAX), weights)
        return scores

    def _pairwise(self, context: QueryContext) -> FloatArray:
        """k = 2 from the margins ``m``: ``P(first) = sigmoid(m)`` and the answer entropy of a sample,
        ``h = |m| sigmoid(-|m|) - log sigmoid(|m|)``, a sum of two nonnegative terms (no cancellation)."""
        weights = context.belief.weights
        scores = np.empty(context.queries.shape[0])
        for rows, (margins, low, high) in self._pairwise_margin_chunks(context, n_scratch=2):
            # Rounding can put the weighted mean a few ulps outside [0, 1] (weights summing to 1 + 1e-16).
            first = np.clip(sigmoid(margins, out=low) @ weights, 0.0, 1.0)
            size = np.abs(margins, out=margins)
            np.exp(np.negative(size, out=low), out=low)  # exp(-|m|) <= 1
            np.divide(1.0, np.add(low, 1.0, out=high), out=high)  # sigmoid(|m|) in [1/2, 1]
            with np.errstate(invalid="ignore"):  # |m| = inf (beyond the range) gives inf * 0 = NaN, mended below
                size *= np.multiply(low, high, out=low)  # |m| sigmoid(-|m|)
            size -= np.log(high, out=high)
            conditional_entropy = size @ weights
            if np.isnan(conditional_entropy).any():  # an answer certain beyond the float64 range: entropy 0
                conditional_entropy = np.where(np.isnan(size), 0.0, size) @ weights
            marginal_entropy = -(xlogy(first, first) + xlogy(1.0 - first, 1.0 - first))
            scores[rows] = np.maximum(marginal_entropy - conditional_entropy, 0.0)
        return scores
