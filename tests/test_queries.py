"""Candidate query sets."""

from __future__ import annotations

from math import comb

import numpy as np
import pytest

import alignpref as ap
from alignpref.errors import InvalidInputError


@pytest.mark.parametrize(("n", "k"), [(2, 2), (10, 2), (100, 2), (8, 3), (7, 4)])
def test_all_queries_lists_every_subset_once(n, k):
    queries = ap.all_queries(n, k)
    assert queries.shape == (comb(n, k), k)
    assert (np.diff(queries, axis=1) > 0).all()
    assert len({tuple(q) for q in queries.tolist()}) == comb(n, k)


def test_grouped_queries_stay_inside_groups():
    groups = np.array(["a", "b", "a", "c", "b", "a", "d"])
    queries = ap.grouped_queries(groups)
    assert {tuple(q) for q in queries.tolist()} == {(0, 2), (0, 5), (2, 5), (1, 4)}
    assert (groups[queries[:, 0]] == groups[queries[:, 1]]).all()
    triples = ap.grouped_queries(groups, k=3)
    assert triples.tolist() == [[0, 2, 5]]


def test_grouped_queries_need_a_group_large_enough():
    with pytest.raises(InvalidInputError, match="groups"):
        ap.grouped_queries([1, 2, 3])


def test_subsample_is_seeded_and_bounded():
    queries = ap.all_queries(50)
    first = ap.subsample_queries(queries, 100, random_state=3)
    again = ap.subsample_queries(queries, 100, random_state=3)
    other = ap.subsample_queries(queries, 100, random_state=4)
    assert first.shape == (100, 2)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    assert len({tuple(q) for q in first.tolist()}) == 100
    assert ap.subsample_queries(queries, 10_000) is not None
    assert len(ap.subsample_queries(queries, 10_000)) == len(queries)


def test_candidate_queries_on_a_huge_pool_draws_distinct_subsets():
    queries = ap.candidate_queries(100_000, 2, max_queries=500, random_state=0)
    assert queries.shape == (500, 2)
    assert (np.diff(queries, axis=1) > 0).all()
    assert len({tuple(q) for q in queries.tolist()}) == 500


def test_candidate_queries_with_groups():
    queries = ap.candidate_queries(6, groups=[0, 0, 1, 1, 1, 2])
    assert queries.tolist() == [[0, 1], [2, 3], [2, 4], [3, 4]]
    with pytest.raises(InvalidInputError, match="groups"):
        ap.candidate_queries(6, groups=[0, 0, 1])


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: ap.all_queries(0), "n_items"),
        (lambda: ap.all_queries(1), "n_items"),
        (lambda: ap.all_queries(1, 3), "n_items"),
        (lambda: ap.all_queries(3, 1), "k"),
        (lambda: ap.all_queries(3, 4), "k"),
        (lambda: ap.subsample_queries(ap.all_queries(4), 0), "max_queries"),
        (lambda: ap.subsample_queries([[0, 1]], 2, random_state="seed"), "random_state"),
    ],
)
def test_bad_input_is_named(call, argument):
    with pytest.raises(InvalidInputError) as error:
        call()
    assert error.value.argument == argument
