"""pi^MI against brute-force entropies and its identities."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from random_arrays import random_probabilities, random_weights

from alignpref.acquisition import mutual_information


def test_generalized_objective_with_log_posterior_is_mutual_information(rng):
    """Remark 1: f(R_w, .) = log P(w | D_k) turns pi^f into pi^MI (same ranking, constant offset)."""
    n_hypotheses, k = 9, 2
    P = random_probabilities(rng, 30, k, n_hypotheses)
    prior = random_weights(rng, n_hypotheses)  # exact posterior after D_{k-1} on a finite set
    scores = np.zeros(P.shape[0])
    for n in range(P.shape[0]):
        for a in range(k):
            joint = prior * P[n, a]
            log_posterior_after = np.log(joint / joint.sum())  # log P(w | D_k), which depends on the answer
            F = np.repeat(log_posterior_after[:, None], n_hypotheses, axis=1)  # f(R_{w_i}, R_{w_j}) = log P(w_i | D_k)
            x = prior * P[n, a]  # Eq. final_objective, term of answer a
            scores[n] += (x @ F @ x) / x.sum()
    mi = mutual_information(P, prior)
    prior_entropy = -np.sum(prior * np.log(prior))
    np.testing.assert_allclose(scores, mi - prior_entropy, atol=1e-12)
    np.testing.assert_array_equal(np.argsort(scores, kind="stable"), np.argsort(mi, kind="stable"))


def test_mutual_information_equals_brute_force_entropies(rng):
    P = random_probabilities(rng, 20, 3, 15)
    weights = random_weights(rng, 15)
    reference = np.empty(20)
    for n in range(20):
        joint = P[n] * weights[None, :]  # (k, M): P(answer, w)
        marginal_answer = joint.sum(axis=1)
        reference[n] = sum(
            joint[a, i] * np.log(joint[a, i] / (marginal_answer[a] * weights[i]))
            for a in range(3)
            for i in range(15)
            if joint[a, i] > 0
        )
    np.testing.assert_allclose(mutual_information(P, weights), reference, rtol=1e-10, atol=1e-14)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(2, 4), n_samples=st.integers(1, 30))
def test_mutual_information_lies_between_zero_and_log_k(seed, k, n_samples):
    P = random_probabilities(np.random.default_rng(seed), 10, k, n_samples)
    mi = mutual_information(P)
    assert (mi >= 0).all()
    assert (mi <= np.log(k) + 1e-12).all()


def test_an_uninformative_query_has_zero_information(rng):
    P = np.full((1, 2, 25), 0.5)
    assert mutual_information(P)[0] == pytest.approx(0.0, abs=1e-15)
