"""The paper's generalized acquisition pi^f (Eq. final_objective).

For a candidate query ``Q`` with answers ``a`` and posterior samples ``w_i``
with weights ``v_i``:

    score(Q) = sum_a  (x_a^T F x_a) / (sum_i x_a[i]),   x_a[i] = v_i P(a | Q, w_i),

where ``F[i, j] = f(R_{w_i}, R_{w_j})`` is computed once per step (it does not
depend on the query). ``score(Q)`` is the expected alignment of the posterior
after the answer (the greedy objective, Eq. greedy_objective). For all
candidates this is one matrix product ``(N k, M) @ (M, M)`` and a row-wise dot.

A metric with an exact low-rank form ``F = A B^T + B A^T`` (f^LL) needs only
``(N k, M) @ (M, 2r)``. Pairwise queries need only half of the product: with
``x_1 = v - x_0``, ``x_1^T F x_1 = v^T F v - x_0.(F v + F^T v) + x_0^T F x_0``. To keep that
identity free of cancellation, the product is taken for the *less likely*
answer of each query and the likely answer's term follows from the identity
(its denominator is then at least 1/2).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array
from alignpref.acquisition.base import (
    AnswerAcquisition,
    QueryContext,
    check_probabilities,
    check_weights,
    row_slices,
)
from alignpref.acquisition.precision import QuadraticForm, rescore_contenders
from alignpref.errors import InvalidInputError
from alignpref.metrics.base import AlignmentMetric
from alignpref.response import sigmoid

FloatArray = NDArray[np.float64]
Precision = Literal["mixed", "float64"]


def expected_alignment(P: Any, F: Any, weights: Any = None) -> FloatArray:
    """The generalized acquisition score of every query.

    Args:
        P: ``(N, k, M)`` answer probabilities, ``P[n, a, i] = P(a | Q_n, w_i)``.
        F: ``(M, M)`` alignment matrix, ``F[i, j] = f(R_{w_i}, R_{w_j})``.
        weights: optional ``(M,)`` sample weights summing to 1 (default equal).

    Returns:
        ``(N,)`` expected posterior alignment after the answer to each query.
    """
    probabilities = check_probabilities(P)
    n_samples = probabilities.shape[2]
    matrix = as_float_array(F, "F", ndim=2)
    if matrix.shape != (n_samples, n_samples):
        raise InvalidInputError(
            "F", f"expected shape ({n_samples}, {n_samples}) for M = {n_samples} samples, got {matrix.shape}"
        )
    w = check_weights(weights, n_samples)
    return _general_scores(probabilities, matrix, w)


def _general_scores(P: FloatArray, F: FloatArray, weights: FloatArray) -> FloatArray:
    """Any k: ``sum_a x_a F x_a / sum x_a`` with one ``(N k, M) @ (M, M)`` product."""
    n_queries, k, n_samples = P.shape
    x = (P * weights).reshape(n_queries * k, n_samples)
    numerator = np.einsum("ij,ij->i", x @ F, x)
    scores: FloatArray = _ratio(numerator, x.sum(axis=1)).reshape(n_queries, k).sum(axis=1)
    return scores


@dataclass(frozen=True)
class _PairwiseTerms:
    """The query-independent parts of the pairwise scores, and ``F``'s quadratic form in the product's precision.

    Attributes:
        form: ``x -> x^T F x`` (dense or factored, float64 or float32).
        weights: ``v``, ``(M,)``.
        cross: ``v * (F v + F^T v)``, so that ``x . (F v + F^T v) = p . cross`` for ``x = v * p``.
        total: ``v^T F v``.
    """

    form: QuadraticForm
    weights: FloatArray
    cross: FloatArray
    total: float

    @classmethod
    def dense(cls, F: FloatArray, weights: FloatArray) -> _PairwiseTerms:
        """The float64 terms of a dense ``F``."""
        cross = weights * (F @ weights + F.T @ weights)
        return cls(QuadraticForm.dense(F), weights, cross, float(weights @ F @ weights))

    @classmethod
    def factored(cls, A: FloatArray, B: FloatArray, weights: FloatArray) -> _PairwiseTerms:
        """The float64 terms of ``F = A B^T + B A^T`` (symmetric, so ``F v + F^T v = 2 F v``)."""
        along_a, along_b = weights @ A, weights @ B
        cross = 2.0 * weights * (A @ along_b + B @ along_a)
        return cls(QuadraticForm.factored(A, B), weights, cross, 2.0 * float(along_a @ along_b))


def _unlikely_answers(
    margins: FloatArray, probabilities: FloatArray, terms: _PairwiseTerms, x: NDArray[np.floating[Any]]
) -> tuple[FloatArray, FloatArray]:
    """The less likely answer of each query of a chunk: ``x = v * p`` and its sums.

    Args:
        margins: ``(n, M)`` ``beta (r_0 - r_1)``, so ``P(first | w_i) = sigmoid(margins[:, i])``; overwritten.
        probabilities: ``(n, M)`` scratch array.
        terms: the query-independent parts.
        x: ``(n, M)`` output, ``v * p`` rounded once to the product's dtype.

    Returns:
        ``(mass, p . cross)``, each ``(n,)``, with ``mass = sum x`` the less likely answer's probability.
    """
    weights = terms.weights
    # Where the second answer is the less likely, negate the margins: sigmoid(-m) is that
    # answer's probability, computed directly (1 - p would lose its digits).
    margins *= np.where(sigmoid(margins, out=probabilities) @ weights > 0.5, -1.0, 1.0)[:, None]
    unlikely = sigmoid(margins, out=probabilities)
    np.multiply(unlikely, weights, out=x, casting="same_kind")
    return unlikely @ weights, unlikely @ terms.cross


def _block_scores(
    x: NDArray[np.floating[Any]], mass: FloatArray, crossed: FloatArray, terms: _PairwiseTerms
) -> tuple[FloatArray, FloatArray]:
    """Scores and ``x^T F x`` of a block of queries from their less likely answers' ``x`` (one matrix product).

    ``x`` is the block buffer; its first ``len(crossed)`` rows are the block's. With ``s = mass`` and
    ``q = x^T F x``, the score is ``q / s + (v^T F v - p . cross + q) / (1 - s)``.
    """
    numerator_unlikely = terms.form(x[: crossed.shape[0]], mass)
    numerator_likely = terms.total - crossed + numerator_unlikely
    scores = _ratio(numerator_unlikely, mass) + _ratio(numerator_likely, 1.0 - mass)
    return scores, numerator_unlikely


def _ratio(numerator: FloatArray, denominator: FloatArray) -> FloatArray:
    """``numerator / denominator`` with 0 for answers of probability 0 (their term vanishes)."""
    return np.divide(numerator, denominator, out=np.zeros_like(numerator), where=denominator > 0)


class ExpectedAlignment(AnswerAcquisition):
    """pi^f: the query that maximizes the expected alignment ``f`` of the next posterior.

    For pairwise queries with at least ``mixed_min_samples`` samples, ``precision="mixed"``
    takes the ``(N, M) @ (M, M)`` product in float32 (twice the throughput of
    float64) on ``F`` minus its mid-range, with a rigorous bound on each score's
    error, and scores again in float64 every candidate whose float32 score is
    within its bound of the best (:mod:`alignpref.acquisition.precision`): the best
    candidates' scores, hence the argmax and its ties, are the float64 ones; the
    others are within their bound (at most about ``4 M 2^-24 max|F - shift|``).
    Below ``mixed_min_samples`` the product is small and is taken in float64.

    Pairwise candidates are scored in cache-sized chunks (the elementwise work) collected
    into blocks of about ``product_block_entries`` entries of ``x``, each multiplied by ``F``
    at once: few large matrix products, which BLAS threads share far better than many small ones.

    When the metric has an exact low-rank form ``F = A B^T + B A^T`` with
    ``A <= 0 <= B`` (:meth:`~alignpref.metrics.base.AlignmentMetric.factors`;
    f^LL has rank ``|Qset| k``), ``F`` is never built: the product is
    ``(N, M) @ (M, 2r)``, and in float32 its error is bounded relative to each
    score's own ``x^T F x`` (every sum has terms of one sign).

    Args:
        metric: the alignment metric ``f``, usually measured on the target domain.
        precision: ``"mixed"`` or ``"float64"`` (every score in float64).
    """

    mixed_min_samples: int = 256
    product_block_entries: int = 1_048_576
    margin_buffers = 1

    def __init__(self, metric: AlignmentMetric, precision: Precision = "mixed") -> None:
        if not isinstance(metric, AlignmentMetric):
            raise InvalidInputError("metric", f"expected an AlignmentMetric, got {type(metric).__name__}")
        if precision not in ("mixed", "float64"):
            raise InvalidInputError("precision", f"expected 'mixed' or 'float64', got {precision!r}")
        self.metric = metric
        self.precision = precision
        self.name = metric.name

    def alignment_matrix(self, context: QueryContext) -> FloatArray:
        """``F (M, M)`` among the current samples."""
        samples = context.belief.samples
        matrix = as_float_array(self.metric.matrix(samples, samples), f"{self.metric.name} matrix", finite=False)
        if matrix.shape != (samples.shape[0],) * 2:
            raise InvalidInputError("metric", f"{self.metric.name} returned a matrix of shape {matrix.shape}")
        if not np.isfinite(matrix).all():
            # f^LL of rewards whose log-likelihoods are below -1.8e308 is -inf: there is no float64 score.
            raise InvalidInputError(
                "metric",
                f"{self.metric.name} returned {int((~np.isfinite(matrix)).sum())} non-finite alignments "
                f"(for example {matrix[~np.isfinite(matrix)][0]!r}): values beyond the float64 range cannot be "
                "scored; rescale the rewards or lower beta",
            )
        return matrix

    def alignment_factors(self, context: QueryContext) -> tuple[FloatArray, FloatArray] | None:
        """``(A, B)`` with ``F = A B^T + B A^T`` and ``A <= 0 <= B`` when the metric has that form, else ``None``."""
        factors = self.metric.factors(context.belief.samples)
        if factors is None:
            return None
        A, B = (np.asarray(factor, dtype=np.float64) for factor in factors)
        n_samples = context.belief.n_samples
        finite = np.isfinite(A).all() and np.isfinite(B).all()
        if A.ndim != 2 or A.shape != B.shape or A.shape[0] != n_samples or not finite:
            raise InvalidInputError("metric", f"{self.metric.name} returned bad factors of shapes {A.shape}, {B.shape}")
        if (A > 0).any() or (B < 0).any():
            raise InvalidInputError("metric", f"{self.metric.name} returned factors without the signs A <= 0 <= B")
        return A, B

    def _prepare(self, context: QueryContext) -> FloatArray:
        return self.alignment_matrix(context)

    def _answer_kernel(
        self, probabilities: FloatArray, log_probabilities: FloatArray, weights: FloatArray, state: Any
    ) -> FloatArray:
        return _general_scores(probabilities, state, weights)

    def _score_margins(self, context: QueryContext) -> FloatArray:
        """Pairwise candidates: the product for the less likely answer only, in float32 when it pays."""
        weights = context.belief.weights
        n_samples = weights.shape[0]
        factors = self.alignment_factors(context)
        if factors is not None:
            exact = _PairwiseTerms.factored(*factors, weights)
        else:
            exact = _PairwiseTerms.dense(self.alignment_matrix(context), weights)
        if self.precision == "float64" or n_samples < self.mixed_min_samples:
            return self._pairwise_pass(context, exact)[0]
        rounded = replace(exact, form=exact.form.to_float32())
        scores, mass, numerator = self._pairwise_pass(context, rounded)
        return rescore_contenders(
            scores,
            rounded.form.pairwise_score_bound(mass, numerator),
            lambda rows: self._pairwise_pass(replace(context, queries=context.queries[rows]), exact)[0],
        )

    def _pairwise_pass(self, context: QueryContext, terms: _PairwiseTerms) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Scores, less likely answers' probabilities and their ``x^T F x`` for every candidate of ``context``."""
        n_queries, n_samples = context.queries.shape[0], terms.weights.shape[0]
        scores, mass, crossed, numerator = (np.empty(n_queries) for _ in range(4))
        chunk_rows = self._chunk_rows(2, n_samples)
        block_rows = chunk_rows * max(1, self.product_block_entries // (chunk_rows * n_samples))
        x = np.empty((min(block_rows, n_queries), n_samples), terms.form.dtype)
        for block in row_slices(slice(0, n_queries), block_rows):
            for rows, (margins, probabilities) in self._margin_chunks(context, block, n_scratch=1):
                in_block = slice(rows.start - block.start, rows.stop - block.start)
                mass[rows], crossed[rows] = _unlikely_answers(margins, probabilities, terms, x[in_block])
            scores[block], numerator[block] = _block_scores(x, mass[block], crossed[block], terms)
        return scores, mass, numerator
