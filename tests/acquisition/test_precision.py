"""Mixed precision: quadratic forms, their float32 error bounds against exact arithmetic, the rescoring."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignpref.acquisition.precision import PairwiseForm32, QuadraticForm, float32_gamma, rescore_contenders


def exact_pairwise_scores(F: np.ndarray, weights: np.ndarray, p: np.ndarray) -> list[Fraction]:
    """``q(x) / s + q(v - x) / (1 - s)`` with ``x = v * p``, in exact rational arithmetic on the float64 inputs."""
    exact_F = [[Fraction(value) for value in row] for row in F]
    v = [Fraction(value) for value in weights]
    scores = []
    for row in p:
        x = [v_i * Fraction(p_i) for v_i, p_i in zip(v, row, strict=True)]
        y = [v_i - x_i for v_i, x_i in zip(v, x, strict=True)]
        mass = sum(x)
        q_x = sum(x[i] * exact_F[i][j] * x[j] for i in range(len(x)) for j in range(len(x)))
        q_y = sum(y[i] * exact_F[i][j] * y[j] for i in range(len(y)) for j in range(len(y)))
        scores.append(q_x / mass + q_y / (1 - mass))
    return scores


def float32_pairwise_scores(form: PairwiseForm32, weights: np.ndarray, p: np.ndarray):
    """The scores and bounds of pi^f's float32 pairwise pass for rows ``x = fl32(v32 p)`` of one answer."""
    x = np.multiply(p, form.weights32, dtype=np.float32)
    q, s, c = form.products(x, np.empty((x.shape[0], form.n_columns), dtype=np.float32))
    # ||x - v p||_1 <= 3.001 u: the rounding of the product and the weights rounded toward zero.
    probability_error = 3.001 * 2.0**-24 + weights.shape[0] * 2.0**-149
    return form.scores(q, s, c), form.bound(q, s, c, probability_error, 0.0)


def less_likely(rng: np.random.Generator, weights: np.ndarray, n_rows: int, sharpness: float) -> np.ndarray:
    """``(n, M)`` answer probabilities of a query's less likely answer (``p . v <= 1/2``), some near 0."""
    p = 1.0 / (1.0 + np.exp(-sharpness * rng.standard_normal((n_rows, weights.shape[0]))))
    return np.where((p @ weights > 0.5)[:, None], 1.0 - p, p)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1e-3, 1.0, 1e4]),
    offset=st.sampled_from([0.0, 1.0, -50.0]),
    sharpness=st.sampled_from([0.5, 4.0, 30.0]),
    likely=st.booleans(),
    panel_width=st.sampled_from([2, 3, 160]),
)
def test_the_dense_float32_bound_holds_against_exact_arithmetic(seed, scale, offset, sharpness, likely, panel_width):
    rng = np.random.default_rng(seed)
    n_samples = 7
    F = scale * (offset + rng.standard_normal((n_samples, n_samples)))
    weights = rng.gamma(0.5, size=n_samples) + 1e-3
    weights /= weights.sum()
    p = less_likely(rng, weights, 12, sharpness)
    if likely:  # the pass may take the more likely answer (the one of higher mean reward): the bound still holds
        p = 1.0 - p
    form = PairwiseForm32.dense(F, weights, panel_width)  # F is not symmetric: the panels see (F + F^T) / 2
    scores, bound = float32_pairwise_scores(form, weights, p)
    exact = exact_pairwise_scores(F, weights, p)
    errors = [abs(Fraction(score) - reference) for score, reference in zip(scores, exact, strict=True)]
    # An infinite bound (a mass within 2^-10 of 1) sends the candidate to float64 rescoring.
    assert all(limit == np.inf or error <= Fraction(limit) for error, limit in zip(errors, bound, strict=True))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-3, 1.0, 1e4]), rank=st.integers(1, 3))
def test_the_factored_float32_bound_holds_against_exact_arithmetic(seed, scale, rank):
    rng = np.random.default_rng(seed)
    n_samples = 7
    A = -scale * np.abs(rng.standard_normal((n_samples, rank)))  # A <= 0 <= B, as the bound assumes
    B = np.abs(rng.standard_normal((n_samples, rank)))
    F = A @ B.T + B @ A.T
    weights = rng.dirichlet(np.ones(n_samples))
    p = less_likely(rng, weights, 12, 4.0)
    scores, bound = float32_pairwise_scores(PairwiseForm32.factored(A, B, weights), weights, p)
    exact = exact_pairwise_scores(F, weights, p)
    assert all(abs(Fraction(s) - e) <= Fraction(b) for s, e, b in zip(scores, exact, bound, strict=True))


def test_the_float32_forms_lose_digits_that_the_bound_covers(rng):
    """Negative control: float32 scores are not the float64 ones, so the bound tests above are not vacuous."""
    n_samples = 7
    F = 100.0 + rng.standard_normal((n_samples, n_samples))
    weights = np.full(n_samples, 1 / n_samples)
    p = less_likely(rng, weights, 12, 4.0)
    rounded, bound = float32_pairwise_scores(PairwiseForm32.dense(F, weights), weights, p)
    exact = np.array([float(score) for score in exact_pairwise_scores(F, weights, p)])
    error = np.abs(rounded - exact)
    assert error.max() > 1e3 * np.finfo(np.float64).eps * np.abs(exact).max()  # far beyond float64 rounding
    assert (error <= bound).all()


@pytest.mark.parametrize("panel_width", [1, 2, 5, 160])
def test_the_dense_panels_give_the_quadratic_form_masses_and_cross_terms(rng, panel_width):
    n_samples = 11
    F = rng.standard_normal((n_samples, n_samples)) + 3.0  # not symmetric
    weights = rng.dirichlet(np.ones(n_samples))
    form = PairwiseForm32.dense(F, weights, panel_width)
    assert len(form.panels) == min(16, max(1, round(n_samples / panel_width)))
    x = rng.random((6, n_samples)) * weights
    q, s, c = form.products(x.astype(np.float32), np.empty((6, form.n_columns), dtype=np.float32))
    G = F - form.shift
    np.testing.assert_allclose(q, np.einsum("ni,ij,nj->n", x, G, x), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(s, x.sum(axis=1), rtol=1e-5)
    np.testing.assert_allclose(c, x @ (G @ weights + G.T @ weights), rtol=1e-5, atol=1e-6)
    assert form.total == pytest.approx(weights @ G @ weights, rel=1e-12, abs=1e-12)


def test_float64_forms_are_the_quadratic_form(rng):
    A, B = rng.standard_normal((6, 2)), rng.standard_normal((6, 2))
    x = rng.random((5, 6))
    for F, form in ((A @ B.T, QuadraticForm.dense(A @ B.T)), (A @ B.T + B @ A.T, QuadraticForm.factored(A, B))):
        np.testing.assert_allclose(form(x, x.sum(axis=1)), np.einsum("ni,ij,nj->n", x, F, x), rtol=1e-13)
    shifted = QuadraticForm.dense(A @ B.T).to_float32()
    assert shifted.dtype == np.float32
    assert shifted.shift == pytest.approx(0.5 * ((A @ B.T).max() + (A @ B.T).min()))
    reference = np.einsum("ni,ij,nj->n", x, A @ B.T, x)
    np.testing.assert_allclose(shifted(x.astype(np.float32), x.sum(axis=1)), reference, rtol=1e-5)


def test_gamma_is_highams():
    assert float32_gamma(10) == pytest.approx(10 * 2.0**-24 / (1 - 10 * 2.0**-24), rel=1e-15)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_distinct=st.integers(1, 6))
def test_rescoring_gives_the_exact_best_candidates(seed, n_distinct):
    rng = np.random.default_rng(seed)
    exact = rng.integers(0, n_distinct, 40).astype(float)  # many ties, also at the best
    bound = rng.uniform(0.0, 1.5, 40)
    noisy = exact + bound * rng.uniform(-1.0, 1.0, 40)
    rescored: list[np.ndarray] = []

    def rescore(rows: np.ndarray) -> np.ndarray:
        rescored.append(rows)
        return exact[rows]

    scores = rescore_contenders(noisy.copy(), bound, rescore)
    best = np.flatnonzero(exact == exact.max())
    np.testing.assert_array_equal(np.flatnonzero(scores == scores.max()), best)
    assert len(rescored) == 1
    assert set(best) <= set(rescored[0])


@pytest.mark.parametrize(
    ("function", "low", "high"),
    [
        (np.exp, -87.0, 88.0),  # normal results: exp(-|m|), exp of the float32 rewards (|value| <= 40)
        (np.log, 1.0, 2.0),  # log(1 + t), t = exp(-|m|) in [0, 1] (pi^MI's answer entropies)
        (np.log, 1e-30, 1e30),
        (np.tanh, -20.0, 20.0),  # tanh of the halved margins (pi^MI's mean answer); beyond, +-1 exactly
    ],
)
def test_float32_functions_are_as_accurate_as_the_bounds_assume(function, low, high):
    """The rigorous float32 bounds take numpy's float32 ``exp``, ``log`` and ``tanh`` to within
    ``FLOAT32_FUNCTION_ULPS`` units in the last place (the precision module doc): on this CPU's dispatch,
    every one of 2 million inputs spread over their range (and the float32 numbers next to 0 and 1)."""
    from alignpref.acquisition.precision import FLOAT32_FUNCTION_ULPS

    grid = np.geomspace(low, high, 2_000_000) if low > 0 else np.linspace(low, high, 2_000_000)
    inputs = np.concatenate([grid, np.nextafter(np.float32(1.0), np.float32(2.0)) + np.arange(1000) * 2.0**-23])
    inputs = np.unique(inputs.astype(np.float32))
    computed = function(inputs).astype(np.float64)
    reference = function(inputs.astype(np.float64))  # float64: within 2^-29 of a float32 ulp of the exact value
    normal = np.abs(reference) >= np.finfo(np.float32).tiny
    ulps = np.abs(computed - reference)[normal] / np.spacing(np.abs(reference[normal]).astype(np.float32)).astype(
        np.float64
    )
    assert ulps.max() <= FLOAT32_FUNCTION_ULPS, f"{function.__name__}: {ulps.max():.2f} ulps"
