"""The cosine alignment against its definition and exact arithmetic."""

from __future__ import annotations

import exact_reference as exact
import mpmath
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from alignpref.metrics import CosineAlignment, cosine_matrix


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_cosine_matrix_is_accurate_for_any_magnitude(data):
    a, b = exact.rows(data.draw, 2, 3), exact.rows(data.draw, 2, 3)
    with np.errstate(all="raise", under="ignore"):
        cosines = cosine_matrix(a, b)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            u, v = [mpmath.mpf(t) for t in x], [mpmath.mpf(t) for t in y]  # exact: mpf holds any float
            norms = mpmath.sqrt(mpmath.fsum(t * t for t in u)) * mpmath.sqrt(mpmath.fsum(t * t for t in v))
            reference = 0.0 if norms == 0 else float(mpmath.fsum(p * q for p, q in zip(u, v, strict=True)) / norms)
            # Entries far below a row's largest become subnormal after scaling: a few 1e-16 absolute.
            assert abs(cosines[i, j] - reference) <= 1e-14, (x, y)


def test_cosine_matrix(rng):
    a, b = rng.standard_normal((3, 4)), rng.standard_normal((2, 4))
    expected = np.array([[x @ y / np.linalg.norm(x) / np.linalg.norm(y) for y in b] for x in a])
    np.testing.assert_allclose(cosine_matrix(a, b), expected)
    np.testing.assert_allclose(CosineAlignment().evaluate(a, a[0])[0], 1.0)
