"""Exact references for the numerics tests: rational reward gaps, then mpmath at 200 bits.

Every float64 is a dyadic rational, so ``beta (r_b - max r)`` is computed
exactly with :class:`fractions.Fraction`; the exponentials and logarithms are
then taken with mpmath at 200 bits, whose exponent range is unbounded (no
overflow or underflow). Gaps below ``-2000`` are left out of the sums: their
exponentials are below ``1e-868``, far under the 200-bit precision of a sum
that is at least 1. Nothing here calls alignpref.
"""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction

import hypothesis.strategies as st
import mpmath
import numpy as np

mpmath.mp.prec = 200

EPS = float(np.finfo(np.float64).eps)
FLOAT_MAX = float(np.finfo(np.float64).max)
_NEGLIGIBLE_GAP = Fraction(-2000)

#: Rewards from 5e-324 up to the largest float64, of both signs, with exact ties and small integers.
rewards = st.one_of(
    st.floats(-FLOAT_MAX, FLOAT_MAX, allow_nan=False, allow_infinity=False),
    st.sampled_from([0.0, 1.0, -1.0, 1e300, -1e300, 1e308, -1e308, FLOAT_MAX, -FLOAT_MAX, 5e-324, 1e-300]),
    st.integers(-3, 3).map(float),
)
#: Rationality coefficients up to 1e10 (the issue's range), down to 1e-300.
betas = st.one_of(st.sampled_from([1e10, 1.0, 1e-10]), st.floats(1e-300, 1e10))


def gaps(values: Sequence[float], beta: float) -> list[Fraction]:
    """Exact ``beta (v - max v)`` for each value."""
    exact = [Fraction(v) for v in values]
    top = max(exact)
    return [Fraction(beta) * (v - top) for v in exact]


def log_softmax(values: Sequence[float], beta: float) -> list[mpmath.mpf]:
    """``log softmax(beta * values)`` to 200 bits."""
    exact_gaps = gaps(values, beta)
    log_norm = mpmath.log(mpmath.fsum(_exp(g) for g in exact_gaps if g > _NEGLIGIBLE_GAP))
    return [_mpf(g) - log_norm for g in exact_gaps]


def softmax(values: Sequence[float], beta: float) -> list[mpmath.mpf]:
    return [mpmath.exp(value) for value in log_softmax(values, beta)]


def to_float(value: mpmath.mpf) -> float:
    """The float64 nearest to ``value`` (``-inf`` below the range)."""
    return float(value)


def log_tolerance(reference: mpmath.mpf, exact_gaps: Sequence[Fraction], answer: int) -> float:
    """Allowed ``|float64 result - reference|`` for the log-probability of ``answer`` in a row with these gaps.

    The float64 computation rounds each gap ``g`` (twice: the difference and
    the product by beta), so ``g_answer`` is off by up to ``2 eps |g|`` and each
    term ``e^g`` of the normalizer by a relative ``(|g| + 2) eps``: the
    normalizer's log is off by up to ``eps sum_b e^(g_b) (|g_b| + 2)``. Twice
    that, a rounding of the result, and an absolute ``1e-300`` for subnormals.
    """
    terms = sum(float(mpmath.exp(_mpf(g))) * (float(-g) + 2.0) for g in exact_gaps if g > Fraction(-745))
    return 4.0 * EPS * (float(-_mpf(exact_gaps[answer])) + terms + abs(float(reference))) + 1e-300


def assert_close_log(result: float, reference: mpmath.mpf, exact_gaps: Sequence[Fraction], answer: int) -> None:
    """``result`` is the float64 log-probability of ``reference``, or ``-inf`` where that is below the range."""
    rounded = to_float(reference)
    if rounded == -np.inf or result == -np.inf:
        # Only at the bottom of the float64 range, where the exact value may round either way.
        assert float(reference / FLOAT_MAX) < -(1 - 1e-12), (result, reference)
        assert result == -np.inf or result / FLOAT_MAX < -(1 - 1e-12), (result, reference)
        return
    assert abs(result - rounded) <= log_tolerance(reference, exact_gaps, answer), (result, rounded)


def _mpf(value: Fraction) -> mpmath.mpf:
    return mpmath.mpf(value.numerator) / value.denominator


def _exp(value: Fraction) -> mpmath.mpf:
    return mpmath.exp(_mpf(value))


def rows(draw: st.DrawFn, n_rows: int, length: int) -> np.ndarray:
    """A ``(n_rows, length)`` float64 array of :data:`rewards`, with repeated values likely."""
    pool = draw(st.lists(rewards, min_size=1, max_size=length + 1))
    picks = draw(st.lists(st.integers(0, len(pool) - 1), min_size=n_rows * length, max_size=n_rows * length))
    return np.array([pool[i] for i in picks], dtype=np.float64).reshape(n_rows, length)


@st.composite
def reward_batches(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Two batches of rewards of every magnitude on the same items, target queries over them, and beta."""
    k = draw(st.integers(2, 3))
    n_items = draw(st.integers(k, 4))
    values = rows(draw, draw(st.integers(2, 4)), n_items)
    split = draw(st.integers(1, values.shape[0] - 1))
    queries = draw(st.lists(st.permutations(range(n_items)).map(lambda p: list(p[:k])), min_size=1, max_size=3))
    return values[:split], values[split:], np.array(queries), draw(betas)
