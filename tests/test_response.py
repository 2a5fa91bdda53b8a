"""The Boltzmann response model, simulated humans and beta calibration."""

from __future__ import annotations

import exact_reference as exact
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import alignpref as ap
from alignpref.errors import InvalidInputError


def brute_force_probabilities(rewards: np.ndarray, queries: np.ndarray, beta: float) -> np.ndarray:
    out = np.empty((len(queries), queries.shape[1], rewards.shape[0]))
    for n, query in enumerate(queries):
        for i, row in enumerate(rewards):
            values = np.array([np.exp(beta * row[item]) for item in query], dtype=np.float64)
            out[n, :, i] = values / values.sum()
    return out


@pytest.mark.parametrize("k", [2, 3, 4])
def test_probabilities_match_the_definition(rng, k):
    rewards = rng.standard_normal((7, 9))
    queries = ap.all_queries(9, k)[:20]
    P = ap.choice_probabilities(rewards, queries, beta=1.7)
    assert P.shape == (len(queries), k, 7)
    np.testing.assert_allclose(P, brute_force_probabilities(rewards, queries, 1.7), rtol=1e-12, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(
    magnitude=st.floats(1.0, 1e12),
    beta=st.floats(1e-3, 1e3),
    k=st.integers(2, 4),
    seed=st.integers(0, 2**32 - 1),
)
def test_any_reward_magnitude_gives_finite_normalized_probabilities(magnitude, beta, k, seed):
    generator = np.random.default_rng(seed)
    rewards = magnitude * generator.standard_normal((5, 6))
    queries = ap.all_queries(6, k)
    log_p = ap.choice_log_probabilities(rewards, queries, beta)
    assert not np.isnan(log_p).any()
    assert (log_p <= 0).all()
    np.testing.assert_allclose(np.exp(log_p).sum(axis=1), 1.0, atol=1e-12)


def test_permuting_items_permutes_probabilities(rng):
    rewards = rng.standard_normal((4, 6))
    queries = ap.all_queries(6, 3)
    order = [2, 0, 1]
    P = ap.choice_probabilities(rewards, queries, 2.0)
    np.testing.assert_allclose(ap.choice_probabilities(rewards, queries[:, order], 2.0), P[:, order], atol=1e-15)


def test_a_single_reward_vector_is_one_sample(rng):
    rewards = rng.standard_normal(5)
    P = ap.choice_probabilities(rewards, [[0, 1], [3, 4]], 1.0)
    assert P.shape == (2, 2, 1)


def test_simulated_human_answers_with_boltzmann_frequencies(rng):
    rewards = np.array([0.0, 0.5, 1.0])
    human = ap.SimulatedHuman(rewards, beta=2.0, random_state=1)
    answers = human.answer_all(np.tile([0, 1, 2], (20000, 1)))
    expected = ap.choice_probabilities(rewards, [[0, 1, 2]], 2.0)[0, :, 0]
    observed = np.bincount(answers, minlength=3) / answers.size
    # Three binomial standard errors at n = 20000 are below 0.011.
    np.testing.assert_allclose(observed, expected, atol=0.011)


def test_humans_with_one_seed_share_their_random_stream():
    rewards = np.linspace(0, 1, 10)
    first = ap.SimulatedHuman(rewards, 3.0, random_state=7)
    second = ap.SimulatedHuman(rewards, 3.0, random_state=7)
    queries = ap.all_queries(10)
    assert [first.answer(q) for q in queries[:50]] == [second.answer(q) for q in queries[:50]]


def test_batch_answers_equal_answers_one_at_a_time():
    rewards = np.linspace(-1, 1, 12)
    queries = ap.all_queries(12, 3)
    one_by_one = ap.SimulatedHuman(rewards, 2.5, random_state=11)
    batch = ap.SimulatedHuman(rewards, 2.5, random_state=11)
    assert [one_by_one.answer(q) for q in queries] == batch.answer_all(queries).tolist()


def test_answers_are_items_of_the_query():
    human = ap.SimulatedHuman(np.arange(8.0), 1.0, random_state=0)
    for query in ap.all_queries(8, 3):
        assert human.answer(query) in query


@pytest.mark.parametrize("target", [0.75, 0.9, 0.95, 0.99])
def test_calibrate_beta_reaches_its_target_agreement(rng, target):
    features = rng.standard_normal((60, 5))
    weights = rng.standard_normal(5)
    rewards = features @ weights
    queries = ap.all_queries(60)
    beta = ap.calibrate_beta(rewards, queries, target)
    assert abs(ap.agreement(rewards, queries, beta) - target) < 1e-3
    # Simulated answers agree at the target rate within 0.5 percentage points.
    human = ap.SimulatedHuman(rewards, beta, random_state=3)
    repeats = np.repeat(queries, 40, axis=0)
    answers = human.answer_all(repeats)
    preferred = repeats[np.arange(len(repeats)), np.argmax(rewards[repeats], axis=1)]
    assert abs(np.mean(answers == preferred) - target) < 0.005


def test_agreement_grows_with_beta(rng):
    rewards = rng.standard_normal(30)
    queries = ap.all_queries(30)
    values = [ap.agreement(rewards, queries, beta) for beta in np.geomspace(1e-3, 1e3, 25)]
    assert np.all(np.diff(values) > 0)


def test_calibrate_beta_rejects_unreachable_targets():
    queries = ap.all_queries(4)
    with pytest.raises(InvalidInputError, match="target"):
        ap.calibrate_beta(np.zeros(4), queries, 0.95)  # all tied: agreement is 1/2 for every beta
    with pytest.raises(InvalidInputError, match="target"):
        ap.calibrate_beta(np.arange(4.0), queries, 0.4)  # below chance
    with pytest.raises(InvalidInputError, match="target"):
        ap.calibrate_beta(np.arange(4.0), queries, 1.0)


@pytest.mark.parametrize(
    ("settings", "argument"),
    [
        ({"max_iterations": 0}, "max_iterations"),
        ({"max_iterations": -3}, "max_iterations"),
        ({"max_iterations": "200"}, "max_iterations"),
        ({"max_iterations": 20.0}, "max_iterations"),
        ({"max_iterations": 1}, "max_iterations"),  # one step cannot reach 0.95 +- 1e-4 on these rewards
        ({"tolerance": "small"}, "tolerance"),
        ({"tolerance": 0.0}, "tolerance"),
        ({"tolerance": -1e-4}, "tolerance"),
        ({"tolerance": 1.0}, "tolerance"),
        ({"tolerance": float("nan")}, "tolerance"),
        ({"tolerance": None}, "tolerance"),
    ],
)
def test_calibrate_beta_checks_its_tolerance_and_iterations(settings, argument):
    rewards = np.linspace(-1.0, 1.0, 20)
    with pytest.raises(InvalidInputError) as error:
        ap.calibrate_beta(rewards, ap.all_queries(20), 0.95, **settings)
    assert error.value.argument == argument


@settings(max_examples=60, deadline=None)
@given(
    target=st.floats(0.55, 0.995),
    tolerance=st.floats(1e-12, 0.05),
    max_iterations=st.integers(1, 60),
    seed=st.integers(0, 2**32 - 1),
)
def test_calibrate_beta_meets_its_tolerance_or_says_it_cannot(target, tolerance, max_iterations, seed):
    rewards = np.random.default_rng(seed).standard_normal(12)
    queries = ap.all_queries(12)
    try:
        beta = ap.calibrate_beta(rewards, queries, target, tolerance=tolerance, max_iterations=max_iterations)
    except InvalidInputError as error:
        assert error.argument in ("max_iterations", "tolerance")  # noqa: PT017 - refusing is one allowed outcome
        return
    assert abs(ap.agreement(rewards, queries, beta) - target) <= tolerance


def test_a_tolerance_below_float_resolution_is_an_error_not_a_wrong_beta():
    # One pair with reward gap 1e12: agreement = sigmoid(1e12 beta), reached near log(beta) = -27.3, where
    # neighbouring floats of log(beta) move the agreement by about 7 of its ulps: 0.8 +- 1e-300 is skipped.
    rewards, queries = [0.0, 1e12], [[0, 1]]
    with pytest.raises(InvalidInputError, match="float64 resolution") as error:
        ap.calibrate_beta(rewards, queries, 0.8, tolerance=1e-300)
    assert error.value.argument == "tolerance"
    beta = ap.calibrate_beta(rewards, queries, 0.8, tolerance=1e-14)
    assert abs(ap.agreement(rewards, queries, beta) - 0.8) <= 1e-14


@pytest.mark.parametrize(
    ("rewards", "queries", "beta", "argument"),
    [
        (np.ones((2, 3)), [[0, 1]], 0.0, "beta"),
        (np.ones((2, 3)), [[0, 1]], -1.0, "beta"),
        (np.ones((2, 3)), [[0, 1]], float("nan"), "beta"),
        (np.ones((2, 3)), [[0, 1]], "fast", "beta"),
        (np.array([[0.0, np.nan, 1.0]]), [[0, 1]], 1.0, "rewards"),
        (np.array([[0.0, np.inf, 1.0]]), [[0, 1]], 1.0, "rewards"),
        (np.ones((2, 3, 4)), [[0, 1]], 1.0, "rewards"),
        (np.ones((2, 3)), [[0]], 1.0, "queries"),
        (np.ones((2, 3)), np.empty((0, 2), dtype=int), 1.0, "queries"),
        (np.ones((2, 3)), [[0, 3]], 1.0, "queries"),
        (np.ones((2, 3)), [[-1, 0]], 1.0, "queries"),
        (np.ones((2, 3)), [[1, 1]], 1.0, "queries"),
        (np.ones((2, 3)), [[0.5, 1]], 1.0, "queries"),
        (np.ones((2, 3)), [0, 1], 1.0, "queries"),
        (np.empty(0), [[0, 1]], 1.0, "rewards"),
        (np.empty((2, 0)), [[0, 1]], 1.0, "rewards"),
        ([], [[0, 1]], 1.0, "rewards"),
    ],
)
def test_bad_input_is_named(rewards, queries, beta, argument):
    with pytest.raises(InvalidInputError) as error:
        ap.choice_probabilities(rewards, queries, beta)
    assert error.value.argument == argument


@pytest.mark.parametrize(
    "call",
    [
        lambda: ap.agreement([], [[0, 1]], 1.0),
        lambda: ap.calibrate_beta([], [[0, 1]]),
        lambda: ap.SimulatedHuman([], 1.0),
    ],
    ids=["agreement", "calibrate_beta", "SimulatedHuman"],
)
def test_empty_true_rewards_are_named(call):
    with pytest.raises(InvalidInputError) as error:
        call()
    assert error.value.argument == "true_rewards"


def test_simulated_human_rejects_an_invalid_query():
    human = ap.SimulatedHuman(np.arange(3.0), 1.0, random_state=0)
    with pytest.raises(InvalidInputError, match="query"):
        human.answer([0, 5])
    with pytest.raises(InvalidInputError, match="beta"):
        ap.SimulatedHuman(np.arange(3.0), 0.0)


def test_sigmoid_has_full_relative_precision_down_to_underflow():
    margins = np.concatenate([np.linspace(-800, 800, 4001), [-1e300, -40.0, -1e-12, 0.0, 1e-12, 40.0, 1e300]])
    reference = np.array([float(1 / (1 + np.exp(np.longdouble(-m)))) if m > -11000 else 0.0 for m in margins])
    normal = margins > -708  # below, the exact value is < 1e-307: subnormal, then 0
    values = ap.response.sigmoid(margins)
    np.testing.assert_allclose(values[normal], reference[normal], rtol=4e-16, atol=0)
    np.testing.assert_allclose(values[~normal], reference[~normal], rtol=0, atol=1e-307)
    out = np.empty_like(margins)
    assert ap.response.sigmoid(margins, out=out) is out


def test_pairwise_margins_give_the_first_answers_probabilities(rng):
    rewards = rng.standard_normal((6, 9)) * 3
    queries = ap.all_queries(9)
    margins = ap.response.pairwise_margins(np.ascontiguousarray(rewards.T), queries, 1.7)
    first = ap.choice_probabilities(rewards, queries, 1.7)[:, 0]
    np.testing.assert_allclose(ap.response.sigmoid(margins), first, rtol=1e-13)
    buffer = np.empty((len(queries), 6))
    assert ap.response.pairwise_margins(np.ascontiguousarray(rewards.T), queries, 1.7, out=buffer) is buffer


# ------------------------------------------------------------ any magnitude (issue 11, item 9)
@st.composite
def reward_rows(draw):
    """``(M, k)`` rewards of every magnitude up to the float64 limit, with ties likely, and a beta up to 1e10."""
    k = draw(st.integers(2, 4))
    return exact.rows(draw, draw(st.integers(1, 3)), k), draw(exact.betas)


@settings(max_examples=400, deadline=None)
@given(case=reward_rows(), reverse=st.booleans())
def test_log_probabilities_match_exact_arithmetic_for_any_finite_rewards(case, reverse):
    rewards, beta = case
    k = rewards.shape[1]
    query = list(range(k))[::-1] if reverse else list(range(k))
    with np.errstate(all="raise", under="ignore"):  # no overflow, invalid operation or division by 0 escapes
        log_p = ap.choice_log_probabilities(rewards, [query], beta)[0]  # (k, M)
        P = ap.choice_probabilities(rewards, [query], beta)[0]
    assert not np.isnan(log_p).any()
    assert (log_p <= 0).all()
    assert np.isfinite(P).all()
    assert (P >= 0).all()
    assert (P <= 1).all()
    np.testing.assert_allclose(P.sum(axis=0), 1.0, rtol=0, atol=1e-13)
    for sample, row in enumerate(rewards):
        values = row[query]
        reference, gaps = exact.log_softmax(values, beta), exact.gaps(values, beta)
        for answer in range(k):
            exact.assert_close_log(log_p[answer, sample], reference[answer], gaps, answer)


@pytest.mark.parametrize(
    ("rewards", "beta", "expected"),
    [
        ([1e300, 1e300, 0.0], 1e10, [0.5, 0.5, 0.0]),  # the case: was [nan, nan, 0]
        ([1e308, -1e308, 0.0], 1e10, [1.0, 0.0, 0.0]),
        ([-1e308, 1e308], 1e10, [0.0, 1.0]),
        ([1.7976931348623157e308] * 3, 1e10, [1 / 3] * 3),
        ([1.0, -1.0], 1e-300, [0.5, 0.5]),  # beta * difference underflows: the limit is a tie
    ],
)
def test_the_limit_probabilities_where_beta_times_a_difference_overflows(rewards, beta, expected):
    queries = [list(range(len(rewards)))]
    np.testing.assert_allclose(ap.choice_probabilities([rewards], queries, beta)[0, :, 0], expected, rtol=1e-15)


def test_a_difference_beyond_the_range_is_finite_after_a_small_beta():
    # 1e308 - (-1e308) overflows, but 1e-10 times it is -2e298: finite, and exact.
    log_p = ap.choice_log_probabilities([[1e308, -1e308, 0.0]], [[0, 1, 2]], 1e-10)[0, :, 0]
    np.testing.assert_allclose(log_p, [0.0, -2e298, -1e298], rtol=1e-15)
    pairwise = ap.choice_log_probabilities([[1e308, -1e308]], [[0, 1]], 1e-10)[0, :, 0]
    np.testing.assert_allclose(pairwise, [0.0, -2e298], rtol=1e-15)


def test_a_near_certain_answer_keeps_the_relative_precision_of_its_log_probability():
    # log P(first) = -log(1 + 2 e^-50): log(1 + 4e-22) would round to 0.
    log_p = ap.choice_log_probabilities([[50.0, 0.0, 0.0]], [[0, 1, 2]], 1.0)[0, 0, 0]
    assert log_p == pytest.approx(-np.log1p(2 * np.exp(-50.0)), rel=1e-14, abs=0)


@settings(max_examples=100, deadline=None)
@given(case=reward_rows())
def test_agreement_and_simulated_answers_stay_exact_at_any_magnitude(case):
    rewards, beta = case
    true_rewards = rewards[0]
    queries = ap.all_queries(len(true_rewards), 2)
    with np.errstate(all="raise", under="ignore"):
        value = ap.agreement(true_rewards, queries, beta)
        answers = ap.SimulatedHuman(true_rewards, beta, random_state=0).answer_all(np.repeat(queries, 20, axis=0))
    # The item the true reward ranks first has the largest probability of its query (ties: equal ones).
    reference = np.mean([float(max(exact.softmax(true_rewards[query], beta))) for query in queries])
    assert value == pytest.approx(reference, rel=1e-12)
    chosen_probability = [
        float(exact.softmax(true_rewards[query], beta)[list(query).index(answer)])
        for query, answer in zip(np.repeat(queries, 20, axis=0), answers, strict=True)
    ]
    assert min(chosen_probability) > 0.0  # never an answer of probability 0
