"""Mutual information between the answer and the reward parameters (pi^MI, Biyik et al. 2019).

``I(q; w | Q) = H(mean_i P[:, i]) - mean_i H(P[:, i])`` in nats, with the
sample means weighted by the posterior weights.

Pairwise candidates of the Boltzmann choice are scored from their margins; with
``precision="mixed"`` and at least ``mixed_min_samples`` samples in one float32 pass
(``tanh`` of the halved margins for the mean answer, one ``exp`` and one ``log`` per entry for
the answer entropies, no matrix product) with a rigorous bound on each score's error, then
every candidate whose bound reaches the best again in float64
(:class:`~alignpref.acquisition.precision.MutualInformationBound`): the argmax and its ties are
the float64 ones.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from numpy.typing import NDArray
from scipy.special import xlogy

from alignpref.acquisition._threads import default_threads, run_workers
from alignpref.acquisition.base import AnswerAcquisition, QueryContext, check_probabilities, check_weights, row_slices
from alignpref.acquisition.precision import (
    FLOAT32_CHUNK_ENTRIES,
    MIXED_MIN_SAMPLES,
    Float32Rewards,
    MutualInformationBound,
    Precision,
    check_precision,
    rescore_contenders,
    rescore_distinct,
    weights_toward_zero,
)
from alignpref.response import sigmoid

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]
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


def pair_answer_entropies(margins: FloatArray, low: FloatArray, high: FloatArray) -> FloatArray:
    """Each sample's answer entropy of a pair from its margin ``m``, written over ``margins (n, M)``:
    ``h = |m| sigmoid(-|m|) - log sigmoid(|m|)``, two nonnegative terms (no cancellation).

    ``low`` and ``high``, buffers of that shape, are left holding ``sigmoid(-|m|)`` and ``sigmoid(|m|)``.
    ``h`` is NaN where ``|m| = inf`` (an answer certain beyond the float64 range: its entropy is 0).
    """
    size = np.abs(margins, out=margins)
    np.exp(np.negative(size, out=low), out=low)  # exp(-|m|) <= 1
    np.divide(1.0, np.add(low, 1.0, out=high), out=high)  # sigmoid(|m|) in [1/2, 1]
    np.multiply(low, high, out=low)  # sigmoid(-|m|)
    with np.errstate(invalid="ignore"):  # |m| = inf gives inf * 0 = NaN
        size *= low  # |m| sigmoid(-|m|)
    size -= np.log(high)
    return size


def _binary_entropy(p: FloatArray) -> FloatArray:
    """``H(p)`` in nats of answer probabilities ``p``, elementwise."""
    return cast(FloatArray, -(xlogy(p, p) + xlogy(1.0 - p, 1.0 - p)))


class MutualInformation(AnswerAcquisition):
    """pi^MI: the query whose answer is most informative about the parameters.

    Args:
        precision: ``"mixed"`` (pairwise candidates in float32 with float64 rescoring of the
            contenders, from ``mixed_min_samples`` samples on) or ``"float64"``.
    """

    name = "mutual_information"
    margin_buffers = 2
    mixed_min_samples: int = MIXED_MIN_SAMPLES
    #: Entries of one chunk of the float32 pass (three float32 buffers of it stay in a core's L2 cache).
    float32_chunk_entries: int = FLOAT32_CHUNK_ENTRIES
    n_threads: int | None = None

    def __init__(self, precision: Precision = "mixed") -> None:
        self.precision = check_precision(precision)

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
        size = pair_answer_entropies(margins, low, high)
        conditional_entropy = size @ weights
        if np.isnan(conditional_entropy).any():  # an answer certain beyond the float64 range: entropy 0
            conditional_entropy = np.where(np.isnan(size), 0.0, size) @ weights
        marginal_entropy = -(xlogy(first, first) + xlogy(1.0 - first, 1.0 - first))
        return np.maximum(marginal_entropy - conditional_entropy, 0.0)

    def _score_margins(self, context: QueryContext) -> FloatArray:
        """Pairwise candidates: the float32 pass and float64 rescoring of the contenders, or all in float64."""
        weights = context.belief.weights
        mixed = self.precision == "mixed" and weights.shape[0] >= self.mixed_min_samples
        rewards = Float32Rewards.of(context.item_major_rewards, context.beta, weights, scale=0.5) if mixed else None
        if rewards is None:
            return super()._score_margins(context)
        mean_answer, conditional_entropy = self._float32_pass(
            context.queries, rewards, weights_toward_zero(weights), default_threads(self.n_threads)
        )
        scores = np.maximum(_binary_entropy(mean_answer) - conditional_entropy, 0.0)
        bound = MutualInformationBound(
            weights.shape[0], rewards.margin_errors(weights), float(weights @ rewards.half_ranges)
        )
        float64_pass = super()._score_margins
        return rescore_contenders(
            scores,
            bound(mean_answer, conditional_entropy),
            lambda rows: rescore_distinct(
                np.sort(context.queries[rows], axis=1),
                lambda queries: float64_pass(context.restricted(queries)),
            ),
        )

    def _float32_pass(
        self, queries: IndexArray, rewards: Float32Rewards, weights32: NDArray[np.float32], n_threads: int
    ) -> tuple[FloatArray, FloatArray]:
        """``(pbar, sum_i v_i h_i)`` ``(N,)`` each from the halved float32 margins, on ``n_threads`` threads."""
        n_queries, n_samples = queries.shape[0], rewards.values.shape[1]
        mean_answer, conditional_entropy = np.empty(n_queries), np.empty(n_queries)
        chunk_rows = max(1, self.float32_chunk_entries // n_samples)
        chunks = list(row_slices(slice(0, n_queries), chunk_rows))

        def work(worker: int, n_workers: int) -> None:
            halved, buffer, logs = (np.empty((chunk_rows, n_samples), dtype=np.float32) for _ in range(3))
            for chunk in chunks[worker::n_workers]:
                size = chunk.stop - chunk.start
                m, t, log_term = halved[:size], buffer[:size], logs[:size]
                rewards.margins(queries[chunk, 0], queries[chunk, 1], m, t)  # m / 2
                mean_answer[chunk] = 0.5 + 0.5 * (np.tanh(m, out=t) @ weights32).astype(np.float64)
                np.abs(m, out=m)  # |m| / 2
                np.exp(np.multiply(m, np.float32(-2.0), out=t), out=t)  # t = exp(-|m|)
                np.add(t, np.float32(1.0), out=log_term)  # 1 + t
                np.multiply(m, t, out=m)
                m /= log_term  # (|m| / 2) t / (1 + t)
                # log(1 + t), not log1p: numpy's float32 log is vectorized (log1p is not, 5 times slower), and
                # the rounding of 1 + t costs u absolute, which the bound counts (precision module doc).
                conditional = (np.log(log_term, out=log_term) @ weights32).astype(np.float64)
                conditional_entropy[chunk] = conditional + 2.0 * (m @ weights32).astype(np.float64)

        run_workers(work, min(n_threads, len(chunks)))
        return np.clip(mean_answer, 0.0, 1.0), conditional_entropy
