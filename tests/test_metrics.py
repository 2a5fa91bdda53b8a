"""Alignment metrics: definitions, identities of EPIC, numerical range."""

from __future__ import annotations

from fractions import Fraction

import exact_reference as exact
import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import alignpref as ap
from alignpref.errors import InvalidInputError
from alignpref.metrics import (
    CosineAlignment,
    EPICAlignment,
    LinearTransitionReward,
    LogLikelihoodAlignment,
    NextStateReward,
    RhoAlignment,
    TargetDomain,
    Transitions,
    build_metric,
    canonically_shaped_rewards,
    cosine_matrix,
    epic_distance_matrix,
    loglikelihood_matrix,
    rho_matrix,
    rho_projection,
)
from alignpref.metrics._distances import RELATIVE_ERROR, row_distances


def loglikelihood_slow(a: np.ndarray, b: np.ndarray, queries: np.ndarray, beta: float) -> np.ndarray:
    def g(scorer, chooser):
        total = 0.0
        for query in queries:
            preferred = query[int(np.argmax(chooser[query]))]
            logits = beta * scorer[query]
            total += beta * scorer[preferred] - np.log(np.sum(np.exp(logits - logits.max()))) - logits.max()
        return total

    return np.array([[g(x, y) + g(y, x) for y in b] for x in a])


@pytest.mark.parametrize("k", [2, 3])
def test_loglikelihood_matrix_matches_its_definition(rng, k):
    a, b = rng.standard_normal((6, 10)), rng.standard_normal((4, 10))
    queries = ap.all_queries(10, k)[:25]
    np.testing.assert_allclose(
        loglikelihood_matrix(a, b, queries, 2.0), loglikelihood_slow(a, b, queries, 2.0), rtol=1e-12
    )


def test_loglikelihood_matrix_is_symmetric_and_chunk_free(rng, monkeypatch):
    a = rng.standard_normal((7, 12))
    queries = ap.all_queries(12)
    full = loglikelihood_matrix(a, a, queries, 1.0)
    np.testing.assert_allclose(full, full.T)
    assert (full <= 0).all()
    monkeypatch.setattr("alignpref.metrics.loglikelihood._BLOCK_ENTRIES", 20)
    np.testing.assert_allclose(loglikelihood_matrix(a, a, queries, 1.0), full, rtol=1e-12)


def test_loglikelihood_factors_reproduce_the_matrix(rng):
    items = rng.standard_normal((15, 4))
    params = rng.standard_normal((50, 4))
    metric = LogLikelihoodAlignment(ap.LinearReward(), items, ap.all_queries(15)[::9], 2.5)  # 12 queries, rank 24
    A, B = metric.factors(params)
    assert A.shape == B.shape == (50, 24) and (A <= 0).all() and (B >= 0).all()
    np.testing.assert_allclose(A @ B.T + B @ A.T, metric.matrix(params, params), rtol=1e-12)
    assert metric.factors(params[:40]) is None  # 2 r >= M: the dense matrix is as cheap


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


@settings(max_examples=40, deadline=None)
@given(magnitude=st.floats(1.0, 1e4), seed=st.integers(0, 2**32 - 1))
def test_rho_and_loglikelihood_stay_finite_for_large_rewards(magnitude, seed):
    generator = np.random.default_rng(seed)
    a, b = magnitude * generator.standard_normal((4, 9)), magnitude * generator.standard_normal((5, 9))
    assert np.isfinite(rho_matrix(a, b)).all()
    assert np.isfinite(loglikelihood_matrix(a, b, ap.all_queries(9), beta=10.0)).all()


def test_reward_of_magnitude_1e4_gives_finite_metrics():
    a = np.array([[1e4, -1e4, 0.0], [-1e4, 1e4, 5e3]])
    assert np.isfinite(rho_matrix(a, a)).all()
    ll = loglikelihood_matrix(a, a, ap.all_queries(3), 1.0)
    assert np.isfinite(ll).all() and ll.min() < -1e3  # opposite rankings are maximally unlikely, yet finite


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
            reference = 0.0 if norms == 0 else float(mpmath.fsum(p * q for p, q in zip(u, v)) / norms)
            # Entries far below a row's largest become subnormal after scaling: a few 1e-16 absolute.
            assert abs(cosines[i, j] - reference) <= 1e-14, (x, y)


def test_cosine_matrix(rng):
    a, b = rng.standard_normal((3, 4)), rng.standard_normal((2, 4))
    expected = np.array([[x @ y / np.linalg.norm(x) / np.linalg.norm(y) for y in b] for x in a])
    np.testing.assert_allclose(cosine_matrix(a, b), expected)
    np.testing.assert_allclose(CosineAlignment().evaluate(a, a[0])[0], 1.0)


# ----------------------------------------------------------------------- EPIC
STATE_DIM, ACTION_DIM = 3, 2


def _transitions(rng, n):
    return Transitions(
        rng.standard_normal((n, STATE_DIM)), rng.standard_normal((n, ACTION_DIM)), rng.standard_normal((n, STATE_DIM))
    )


def _nonlinear_reward(params, transitions):
    """A transition reward that uses s, a and s' nonlinearly; params (M, 3)."""
    s, a, s_next = transitions.states, transitions.actions, transitions.next_states
    return (
        params[:, :1] * np.tanh(s_next @ np.array([1.0, -0.5, 0.3]))[None, :]
        + params[:, 1:2] * (a**2).sum(axis=1)[None, :]
        + params[:, 2:3] * np.sin(s[:, 0] * s_next[:, 1])[None, :]
    )


def _epic(rng, reward, discount=0.9, n=200, m=50):
    coverage = _transitions(rng, n)
    return EPICAlignment(
        reward, coverage, rng.standard_normal((m, STATE_DIM)), rng.standard_normal((m, ACTION_DIM)), discount
    )


def _shaped(reward, potential, discount, scale=1.0):
    def shaped(params, transitions):
        return (
            scale * reward(params, transitions)
            + discount * potential(transitions.next_states)
            - potential(transitions.states)
        )

    return shaped


def test_epic_is_invariant_to_potential_shaping_and_positive_scaling(rng):
    params = rng.standard_normal((6, 3))
    metric = _epic(rng, _nonlinear_reward)
    potential = lambda states: np.cos(states @ np.array([0.7, 1.1, -2.0])) + states[:, 0] ** 3
    shaped = _shaped(_nonlinear_reward, potential, metric.discount, scale=3.5)
    canonical = canonically_shaped_rewards(
        _nonlinear_reward, params, metric.coverage, metric.state_samples, metric.action_samples, metric.discount
    )
    canonical_shaped = canonically_shaped_rewards(
        shaped, params, metric.coverage, metric.state_samples, metric.action_samples, metric.discount
    )
    np.testing.assert_allclose(canonical_shaped, 3.5 * canonical, rtol=1e-9, atol=1e-9)
    distances = epic_distance_matrix(canonical, canonical_shaped)
    np.testing.assert_allclose(np.diag(distances), 0.0, atol=1e-7)


def test_epic_of_a_reward_and_its_negation_is_one(rng):
    metric = _epic(rng, _nonlinear_reward)
    params = rng.standard_normal((5, 3))
    np.testing.assert_allclose(np.diag(metric.distance_matrix(params, -params)), 1.0, atol=1e-12)


def test_epic_is_a_symmetric_pseudometric_in_the_unit_interval(rng):
    metric = _epic(rng, _nonlinear_reward)
    params = rng.standard_normal((30, 3))
    distances = metric.distance_matrix(params, params)
    assert (distances >= 0).all() and (distances <= 1).all()
    np.testing.assert_allclose(distances, distances.T, atol=1e-12)
    np.testing.assert_allclose(np.diag(distances), 0.0, atol=1e-7)
    # Triangle inequality over every triple of these random rewards.
    slack = distances[:, None, :] + distances[None, :, :] - distances[:, :, None]
    assert slack.min() >= -1e-9


def test_epic_of_a_next_state_reward_is_the_pearson_distance_over_coverage_states(rng):
    goal_like = lambda params, states: -np.linalg.norm(states[None, :, :] - params[:, None, :], axis=2)
    coverage = _transitions(rng, 150)
    state_samples, action_samples = rng.standard_normal((40, STATE_DIM)), rng.standard_normal((40, ACTION_DIM))
    reduced = EPICAlignment(NextStateReward(goal_like), coverage, state_samples, action_samples, 0.95)
    general = EPICAlignment(lambda p, t: goal_like(p, t.next_states), coverage, state_samples, action_samples, 0.95)
    params = rng.standard_normal((8, STATE_DIM))
    on_states = goal_like(params, coverage.next_states)
    pearson = np.sqrt((1 - np.corrcoef(on_states)) / 2)
    np.testing.assert_allclose(reduced.distance_matrix(params, params), pearson, atol=1e-7)
    np.testing.assert_allclose(general.distance_matrix(params, params), pearson, atol=1e-7)


def test_linear_closed_form_equals_the_sample_formula(rng):
    def features(transitions):
        s, a, s_next = transitions.states, transitions.actions, transitions.next_states
        return np.column_stack([s_next[:, 0], a[:, 1] * s[:, 2], np.tanh(s_next[:, 1] - s[:, 1]), a[:, 0] ** 2])

    closed = _epic(rng, LinearTransitionReward(features))
    general = EPICAlignment(
        lambda p, t: p @ features(t).T, closed.coverage, closed.state_samples, closed.action_samples, closed.discount
    )
    a, b = rng.standard_normal((9, 4)), rng.standard_normal((6, 4))
    np.testing.assert_allclose(closed.canonical_rewards(a), general.canonical_rewards(a), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(closed.distance_matrix(a, b), general.distance_matrix(a, b), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(closed.matrix(a, b), -closed.distance_matrix(a, b))


def test_general_canonicalization_is_blocked_without_changing_values(rng, monkeypatch):
    metric = _epic(rng, _nonlinear_reward, n=40, m=10)
    params = rng.standard_normal((25, 3))
    whole = metric.canonical_rewards(params)
    monkeypatch.setattr("alignpref.metrics.epic._BLOCK_ENTRIES", 800)  # one parameter row per block
    np.testing.assert_allclose(metric.canonical_rewards(params), whole, rtol=1e-13)


def test_epic_rejects_bad_transitions(rng):
    with pytest.raises(InvalidInputError, match="next_states"):
        Transitions(np.zeros((3, 2)), np.zeros((3, 1)), np.zeros((3, 4)))
    with pytest.raises(InvalidInputError, match="actions"):
        Transitions(np.zeros((3, 2)), np.zeros((2, 1)), np.zeros((3, 2)))
    coverage = _transitions(rng, 10)
    with pytest.raises(InvalidInputError, match="state_samples"):
        EPICAlignment(_nonlinear_reward, coverage, np.zeros((1, STATE_DIM)), np.zeros((1, ACTION_DIM)))
    with pytest.raises(InvalidInputError, match="discount"):
        EPICAlignment(_nonlinear_reward, coverage, np.zeros((4, STATE_DIM)), np.zeros((4, ACTION_DIM)), discount=1.5)


# ------------------------------------------------------------ metric objects
def test_metric_objects_evaluate_samples_against_the_truth(rng):
    items = rng.standard_normal((20, 4))
    queries = ap.all_queries(20)[:40]
    samples, truth = rng.standard_normal((7, 4)), rng.standard_normal(4)
    ll = LogLikelihoodAlignment(ap.LinearReward(), items, queries, 2.0)
    np.testing.assert_allclose(
        ll.evaluate(samples, truth),
        loglikelihood_matrix(samples @ items.T, (truth @ items.T)[None], queries, 2.0)[:, 0],
    )
    rho = RhoAlignment(ap.LinearReward(), items, beta=0.5)
    np.testing.assert_allclose(
        rho.evaluate(samples, truth), rho_matrix(samples @ items.T, (truth @ items.T)[None], 0.5)[:, 0]
    )
    weights = np.full(7, 1 / 7)
    assert rho.expected(samples, weights, truth) == pytest.approx(rho.evaluate(samples, truth).mean())


def test_build_metric_explains_what_is_missing():
    with pytest.raises(InvalidInputError, match="target"):
        build_metric("rho", ap.LinearReward(), None, 1.0)
    with pytest.raises(InvalidInputError, match="queries"):
        build_metric("ll", ap.LinearReward(), TargetDomain(items=np.zeros((3, 2))), 1.0)
    with pytest.raises(InvalidInputError, match="epic"):
        build_metric("epic", ap.LinearReward(), TargetDomain(items=np.zeros((3, 2))), 1.0)
    with pytest.raises(InvalidInputError, match="unknown metric"):
        build_metric("kl", ap.LinearReward(), None, 1.0)


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: loglikelihood_matrix(np.ones((2, 3)), np.ones((2, 4)), [[0, 1]], 1.0), "rewards_b"),
        (lambda: loglikelihood_matrix(np.ones((2, 3)), np.ones((2, 3)), [[0, 1]], 0.0), "beta"),
        (lambda: loglikelihood_matrix(np.ones((2, 3)), np.ones((2, 3)), [[0, 7]], 1.0), "queries"),
        (lambda: loglikelihood_matrix(np.full((2, 3), np.nan), np.ones((2, 3)), [[0, 1]], 1.0), "rewards_a"),
        (lambda: rho_matrix(np.ones((2, 3)), np.ones((2, 4))), "rewards_b"),
        (lambda: rho_matrix(np.ones((2, 3)), np.ones((2, 3)), beta=-2.0), "beta"),
        (lambda: rho_matrix(np.ones(3), np.ones((2, 3))), "rewards_a"),
        (lambda: epic_distance_matrix(np.ones((2, 3)), np.ones((2, 3)), weights=np.ones(2)), "weights"),
        (lambda: cosine_matrix(np.ones((2, 3)), np.ones((2, 2))), "params_b"),
    ],
)
def test_bad_input_is_named(call, argument):
    with pytest.raises(InvalidInputError) as error:
        call()
    assert error.value.argument == argument


# ------------------------------------------------------------ any magnitude (issue 11, item 9)
@st.composite
def reward_batches(draw):
    """Two batches of rewards of every magnitude on the same items, target queries over them, and beta."""
    k = draw(st.integers(2, 3))
    n_items = draw(st.integers(k, 4))
    values = exact.rows(draw, draw(st.integers(2, 4)), n_items)
    split = draw(st.integers(1, values.shape[0] - 1))
    queries = draw(st.lists(st.permutations(range(n_items)).map(lambda p: list(p[:k])), min_size=1, max_size=3))
    return values[:split], values[split:], np.array(queries), draw(exact.betas)


@settings(max_examples=150, deadline=None)
@given(batches=reward_batches())
def test_loglikelihood_matrix_matches_exact_arithmetic_for_any_finite_rewards(batches):
    a, b, queries, beta = batches
    with np.errstate(all="raise", under="ignore"):
        F = loglikelihood_matrix(a, b, queries, beta)
    assert not np.isnan(F).any() and (F <= 0).all()

    def g(scorer, chooser):
        terms, bound = [], 0.0
        for query in queries:
            preferred = int(np.argmax(chooser[query]))  # ties: the first item of the query
            reference, gaps = exact.log_softmax(scorer[query], beta), exact.gaps(scorer[query], beta)
            terms.append(reference[preferred])
            bound += exact.log_tolerance(reference[preferred], gaps, preferred)
        return terms, bound

    for i, x in enumerate(a):
        for j, y in enumerate(b):
            forward, backward = g(x, y), g(y, x)
            total = mpmath.fsum(forward[0] + backward[0])
            if exact.to_float(total) == -np.inf or F[i, j] == -np.inf:
                assert float(total / exact.FLOAT_MAX) < -(1 - 1e-12) and F[i, j] / exact.FLOAT_MAX < -(1 - 1e-12)
            else:
                bound = forward[1] + backward[1] + 4 * exact.EPS * 2 * len(queries) * abs(float(total))
                assert abs(F[i, j] - exact.to_float(total)) <= bound


@settings(max_examples=150, deadline=None)
@given(batches=reward_batches())
def test_rho_matrix_matches_exact_arithmetic_for_any_finite_rewards(batches):
    a, b, _, beta = batches
    with np.errstate(all="raise", under="ignore"):
        F = rho_matrix(a, b, beta)
        projection = rho_projection(a, beta)
    assert np.isfinite(F).all() and (F <= 0).all() and (F >= -np.sqrt(2) - 1e-15).all()
    rho_a = [exact.softmax(x, beta) for x in a]
    rho_b = [exact.softmax(y, beta) for y in b]
    for i, p in enumerate(rho_a):
        np.testing.assert_allclose(projection[i], [float(v) for v in p], rtol=1e-12, atol=1e-300)
        for j, q in enumerate(rho_b):
            distance = float(mpmath.sqrt(mpmath.fsum((x - y) ** 2 for x, y in zip(p, q, strict=True))))
            # The documented bound of row_distances, plus the rounding of the probabilities themselves.
            assert abs(-F[i, j] - distance) <= RELATIVE_ERROR * distance + 1e-13


def test_the_issues_examples_are_finite_and_exact():
    # Were NaN: beta * 1e308 overflows, and inf - inf is NaN.
    second = 1 / (1 + np.exp(-10.0))  # rho of [0, 1] at beta 10 is (1 - second, second); of [1e308, 0], (1, 0)
    assert rho_matrix([[1e308, 0]], [[0, 1]], 10)[0, 0] == pytest.approx(-np.sqrt(2) * second, rel=1e-14)
    assert loglikelihood_matrix([[1e308, 0]], [[1e308, 0]], [[0, 1]], 10)[0, 0] == 0.0
    # The exact value, -10 * 1e308, is beyond the range: -inf, the float64 rounding, not NaN.
    assert loglikelihood_matrix([[1e308, 0]], [[0, 1]], [[0, 1]], 10)[0, 0] == -np.inf


# ------------------------------------------------- distances without cancellation (issue 11, item 12)
def _exact_distances(x, y):
    def distance(u, v):
        return float(mpmath.sqrt(mpmath.fsum((Fraction(p) - Fraction(q)) ** 2 for p, q in zip(u, v, strict=True))))

    return np.array([[distance(u, v) for v in y] for u in x])


def test_the_rho_distance_of_a_reward_with_itself_is_exactly_zero(rng):
    a = rng.standard_normal((40, 100))
    a[7] = a[3]  # a resampled particle: the same reward at two positions
    F = rho_matrix(a, a)
    np.testing.assert_array_equal(np.diag(F), 0.0)  # was -1e-8 from |x|^2 + |y|^2 - 2 x.y
    assert F[3, 7] == 0.0 and F[7, 3] == 0.0
    assert rho_matrix(a, a[::-1].copy())[3, 32] == 0.0  # equal rows of two different arrays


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
    assert (distances[same] == 0.0).all() and (distances[~same] > 0.1).all()
    cross = row_distances(x, shifted[which_y])
    reference = _exact_distances(distinct, shifted)[which_x][:, which_y]
    np.testing.assert_array_less(np.abs(cross - reference), RELATIVE_ERROR * reference)


# ------------------------------------------------ EPIC of degenerate rewards (issue 11, item 12)
def _shaping_features(discount):
    """Features of transitions: 0 a pure shaping term ``gamma phi(s') - phi(s)``, 1 and 2 genuine rewards."""

    def potential(states):
        return np.sin(3 * states[:, 0]) + states[:, 1] ** 2

    def features(t):
        shaping = discount * potential(t.next_states) - potential(t.states)
        return np.column_stack([shaping, t.actions[:, 0] * t.next_states[:, 2], np.tanh(t.states[:, 1])])

    return features


def _three_paths(rng, discount=0.9):
    features = _shaping_features(discount)
    coverage = _transitions(rng, 200)
    samples = rng.standard_normal((50, STATE_DIM)), rng.standard_normal((50, ACTION_DIM))
    general = EPICAlignment(lambda p, t: p @ features(t).T, coverage, *samples, discount)
    linear = EPICAlignment(LinearTransitionReward(features), coverage, *samples, discount)
    return general, linear


@pytest.mark.parametrize("path", ["general", "linear"])
def test_a_pure_shaping_reward_is_constant_at_distance_sqrt_half_from_everything(rng, path):
    metric = dict(zip(["general", "linear"], _three_paths(rng), strict=True))[path]
    shaping = np.array([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    references = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    assert np.abs(metric.canonical_rewards(shaping)).max() < 1e-13  # rounding noise, not zero
    # Were 0.54 to 0.77 on the general path and 0 or 0.67 on the linear one.
    np.testing.assert_allclose(metric.distance_matrix(shaping, references), np.sqrt(0.5), rtol=1e-15)
    np.testing.assert_allclose(metric.distance_matrix(shaping, shaping), np.sqrt(0.5), rtol=1e-15)


def test_epic_distance_matrix_takes_the_canonicalizations_noise_bound(rng):
    general, _ = _three_paths(rng)
    params = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    canonical, noise = canonically_shaped_rewards(
        general.transition_reward, params, general.coverage, general.state_samples, general.action_samples, 0.9,
        return_noise=True,
    )  # fmt: skip
    assert noise.shape == (2,) and (noise > np.abs(canonical[0]).std()).all()
    distances = epic_distance_matrix(canonical, canonical, noise_a=noise, noise_b=noise)
    np.testing.assert_allclose(distances[0], np.sqrt(0.5), rtol=1e-15)
    assert distances[1, 1] == 0.0
    with pytest.raises(InvalidInputError, match="noise_a"):
        epic_distance_matrix(canonical, canonical, noise_a=[1.0])


def test_a_small_genuine_reward_on_top_of_shaping_is_not_taken_for_noise(rng):
    general, linear = _three_paths(rng)
    # Shaping of scale 1 plus 1e-6 times a genuine reward: EPIC sees the genuine reward only.
    params = np.array([[1.0, 1e-6, 0.0], [0.0, 1.0, 0.0]])
    for metric in (general, linear):
        assert metric.distance_matrix(params, params)[0, 1] < 1e-9


@pytest.mark.parametrize("path", ["general", "linear"])
def test_equivalent_rewards_are_at_distance_zero_not_1e_8(rng, path):
    metric = dict(zip(["general", "linear"], _three_paths(rng), strict=True))[path]
    params = rng.standard_normal((6, 3))
    equivalent = 2.5 * params + np.array([1.7, 0.0, 0.0])  # positive scaling plus shaping
    distances = metric.distance_matrix(params, equivalent)
    assert np.abs(np.diag(distances)).max() < 1e-13  # sqrt((1 - corr) / 2) gave about 1e-8
    np.testing.assert_array_equal(np.diag(metric.distance_matrix(params, params)), 0.0)


# ------------------------------------------------ EPIC with exact expectations (issue 11, item 13)
N_STATES, N_ACTIONS, DISCOUNT = 4, 3, 0.8


def _tabular_world(rng):
    """A small tabular MDP: reward tables ``R_w = sum_k w_k T_k``, distributions, and the coverage of all triples."""
    tables = rng.standard_normal((3, N_STATES, N_ACTIONS, N_STATES))
    state_probability = np.array([0.1, 0.4, 0.2, 0.3])
    action_probability = np.array([0.5, 0.3, 0.2])
    kernel = rng.dirichlet(np.ones(N_STATES), size=(N_STATES, N_ACTIONS))  # T(s' | s, a)
    triples = np.array([(s, a, t) for s in range(N_STATES) for a in range(N_ACTIONS) for t in range(N_STATES)])
    s, a, t = triples.T
    coverage_probability = state_probability[s] * action_probability[a] * kernel[s, a, t]
    coverage_probability[3] = 0.0  # a transition the coverage never visits
    coverage_probability /= coverage_probability.sum()
    coverage = Transitions(triples[:, :1] * 1.0, triples[:, 1:2] * 1.0, triples[:, 2:] * 1.0)
    return tables, state_probability, action_probability, coverage_probability, coverage, triples


def _table_reward(tables):
    def reward(params, transitions):
        s, a, t = (x[:, 0].astype(int) for x in (transitions.states, transitions.actions, transitions.next_states))
        return params @ tables[:, s, a, t]

    return reward


def tabular_epic_slow(table_x, table_y, state_probability, action_probability, coverage, coverage_probability):
    """EPIC straight from its definition, with loops over the finite distributions."""

    def canonical(table):
        out = {}
        for s, a, t in coverage:
            next_term = sum(
                action_probability[b] * state_probability[u] * table[t, b, u]
                for b in range(N_ACTIONS)
                for u in range(N_STATES)
            )
            current_term = sum(
                action_probability[b] * state_probability[u] * table[s, b, u]
                for b in range(N_ACTIONS)
                for u in range(N_STATES)
            )
            mean_term = sum(
                state_probability[v] * action_probability[b] * state_probability[u] * table[v, b, u]
                for v in range(N_STATES)
                for b in range(N_ACTIONS)
                for u in range(N_STATES)
            )
            out[(s, a, t)] = table[s, a, t] + DISCOUNT * next_term - current_term - DISCOUNT * mean_term
        return [out[tuple(triple)] for triple in coverage]

    x, y = canonical(table_x), canonical(table_y)
    mean_x = sum(p * v for p, v in zip(coverage_probability, x, strict=True))
    mean_y = sum(p * v for p, v in zip(coverage_probability, y, strict=True))
    covariance = sum(p * (u - mean_x) * (v - mean_y) for p, u, v in zip(coverage_probability, x, y, strict=True))
    variance_x = sum(p * (u - mean_x) ** 2 for p, u in zip(coverage_probability, x, strict=True))
    variance_y = sum(p * (v - mean_y) ** 2 for p, v in zip(coverage_probability, y, strict=True))
    correlation = covariance / np.sqrt(variance_x * variance_y)
    return np.sqrt((1 - correlation) / 2)


def test_weighted_samples_give_the_exact_tabular_epic(rng):
    tables, state_p, action_p, coverage_p, coverage, triples = _tabular_world(rng)
    params = rng.standard_normal((5, 3))
    states, actions = np.arange(N_STATES, dtype=float)[:, None], np.arange(N_ACTIONS, dtype=float)[:, None]
    settings = {"coverage_weights": coverage_p, "state_weights": state_p, "action_weights": action_p}
    general = EPICAlignment(_table_reward(tables), coverage, states, actions, DISCOUNT, **settings)

    def one_hot_features(transitions):
        s, a, t = (x[:, 0].astype(int) for x in (transitions.states, transitions.actions, transitions.next_states))
        return tables[:, s, a, t].T

    linear = EPICAlignment(LinearTransitionReward(one_hot_features), coverage, states, actions, DISCOUNT, **settings)
    reward_tables = np.einsum("mk,ksat->msat", params, tables)
    def slow(x, y):
        return tabular_epic_slow(x, y, state_p, action_p, triples, coverage_p)

    reference = np.array([[slow(x, y) for y in reward_tables] for x in reward_tables])
    np.testing.assert_allclose(general.distance_matrix(params, params), reference, rtol=0, atol=1e-12)
    np.testing.assert_allclose(linear.distance_matrix(params, params), reference, rtol=0, atol=1e-12)


def test_weighted_next_state_rewards_are_exact_too(rng):
    tables, state_p, action_p, coverage_p, coverage, triples = _tabular_world(rng)
    values = rng.standard_normal((4, N_STATES))  # g_w(s') for 4 rewards
    states, actions = np.arange(N_STATES, dtype=float)[:, None], np.arange(N_ACTIONS, dtype=float)[:, None]
    metric = EPICAlignment(
        NextStateReward(lambda params, s: params @ np.eye(N_STATES)[:, s[:, 0].astype(int)]),
        coverage, states, actions, DISCOUNT,
        coverage_weights=coverage_p, state_weights=state_p, action_weights=action_p,
    )  # fmt: skip
    as_tables = [np.broadcast_to(g[None, None, :], (N_STATES, N_ACTIONS, N_STATES)) for g in values]
    reference = np.array(
        [[tabular_epic_slow(x, y, state_p, action_p, triples, coverage_p) for y in as_tables] for x in as_tables]
    )
    np.testing.assert_allclose(metric.distance_matrix(values, values), reference, rtol=0, atol=1e-12)


def test_weights_equal_repeated_samples(rng):
    tables, _, _, coverage_p, coverage, _ = _tabular_world(rng)
    params = rng.standard_normal((4, 3))
    states, actions = np.arange(N_STATES, dtype=float)[:, None], np.arange(N_ACTIONS, dtype=float)[:, None]
    weighted = EPICAlignment(
        _table_reward(tables), coverage, states, actions, DISCOUNT, coverage_p,
        state_weights=[0.5, 0.25, 0.25, 0.0], action_weights=[2 / 3, 1 / 3, 0.0],
    )  # fmt: skip
    repeated = EPICAlignment(
        _table_reward(tables), coverage, states[[0, 0, 1, 2]], actions[[0, 0, 1]], DISCOUNT, coverage_p,
        state_weights=np.full(4, 0.25), action_weights=np.full(3, 1 / 3),
    )  # fmt: skip
    np.testing.assert_allclose(weighted.canonical_rewards(params), repeated.canonical_rewards(params), rtol=1e-12)
    np.testing.assert_allclose(
        weighted.distance_matrix(params, params), repeated.distance_matrix(params, params), atol=1e-13
    )


def test_weighted_expectations_keep_shaping_invariance(rng):
    tables, state_p, action_p, coverage_p, coverage, _ = _tabular_world(rng)
    potential = rng.standard_normal(N_STATES)

    def shaped(params, transitions):
        s, t = transitions.states[:, 0].astype(int), transitions.next_states[:, 0].astype(int)
        return 2.0 * _table_reward(tables)(params, transitions) + DISCOUNT * potential[t] - potential[s]

    states, actions = np.arange(N_STATES, dtype=float)[:, None], np.arange(N_ACTIONS, dtype=float)[:, None]
    settings = {"coverage_weights": coverage_p, "state_weights": state_p, "action_weights": action_p}
    plain = EPICAlignment(_table_reward(tables), coverage, states, actions, DISCOUNT, **settings)
    shaped_metric = EPICAlignment(shaped, coverage, states, actions, DISCOUNT, **settings)
    params = rng.standard_normal((3, 3))
    np.testing.assert_allclose(
        shaped_metric.canonical_rewards(params), 2.0 * plain.canonical_rewards(params), atol=1e-12
    )


def test_bad_sample_weights_are_named(rng):
    coverage = _transitions(rng, 10)
    states, actions = rng.standard_normal((4, STATE_DIM)), rng.standard_normal((3, ACTION_DIM))
    with pytest.raises(InvalidInputError, match="state_weights"):
        EPICAlignment(_nonlinear_reward, coverage, states, actions, state_weights=np.ones(4))
    with pytest.raises(InvalidInputError, match="action_weights"):
        EPICAlignment(_nonlinear_reward, coverage, states, actions, action_weights=[0.5, 0.5])
    with pytest.raises(InvalidInputError, match="action_samples"):
        EPICAlignment(_nonlinear_reward, coverage, states, actions)  # Monte Carlo samples come in pairs


def test_exact_expectations_are_blocked_without_changing_values(rng, monkeypatch):
    tables, state_p, action_p, coverage_p, coverage, _ = _tabular_world(rng)
    states, actions = np.arange(N_STATES, dtype=float)[:, None], np.arange(N_ACTIONS, dtype=float)[:, None]
    settings = {"coverage_weights": coverage_p, "state_weights": state_p, "action_weights": action_p}
    metric = EPICAlignment(_table_reward(tables), coverage, states, actions, DISCOUNT, **settings)
    params = rng.standard_normal((5, 3))
    whole = metric.canonical_rewards(params)
    # One parameter row, one coverage transition and 30 of the 48 (S, A, S') triples per block.
    monkeypatch.setattr("alignpref.metrics.epic._BLOCK_ENTRIES", 30)
    np.testing.assert_allclose(metric.canonical_rewards(params), whole, rtol=1e-13, atol=1e-15)
