"""Random test arrays shared by several test modules."""

from __future__ import annotations

import numpy as np


def random_probabilities(rng: np.random.Generator, n_queries: int, k: int, n_samples: int) -> np.ndarray:
    """``(N, k, M)`` answer probabilities from random rewards (each ``[n, :, i]`` sums to 1)."""
    logits = 2.0 * rng.standard_normal((n_queries, k, n_samples))
    p = np.exp(logits - logits.max(axis=1, keepdims=True))
    return p / p.sum(axis=1, keepdims=True)


def random_weights(rng: np.random.Generator, n_samples: int) -> np.ndarray:
    w = rng.gamma(0.5, size=n_samples)
    return w / w.sum()
