"""Random test arrays and query contexts shared by several test modules."""

from __future__ import annotations

import numpy as np

import alignpref as ap
from alignpref.acquisition import QueryContext
from alignpref.posterior import Belief


def random_probabilities(rng: np.random.Generator, n_queries: int, k: int, n_samples: int) -> np.ndarray:
    """``(N, k, M)`` answer probabilities from random rewards (each ``[n, :, i]`` sums to 1)."""
    logits = 2.0 * rng.standard_normal((n_queries, k, n_samples))
    p = np.exp(logits - logits.max(axis=1, keepdims=True))
    return p / p.sum(axis=1, keepdims=True)


def random_weights(rng: np.random.Generator, n_samples: int) -> np.ndarray:
    w = rng.gamma(0.5, size=n_samples)
    return w / w.sum()


def random_context(
    rng: np.random.Generator,
    n_items: int = 12,
    n_samples: int = 40,
    k: int = 2,
    weighted: bool = True,
    beta: float = 1.5,
    feedback: ap.ResponseModel | None = None,
) -> tuple[QueryContext, np.ndarray]:
    """A context of all ``k``-item queries over ``(n_items, 3)`` random items, and those items (choices by default)."""
    samples = ap.UnitSpherePrior(3).sample(n_samples, rng)
    items = rng.standard_normal((n_items, 3)) * 2
    weights = random_weights(rng, n_samples) if weighted else np.full(n_samples, 1 / n_samples)
    belief = Belief(samples, weights, rng.standard_normal(n_samples))
    queries = ap.all_queries(n_items, k)
    model = ap.Choice() if feedback is None else feedback
    context = QueryContext(queries, samples @ items.T, belief, beta, np.random.default_rng(0), feedback=model)
    return context, items
