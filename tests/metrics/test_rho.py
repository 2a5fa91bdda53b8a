"""f^rho against its definition and exact arithmetic."""

from __future__ import annotations

import exact_reference as exact
import mpmath
import numpy as np
from hypothesis import given, settings

from alignpref.metrics import rho_matrix, rho_projection
from alignpref.metrics._distances import RELATIVE_ERROR


def test_rho_matrix_matches_its_definition(rng):
    a, b = rng.standard_normal((5, 8)), rng.standard_normal((3, 8))
    expected = np.array(
        [[-np.linalg.norm(np.exp(x) / np.exp(x).sum() - np.exp(y) / np.exp(y).sum()) for y in b] for x in a]
    )
    np.testing.assert_allclose(rho_matrix(a, b), expected, rtol=1e-7, atol=1e-10)
    scaled = rho_matrix(a, b, beta=3.0)
    np.testing.assert_allclose(scaled, rho_matrix(3.0 * a, 3.0 * b), rtol=1e-12)


def test_rho_of_a_reward_with_itself_is_zero(rng):
    a = rng.standard_normal((4, 30))
    assert np.abs(np.diag(rho_matrix(a, a))).max() < 1e-7
    assert (rho_matrix(a, a) >= -np.sqrt(2)).all()


@settings(max_examples=150, deadline=None)
@given(batches=exact.reward_batches())
def test_rho_matrix_matches_exact_arithmetic_for_any_finite_rewards(batches):
    a, b, _, beta = batches
    with np.errstate(all="raise", under="ignore"):
        F = rho_matrix(a, b, beta)
        projection = rho_projection(a, beta)
    assert np.isfinite(F).all()
    assert (F <= 0).all()
    assert (-np.sqrt(2) - 1e-15 <= F).all()
    rho_a = [exact.softmax(x, beta) for x in a]
    rho_b = [exact.softmax(y, beta) for y in b]
    for i, p in enumerate(rho_a):
        np.testing.assert_allclose(projection[i], [float(v) for v in p], rtol=1e-12, atol=1e-300)
        for j, q in enumerate(rho_b):
            distance = float(mpmath.sqrt(mpmath.fsum((x - y) ** 2 for x, y in zip(p, q, strict=True))))
            # The documented bound of row_distances, plus the rounding of the probabilities themselves.
            assert abs(-F[i, j] - distance) <= RELATIVE_ERROR * distance + 1e-13


def test_the_rho_distance_of_a_reward_with_itself_is_exactly_zero(rng):
    a = rng.standard_normal((40, 100))
    a[7] = a[3]  # a resampled particle: the same reward at two positions
    F = rho_matrix(a, a)
    np.testing.assert_array_equal(np.diag(F), 0.0)  # was -1e-8 from |x|^2 + |y|^2 - 2 x.y
    assert F[3, 7] == 0.0
    assert F[7, 3] == 0.0
    assert rho_matrix(a, a[::-1].copy())[3, 32] == 0.0  # equal rows of two different arrays
