"""The acquisition template: chunking, the pairwise dispatch and what the kernels receive."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import alignpref as ap
from alignpref.acquisition import AnswerAcquisition, QueryContext
from alignpref.posterior import Belief
from alignpref.response import sigmoid


def context_of(rng: np.random.Generator, k: int, n_items: int = 9, n_samples: int = 30) -> QueryContext:
    samples = rng.standard_normal((n_samples, 3))
    items = 2.0 * rng.standard_normal((n_items, 3))
    weights = rng.gamma(0.5, size=n_samples)
    belief = Belief(samples, weights / weights.sum(), rng.standard_normal(n_samples))
    return QueryContext(ap.all_queries(n_items, k), samples @ items.T, belief, 1.7, np.random.default_rng(0))


class FirstAnswer(AnswerAcquisition):
    """Score: the weighted probability of a query's first answer. Records what its kernels receive."""

    def __init__(self) -> None:
        self.answer_chunks: list[tuple[np.ndarray, np.ndarray]] = []
        self.margin_chunks: list[tuple[int, tuple[tuple[int, ...], ...]]] = []
        self.prepared = 0

    def _prepare(self, context: QueryContext) -> Any:
        self.prepared += 1
        return context.belief.weights

    def _answer_kernel(self, probabilities, log_probabilities, weights, state):
        assert state is weights
        self.answer_chunks.append((probabilities, log_probabilities))
        return probabilities[:, 0, :] @ weights


class FirstAnswerFromMargins(FirstAnswer):
    margin_buffers = 2

    def _margin_kernel(self, margins, scratch, weights, state):
        assert state is weights
        self.margin_chunks.append((margins.shape[0], tuple(buffer.shape for buffer in scratch)))
        return sigmoid(margins, out=scratch[0]) @ weights


@pytest.mark.parametrize("k", [2, 3])
def test_chunks_cover_every_candidate_once_with_its_answer_probabilities(rng, k):
    context = context_of(rng, k)
    n_queries, n_samples = context.queries.shape[0], context.belief.n_samples
    whole, chunked = FirstAnswer(), FirstAnswer()
    chunked.max_chunk_entries = 5 * k * n_samples  # 5 candidates a chunk
    scores = chunked(context)
    np.testing.assert_allclose(scores, whole(context), rtol=1e-14)  # BLAS may sum a shorter block otherwise
    expected_sizes = np.diff(np.r_[np.arange(0, n_queries, 5), n_queries]).tolist()
    assert [p.shape[0] for p, _ in chunked.answer_chunks] == expected_sizes
    assert chunked.prepared == 1  # the query-independent part once per call, not per chunk
    log_p = np.concatenate([log_p for _, log_p in chunked.answer_chunks])
    reference = ap.choice_log_probabilities(context.item_rewards, context.queries, context.beta)
    np.testing.assert_allclose(log_p, reference, rtol=1e-13, atol=1e-300)
    np.testing.assert_array_equal(np.concatenate([p for p, _ in chunked.answer_chunks]), np.exp(log_p))


def test_pairs_go_to_the_margin_kernel_with_its_buffers_and_triples_to_the_answer_kernel(rng):
    pairs, triples = context_of(rng, 2), context_of(rng, 3)
    acquisition = FirstAnswerFromMargins()
    acquisition.max_chunk_entries = 2 * 7 * pairs.belief.n_samples  # 7 pairwise candidates a chunk
    from_margins = acquisition(pairs)
    assert not acquisition.answer_chunks
    n_samples = pairs.belief.n_samples
    sizes = [size for size, _ in acquisition.margin_chunks]
    assert sum(sizes) == pairs.queries.shape[0]
    assert max(sizes) == 7
    assert all(shapes == ((size, n_samples),) * 2 for size, shapes in acquisition.margin_chunks)
    np.testing.assert_allclose(from_margins, FirstAnswer()(pairs), rtol=1e-13)
    acquisition(triples)
    assert len(acquisition.margin_chunks) == len(sizes)
    assert acquisition.answer_chunks


def test_a_margin_buffer_count_without_a_margin_kernel_is_reported(rng):
    class Incomplete(FirstAnswer):
        margin_buffers = 0

    with pytest.raises(NotImplementedError, match="Incomplete sets margin_buffers but has no margin kernel"):
        Incomplete()(context_of(rng, 2))
