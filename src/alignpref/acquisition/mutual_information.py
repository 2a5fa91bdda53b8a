"""Mutual information between the answer and the reward parameters (pi^MI, Biyik et al. 2019).

``I(q; w | Q) = H(mean_i P[:, i]) - mean_i H(P[:, i])`` in nats, with the
sample means weighted by the posterior weights.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from numpy.typing import NDArray
from scipy.special import xlogy

from alignpref.acquisition.base import AnswerAcquisition, check_probabilities, check_weights
from alignpref.response import sigmoid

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
    return _mutual_information(probabilities, cast(FloatArray, xlogy(probabilities, probabilities)), w)


def _mutual_information(P: FloatArray, p_log_p: FloatArray, weights: FloatArray) -> FloatArray:
    mean_answer = P @ weights  # (N, k)
    marginal_entropy = -xlogy(mean_answer, mean_answer).sum(axis=1)
    conditional_entropy = -(p_log_p @ weights).sum(axis=1)
    information: FloatArray = np.maximum(marginal_entropy - conditional_entropy, 0.0)
    return information


class MutualInformation(AnswerAcquisition):
    """pi^MI: the query whose answer is most informative about the parameters."""

    name = "mutual_information"
    margin_buffers = 2

    def _answer_kernel(
        self, probabilities: FloatArray, log_probabilities: FloatArray, weights: FloatArray, state: Any
    ) -> FloatArray:
        # P log P -> 0 as P -> 0: a log-probability of -inf (beyond the range) must not give 0 * -inf.
        return _mutual_information(probabilities, probabilities * np.maximum(log_probabilities, -_FLOAT_MAX), weights)

    def _margin_kernel(
        self, margins: FloatArray, scratch: tuple[FloatArray, ...], weights: FloatArray, state: Any
    ) -> FloatArray:
        """k = 2 from the margins ``m``: ``P(first) = sigmoid(m)`` and the answer entropy of a sample,
        ``h = |m| sigmoid(-|m|) - log sigmoid(|m|)``, a sum of two nonnegative terms (no cancellation)."""
        low, high = scratch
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
        return np.maximum(marginal_entropy - conditional_entropy, 0.0)
