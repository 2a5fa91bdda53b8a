"""Candidate queries: which sets of ``k`` items the learner may ask about.

A query is a row of ``k`` distinct item indices into a pool; a candidate set
is an ``(N, k)`` integer array of them, items in increasing order within a row.
"""

from __future__ import annotations

from itertools import combinations
from math import comb
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import RandomState, as_generator, as_index_array, positive_int
from alignpref.errors import InvalidInputError

IndexArray = NDArray[np.intp]


def all_queries(n_items: int, k: int = 2) -> IndexArray:
    """Every k-subset of ``range(n_items)``: ``(comb(n_items, k), k)``, rows in lexicographic order."""
    n_items = positive_int(n_items, "n_items")
    k = positive_int(k, "k", minimum=2)
    # Blame the argument that can be fixed: a pool of one item has no query of any size.
    if n_items < 2:
        raise InvalidInputError("n_items", f"a query needs at least 2 items in the pool, got {n_items}")
    if k > n_items:
        raise InvalidInputError("k", f"a query of {k} items needs at least {k} items in the pool, got {n_items}")
    if k == 2:
        first, second = np.triu_indices(n_items, k=1)
        return np.stack([first, second], axis=1).astype(np.intp)
    return np.array(list(combinations(range(n_items), k)), dtype=np.intp).reshape(-1, k)


def grouped_queries(groups: Any, k: int = 2) -> IndexArray:
    """Every k-subset of items that share a group (for example comments of the same post).

    Args:
        groups: ``(n_items,)`` group label of each item; groups with fewer than
            ``k`` items contribute no query.
        k: items per query.

    Returns:
        ``(N, k)`` item indices, grouped by label, lexicographic within a group.
    """
    labels = np.asarray(groups)
    if labels.ndim != 1 or labels.shape[0] == 0:
        raise InvalidInputError("groups", f"expected a non-empty 1-D array of group labels, got shape {labels.shape}")
    k = positive_int(k, "k", minimum=2)
    _, inverse, counts = np.unique(labels, return_inverse=True, return_counts=True)
    order = np.argsort(inverse, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)])
    blocks = []
    for size in np.unique(counts[counts >= k]):
        # All groups of one size at once: their members as rows, then the same subsets of columns.
        members = np.stack([order[starts[g] : starts[g] + size] for g in np.flatnonzero(counts == size)])
        subsets = all_queries(int(size), k)
        blocks.append(members[:, subsets].reshape(-1, k))
    if not blocks:
        raise InvalidInputError("groups", f"no group has {k} or more items, so there is no candidate query")
    queries = np.concatenate(blocks)
    return queries[np.lexsort((queries[:, 1], inverse[queries[:, 0]]))]


def subsample_queries(queries: Any, max_queries: int, random_state: RandomState = None) -> IndexArray:
    """At most ``max_queries`` rows of ``queries``, drawn without replacement (order kept)."""
    checked = as_index_array(queries, "queries", ndim=2)
    max_queries = positive_int(max_queries, "max_queries")
    rng = as_generator(random_state)
    if checked.shape[0] <= max_queries:
        return checked
    keep = np.sort(rng.choice(checked.shape[0], size=max_queries, replace=False))
    return checked[keep]


def candidate_queries(
    n_items: int,
    k: int = 2,
    *,
    groups: Any = None,
    max_queries: int | None = None,
    random_state: RandomState = None,
) -> IndexArray:
    """The candidate set: all k-subsets (optionally only within groups), subsampled if too many.

    Args:
        n_items: pool size.
        k: items per query.
        groups: optional ``(n_items,)`` labels; only items with equal labels are asked together.
        max_queries: keep a seeded random subset of at most this many candidates.
        random_state: seed or generator for the subsample.

    Returns:
        ``(N, k)`` item indices.
    """
    if groups is None:
        if (
            max_queries is not None
            and comb(positive_int(n_items, "n_items"), positive_int(k, "k", minimum=2)) > 50 * max_queries
        ):
            return _random_distinct_subsets(n_items, k, max_queries, as_generator(random_state))
        queries = all_queries(n_items, k)
    else:
        if np.shape(groups) != (n_items,):
            raise InvalidInputError(
                "groups", f"expected one label per item, shape ({n_items},), got {np.shape(groups)}"
            )
        queries = grouped_queries(groups, k)
    return queries if max_queries is None else subsample_queries(queries, max_queries, random_state)


def random_queries(n_items: int, count: int, k: int = 2, random_state: RandomState = None) -> IndexArray:
    """``min(count, comb(n_items, k))`` distinct random k-subsets of ``range(n_items)``, rows sorted.

    The subsets of a large pool are never enumerated (a pool of 10,000 items has 50 million pairs):
    random rows are drawn until enough are distinct. Each call draws afresh from ``random_state``.
    """
    n_items = positive_int(n_items, "n_items")
    count = positive_int(count, "count")
    k = positive_int(k, "k", minimum=2)
    rng = as_generator(random_state)
    if k > n_items:
        raise InvalidInputError("k", f"a query of {k} items needs at least {k} items in the pool, got {n_items}")
    if comb(n_items, k) > 50 * count:
        return _random_distinct_subsets(n_items, k, count, rng)
    queries = all_queries(n_items, k)
    if queries.shape[0] <= count:
        return queries
    return queries[np.sort(rng.choice(queries.shape[0], size=count, replace=False))]


def _random_distinct_subsets(n_items: int, k: int, count: int, rng: np.random.Generator) -> IndexArray:
    """``count`` distinct random k-subsets, for pools whose full candidate set would be huge.

    Only called when the full set has more than 50 * count subsets, so rows
    with repeated items or repeated rows are rare and simply drawn again.
    """
    found = np.empty((0, k), dtype=np.intp)
    while found.shape[0] < count:
        draws = np.sort(rng.integers(0, n_items, size=(2 * count, k)), axis=1)
        draws = draws[(np.diff(draws, axis=1) > 0).all(axis=1)]
        rows = np.concatenate([found, draws])
        codes = query_codes(rows, n_items)
        found = np.unique(rows, axis=0) if codes is None else rows[np.unique(codes, return_index=True)[1]]
    return found[np.sort(rng.choice(found.shape[0], size=count, replace=False))]


def query_codes(rows: IndexArray, n_items: int) -> NDArray[np.int64] | None:
    """``(N,)`` each row of item indices below ``n_items`` as one base-``n_items`` number, whose order is the rows'
    lexicographic order: 1-D uniques and lookups instead of row-wise ones. ``None`` beyond 62 bits."""
    k = rows.shape[1]
    if n_items**k >= 2**62:
        return None
    codes: NDArray[np.int64] = rows.astype(np.int64) @ (n_items ** np.arange(k - 1, -1, -1, dtype=np.int64))
    return codes
