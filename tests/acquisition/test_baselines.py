"""Max regret's two exact algorithms give the same scores bit for bit, so choosing by cost changes nothing else."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import alignpref as ap
from alignpref.acquisition.baselines import _favourites, _max_regret_by_sample_pairs, _max_regret_by_staircase


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_items=st.integers(2, 14),
    n_samples=st.integers(1, 40),
    n_groups=st.integers(1, 5),
    scale=st.sampled_from([1e-3, 1.0, 1e6]),
    rounded=st.booleans(),
)
def test_the_two_max_regret_algorithms_agree_bit_for_bit(seed, n_items, n_samples, n_groups, scale, rounded):
    rng = np.random.default_rng(seed)
    rewards = scale * rng.standard_normal((n_samples, n_items))
    log_density = -30.0 * rng.random(n_samples)
    if rounded:  # ties between items and between samples
        rewards, log_density = np.round(rewards / scale, 1) * scale, np.round(log_density, 0)
    groups = rng.integers(0, n_groups, n_items)
    queries = ap.grouped_queries(groups) if np.bincount(groups).max() > 1 else ap.all_queries(n_items)
    component, favourite = _favourites(rewards, queries)
    by_pairs = _max_regret_by_sample_pairs(rewards, queries, log_density, favourite)
    by_staircase = _max_regret_by_staircase(rewards, queries, log_density, component, favourite, chunk_entries=50)
    np.testing.assert_array_equal(by_pairs, by_staircase)
