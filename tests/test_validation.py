"""Every public entry point that takes an array of real numbers refuses complex and boolean arrays.

Before, ``np.asarray(value, dtype=float64)`` cut complex arrays to their real
part (with only a ``ComplexWarning``) and read booleans as 0/1. Each entry
below names one array argument of one public callable, with a valid value; the
test checks that the valid value is accepted and that its complex and boolean
versions are refused with an :class:`~alignpref.errors.InvalidInputError`
naming that argument, and without any warning.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
import pytest

import alignpref as ap
from alignpref._validation import as_float_array
from alignpref.acquisition import expected_alignment, max_regret, mutual_information, volume_removal
from alignpref.errors import InvalidInputError
from alignpref.metrics import (
    CosineAlignment,
    EPICAlignment,
    LogLikelihoodAlignment,
    NextStateReward,
    RhoAlignment,
    TargetDomain,
    Transitions,
    canonically_shaped_rewards,
    cosine_matrix,
    epic_distance_matrix,
    loglikelihood_matrix,
    rho_matrix,
    rho_projection,
)

GRID = np.linspace(-1.0, 1.0, 12)
REWARDS = GRID.reshape(3, 4)  # 3 samples, 4 items
QUERIES = [[0, 1], [1, 3], [0, 2]]
P = np.stack([np.full((3, 3), 0.25), np.full((3, 3), 0.75)], axis=1)  # (3 queries, 2 answers, 3 samples)
WEIGHTS = np.array([0.5, 0.25, 0.25])
STATES = np.arange(12.0).reshape(6, 2) / 10
ACTIONS = np.arange(6.0).reshape(6, 1) / 10


LINEAR = ap.LinearReward()


def _on_next_states(params: np.ndarray, transitions: Transitions) -> np.ndarray:
    return params @ transitions.next_states.T


def _transitions() -> Transitions:
    return Transitions(STATES, ACTIONS, STATES[::-1].copy())


def _next_state_reward(params: np.ndarray, states: np.ndarray) -> np.ndarray:
    return params @ states.T


def _epic(**arrays: Any) -> EPICAlignment:
    settings = {"state_samples": STATES, "action_samples": ACTIONS, "coverage_weights": None, **arrays}
    return EPICAlignment(NextStateReward(_next_state_reward), _transitions(), **settings)


def _linear_learner(items: Any) -> ap.Learner:
    return ap.Learner(ap.LinearReward(), items, prior=ap.UnitSpherePrior(2), beta=1.0, n_samples=10)


def _learner_evaluate(truth: Any) -> dict[str, float]:
    learner = _linear_learner(STATES)
    return learner.evaluate(truth, ["cosine"])


@dataclass(frozen=True)
class Entry:
    """One array argument of one public callable: ``call(value)`` passes ``value`` as that argument."""

    label: str
    argument: str
    call: Callable[[Any], Any]
    valid: Any


ENTRIES = [
    Entry("choice_probabilities", "rewards", lambda r: ap.choice_probabilities(r, QUERIES, 1.0), REWARDS),
    Entry("choice_log_probabilities", "rewards", lambda r: ap.choice_log_probabilities(r, QUERIES, 1.0), REWARDS),
    Entry("agreement", "true_rewards", lambda r: ap.agreement(r, QUERIES, 1.0), GRID[:4]),
    Entry("calibrate_beta", "true_rewards", lambda r: ap.calibrate_beta(r, QUERIES, 0.9), np.arange(4.0)),
    Entry("SimulatedHuman", "true_rewards", lambda r: ap.SimulatedHuman(r, 1.0), GRID[:4]),
    Entry("loglikelihood_matrix", "rewards_a", lambda r: loglikelihood_matrix(r, REWARDS, QUERIES, 1.0), REWARDS),
    Entry("loglikelihood_matrix", "rewards_b", lambda r: loglikelihood_matrix(REWARDS, r, QUERIES, 1.0), REWARDS),
    Entry("rho_matrix", "rewards_a", lambda r: rho_matrix(r, REWARDS), REWARDS),
    Entry("rho_matrix", "rewards_b", lambda r: rho_matrix(REWARDS, r), REWARDS),
    Entry("rho_projection", "rewards", rho_projection, REWARDS),
    Entry("cosine_matrix", "params_a", lambda p: cosine_matrix(p, REWARDS), REWARDS),
    Entry("cosine_matrix", "params_b", lambda p: cosine_matrix(REWARDS, p), REWARDS),
    Entry("epic_distance_matrix", "canonical_a", lambda c: epic_distance_matrix(c, REWARDS), REWARDS),
    Entry("epic_distance_matrix", "canonical_b", lambda c: epic_distance_matrix(REWARDS, c), REWARDS),
    Entry("epic_distance_matrix", "weights", lambda w: epic_distance_matrix(REWARDS, REWARDS, w), np.full(4, 0.25)),
    Entry(
        "canonically_shaped_rewards",
        "params",
        lambda p: canonically_shaped_rewards(_on_next_states, p, _transitions(), STATES, ACTIONS, 0.9),
        STATES[:3],
    ),
    Entry(
        "canonically_shaped_rewards",
        "state_samples",
        lambda s: canonically_shaped_rewards(_on_next_states, STATES[:3], _transitions(), s, ACTIONS, 0.9),
        STATES,
    ),
    Entry("Transitions", "states", lambda s: Transitions(s, ACTIONS, STATES), STATES),
    Entry("Transitions", "actions", lambda a: Transitions(STATES, a, STATES), ACTIONS),
    Entry("Transitions", "next_states", lambda s: Transitions(STATES, ACTIONS, s), STATES),
    Entry("EPICAlignment", "state_samples", lambda s: _epic(state_samples=s), STATES),
    Entry("EPICAlignment", "action_samples", lambda a: _epic(action_samples=a), ACTIONS),
    Entry("EPICAlignment", "coverage_weights", lambda w: _epic(coverage_weights=w), np.full(6, 1 / 6)),
    Entry("mutual_information", "P", mutual_information, P),
    Entry("mutual_information", "weights", lambda w: mutual_information(P, w), WEIGHTS),
    Entry("volume_removal", "P", volume_removal, P),
    Entry("volume_removal", "weights", lambda w: volume_removal(P, w), WEIGHTS),
    Entry("expected_alignment", "P", lambda p: expected_alignment(p, np.eye(3)), P),
    Entry("expected_alignment", "F", lambda f: expected_alignment(P, f), np.eye(3)),
    Entry("expected_alignment", "weights", lambda w: expected_alignment(P, np.eye(3), w), WEIGHTS),
    Entry("max_regret", "item_rewards", lambda r: max_regret(r, QUERIES, np.zeros(3)), REWARDS),
    Entry("max_regret", "log_density", lambda d: max_regret(REWARDS, QUERIES, d), np.zeros(3)),
    Entry("LinearReward.check_items", "items", ap.LinearReward().check_items, STATES),
    Entry("LinearReward.check_params", "params", ap.LinearReward().check_params, STATES),
    Entry("GoalDistanceReward.check_items", "items", ap.GoalDistanceReward().check_items, STATES[None]),
    Entry(
        "FunctionReward",
        "reward function output",
        lambda out: ap.FunctionReward(lambda params, items: out)(np.zeros((3, 2)), np.zeros((4, 2))),
        REWARDS,
    ),
    Entry("BoxPrior", "low", lambda low: ap.BoxPrior(low, np.ones(2)), np.array([-1.0, 0.5])),
    Entry("BoxPrior", "high", lambda high: ap.BoxPrior(np.full(2, -1.0), high), np.array([1.0, 0.5])),
    Entry("BoxPrior.around", "centre", lambda c: ap.BoxPrior.around(c, 1.0), np.array([0.5, -1.0])),
    Entry("BoxPrior.around", "half_width", lambda h: ap.BoxPrior.around(np.zeros(2), h), np.array([0.5, 1.0])),
    Entry("UnitSpherePrior.log_density", "params", ap.UnitSpherePrior(2).log_density, STATES),
    Entry("BoxPrior.log_density", "params", ap.BoxPrior(-np.ones(2), np.ones(2)).log_density, STATES),
    Entry("AlignmentMetric.evaluate", "params", lambda p: CosineAlignment().evaluate(p, GRID[:4]), REWARDS),
    Entry("AlignmentMetric.evaluate", "true_params", lambda t: CosineAlignment().evaluate(REWARDS, t), GRID[:4]),
    Entry(
        "AlignmentMetric.expected",
        "weights",
        lambda w: CosineAlignment().expected(REWARDS, w, GRID[:4]),
        WEIGHTS,
    ),
    Entry("LogLikelihoodAlignment", "items", lambda i: LogLikelihoodAlignment(LINEAR, i, QUERIES, 1.0), STATES),
    Entry("RhoAlignment", "items", lambda i: RhoAlignment(ap.LinearReward(), i), STATES),
    Entry(
        "PreferenceLikelihood",
        "items",
        lambda i: ap.PreferenceLikelihood(ap.LinearReward(), i, QUERIES, [0, 1, 1], 1.0),
        STATES,
    ),
    Entry(
        "SMCPosterior.update",
        "log_likelihood output",
        lambda out: ap.SMCPosterior(ap.UnitSpherePrior(2), 3, random_state=0).initialize().update(lambda p: out),
        np.array([-1.0, -0.5, -2.0]),
    ),
    Entry("Learner", "items", _linear_learner, STATES),
    Entry("Learner.evaluate", "true_params", _learner_evaluate, np.array([0.6, 0.8])),
    Entry(
        "TargetDomain metric",
        "items",
        lambda i: ap.metrics.build_metric("rho", ap.LinearReward(), TargetDomain(items=i), 1.0),
        STATES,
    ),
]


def _complex(value: Any) -> np.ndarray:
    return np.asarray(value) + 0.5j


def _boolean(value: Any) -> np.ndarray:
    return np.asarray(value) > 0.1


@pytest.mark.parametrize("entry", ENTRIES, ids=[f"{e.label}-{e.argument}" for e in ENTRIES])
@pytest.mark.parametrize("convert", [_complex, _boolean], ids=["complex", "bool"])
def test_complex_and_boolean_arrays_are_refused_naming_the_argument(entry, convert):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        entry.call(entry.valid)  # the valid value is accepted: only the dtype differs below
        with pytest.raises(InvalidInputError) as error:
            entry.call(convert(entry.valid))
    assert error.value.argument == entry.argument


@pytest.mark.parametrize(
    "value",
    [
        np.array([1.0, 2.0]) + 0j,  # complex with zero imaginary part: still complex
        np.array([1.0, 2.0 + 1e-300j]),
        [1, 2j],
        np.array([1.0, True], dtype=object),
        np.array([0.5, 1j], dtype=object),
        ["1.5", "2"],
        np.array(["2026-01-01"], dtype="datetime64[D]"),
        True,
    ],
    ids=[
        "complex-zero-imaginary",
        "complex-tiny",
        "list-with-complex",
        "object-bool",
        "object-complex",
        "strings",
        "dates",
        "bool-scalar",
    ],
)
def test_as_float_array_accepts_only_real_numbers(value):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InvalidInputError) as error:
            as_float_array(value, "x")
    assert error.value.argument == "x"


def test_as_float_array_converts_every_real_dtype_exactly():
    for dtype in (np.int8, np.uint64, np.float32, object):
        np.testing.assert_array_equal(as_float_array(np.arange(3).astype(dtype), "x"), [0.0, 1.0, 2.0])
    for value in ([0, 1, 2], (0.0, 1.0, 2.0)):
        np.testing.assert_array_equal(as_float_array(value, "x"), [0.0, 1.0, 2.0])
    objects = np.array([Fraction(1, 4), 2, 0.5], dtype=object)
    np.testing.assert_array_equal(as_float_array(objects, "x"), [0.25, 2.0, 0.5])
