"""The synthetic domain-shift generators and problem instances."""

from __future__ import annotations

import numpy as np
import pytest

import alignpref as ap
from alignpref.domains.synthetic import SyntheticSettings, source_features, synthetic_problem, target_features
from alignpref.errors import InvalidInputError


def test_source_features_are_standard_normal(rng):
    features = source_features(200_000, SyntheticSettings(), rng)
    assert features.shape == (200_000, 15)
    np.testing.assert_allclose(features.mean(axis=0), 0.0, atol=0.01)
    np.testing.assert_allclose(features.var(axis=0), 1.0, atol=0.015)


def test_target_mixture_has_the_papers_moments(rng):
    settings = SyntheticSettings()
    features = target_features(200_000, settings, rng)
    shifted, unshifted = features[:, :10], features[:, 10:]
    # 0.5 N(-1, 1e-4) + 0.5 N(1, 1e-4): mean 0, variance 1 + 1e-4, |x| within a few std of 1, both signs equally.
    np.testing.assert_allclose(shifted.mean(axis=0), 0.0, atol=0.01)
    np.testing.assert_allclose(shifted.var(axis=0), 1.0001, atol=0.002)
    np.testing.assert_allclose(np.abs(shifted).mean(axis=0), 1.0, atol=1e-3)
    np.testing.assert_allclose((np.abs(shifted) - 1).std(axis=0), 0.01, rtol=0.02)
    np.testing.assert_allclose((shifted > 0).mean(axis=0), 0.5, atol=0.005)
    np.testing.assert_allclose(unshifted.var(axis=0), 1.0, atol=0.015)
    assert np.abs(unshifted).mean() == pytest.approx(np.sqrt(2 / np.pi), abs=0.005)


def test_a_problem_is_determined_by_its_seed():
    first, again, other = synthetic_problem(4), synthetic_problem(4), synthetic_problem(5)
    np.testing.assert_array_equal(first.source_items, again.source_items)
    np.testing.assert_array_equal(first.target.items, again.target.items)
    np.testing.assert_array_equal(first.true_params, again.true_params)
    assert not np.array_equal(first.true_params, other.true_params)


def test_problem_sizes_and_calibration():
    problem = synthetic_problem(0)
    assert problem.source_items.shape == (100, 15) and problem.candidates.shape == (4950, 2)
    assert problem.target.items.shape == (100, 15) and problem.target.queries.shape == (100, 2)
    assert len({tuple(q) for q in problem.target.queries.tolist()}) == 100
    assert np.linalg.norm(problem.true_params) == pytest.approx(1.0)
    assert ap.agreement(problem.true_item_rewards(), problem.candidates, problem.beta) == pytest.approx(0.95, abs=1e-3)


def test_settings_are_checked():
    with pytest.raises(InvalidInputError, match="n_shifted"):
        SyntheticSettings(n_shifted=20)
    with pytest.raises(InvalidInputError, match="n_source"):
        SyntheticSettings(n_source=1)
