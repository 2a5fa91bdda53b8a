"""The acquisition contract: one call scores every candidate query at once.

An :class:`AcquisitionFunction` receives a :class:`QueryContext` (the
candidates, the rewards of the pool under every posterior sample, the belief,
beta and a random generator) and returns one score per candidate; the learner
asks the candidate with the highest score. Work is done in chunks of
candidates so that memory stays bounded for any pool size.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array, sample_weights
from alignpref.errors import InvalidInputError
from alignpref.posterior import Belief
from alignpref.response import pairwise_margins

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]

#: Default bound on the entries of one ``(chunk, k, M)`` block: 2 MB of float64, so that the
#: elementwise passes over a chunk run in a core's L2 cache instead of main memory.
DEFAULT_CHUNK_ENTRIES = 262_144


@dataclass(frozen=True)
class QueryContext:
    """Everything an acquisition function may use to score the candidates.

    Attributes:
        queries: ``(N, k)`` candidate queries (item indices into the pool).
        item_rewards: ``(M, n_items)`` reward of every pool item under every sample.
        belief: the posterior samples, weights and log-densities.
        beta: rationality coefficient of the response model.
        rng: generator for randomized acquisitions.
    """

    queries: IndexArray
    item_rewards: FloatArray
    belief: Belief
    beta: float
    rng: np.random.Generator

    @cached_property
    def item_major_rewards(self) -> FloatArray:
        """``(n_items, M)`` contiguous transpose of ``item_rewards``, for fast gathers by query."""
        return np.ascontiguousarray(self.item_rewards.T)


class AcquisitionFunction(ABC):
    """Scores ``(N,)`` for all candidates; larger is better."""

    name: str = "acquisition"
    max_chunk_entries: int = DEFAULT_CHUNK_ENTRIES

    @abstractmethod
    def __call__(self, context: QueryContext) -> FloatArray:
        """Score every candidate of ``context.queries``."""

    def _chunk_rows(self, k: int, n_samples: int) -> int:
        """Candidates per chunk: ``max_chunk_entries`` entries of ``(chunk, k, M)``."""
        return max(1, self.max_chunk_entries // (k * n_samples))

    def _chunks(self, n_queries: int, k: int, n_samples: int) -> Iterator[slice]:
        rows = self._chunk_rows(k, n_samples)
        for start in range(0, n_queries, rows):
            yield slice(start, min(start + rows, n_queries))

    def _pairwise_margin_chunks(
        self, context: QueryContext, n_scratch: int = 0
    ) -> Iterator[tuple[slice, tuple[FloatArray, ...]]]:
        """Chunks of pairwise candidates as ``(rows, (margins, *scratch))``.

        ``margins = beta (R[q_0] - R[q_1])`` of the chunk's candidates, ``(rows, M)``
        (``+-inf`` where the exact margin is beyond the float64 range);
        ``scratch`` are ``n_scratch`` more arrays of that shape for the caller's
        intermediates. All of them are buffers reused by every chunk.
        """
        queries = context.queries
        # Halved once for all chunks: the margins are differences of halves times 2 beta, which cannot
        # overflow before the scaling (beta R alone does for large rewards, and inf - inf is NaN).
        halves = 0.5 * context.item_major_rewards
        n_samples = halves.shape[1]
        most_rows = min(queries.shape[0], self._chunk_rows(2, n_samples))
        buffers = [np.empty((most_rows, n_samples)) for _ in range(1 + n_scratch)]
        for rows in self._chunks(queries.shape[0], 2, n_samples):
            views = tuple(buffer[: rows.stop - rows.start] for buffer in buffers)
            pairwise_margins(halves, queries[rows], context.beta, out=views[0], halved=True)
            yield rows, views


def check_probabilities(P: Any, name: str = "P") -> FloatArray:
    """Validate a ``(N, k, M)`` array of answer probabilities (each ``[n, :, i]`` sums to 1)."""
    array = as_float_array(P, name, ndim=3)
    if array.shape[0] == 0:
        raise InvalidInputError(name, "the set of candidate queries is empty")
    if array.shape[1] < 2:
        raise InvalidInputError(name, f"a query needs k >= 2 answers, got k = {array.shape[1]}")
    if array.shape[2] == 0:
        raise InvalidInputError(name, "there are no samples (M = 0)")
    if array.min() < 0 or array.max() > 1:
        raise InvalidInputError(name, f"probabilities must lie in [0, 1], got range [{array.min()}, {array.max()}]")
    sums = array.sum(axis=1)
    if not np.allclose(sums, 1.0, atol=1e-6):
        worst = np.unravel_index(np.argmax(np.abs(sums - 1.0)), sums.shape)
        raise InvalidInputError(name, f"answer probabilities of query {worst[0]}, sample {worst[1]} sum to {sums[worst]!r}, not 1")
    return array


def check_weights(weights: Any, n_samples: int) -> FloatArray:
    """Normalized sample weights ``(M,)``; ``None`` means equal weights."""
    return sample_weights(weights, n_samples, "weights")
