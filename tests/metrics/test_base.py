"""What every alignment metric shares: evaluating samples against the truth, named bad input."""

from __future__ import annotations

import numpy as np
import pytest

import alignpref as ap
from alignpref.errors import InvalidInputError
from alignpref.metrics import (
    LogLikelihoodAlignment,
    RhoAlignment,
    cosine_matrix,
    epic_distance_matrix,
    loglikelihood_matrix,
    rho_matrix,
)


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
