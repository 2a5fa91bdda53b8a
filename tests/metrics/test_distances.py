"""Row distances without cancellation, against exact arithmetic."""

from __future__ import annotations

from fractions import Fraction

import mpmath
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from alignpref.metrics._distances import RELATIVE_ERROR, row_distances


# ------------------------------------------------- distances without cancellation (issue 11, item 12)
def _exact_distances(x, y):
    def distance(u, v):
        return float(mpmath.sqrt(mpmath.fsum((Fraction(p) - Fraction(q)) ** 2 for p, q in zip(u, v, strict=True))))

    return np.array([[distance(u, v) for v in y] for u in x])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), offset=st.sampled_from([0.0, 1e-14, 1e-10, 1e-6, 1e-3, 1.0]))
def test_row_distances_have_the_documented_relative_accuracy(seed, offset):
    generator = np.random.default_rng(seed)
    x = generator.random((6, 30))
    y = x[generator.integers(0, 6, 5)] + offset * generator.standard_normal((5, 30))  # near copies of x's rows
    computed = row_distances(x, y)
    reference = _exact_distances(x, y)
    np.testing.assert_array_less(np.abs(computed - reference), RELATIVE_ERROR * reference + 1e-300)
    among, among_reference = row_distances(x, x), _exact_distances(x, x)
    np.testing.assert_array_equal(np.diag(among), 0.0)
    np.testing.assert_array_less(np.abs(among - among_reference), RELATIVE_ERROR * among_reference + 1e-300)


def test_many_copies_of_few_rows_are_at_distance_exactly_zero(rng):
    distinct = rng.random((3, 20))
    which_x, which_y = rng.integers(0, 3, 200), rng.integers(0, 3, 150)
    x = distinct[which_x]  # a posterior collapsed onto three particles
    shifted = distinct + np.array([0.0] * 19 + [1e-13])  # near copies, recomputed directly
    distances = row_distances(x, x)
    same = which_x[:, None] == which_x[None, :]
    assert (distances[same] == 0.0).all()
    assert (distances[~same] > 0.1).all()
    cross = row_distances(x, shifted[which_y])
    reference = _exact_distances(distinct, shifted)[which_x][:, which_y]
    np.testing.assert_array_less(np.abs(cross - reference), RELATIVE_ERROR * reference)
