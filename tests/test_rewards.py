"""Reward families: values against direct computations, at every magnitude."""

from __future__ import annotations

import exact_reference as exact
import mpmath
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import alignpref as ap

coordinates = st.one_of(st.floats(-1e300, 1e300, allow_nan=False, allow_infinity=False), st.integers(-3, 3).map(float))


@settings(max_examples=200, deadline=None)
@given(
    goals=st.lists(st.lists(coordinates, min_size=3, max_size=3), min_size=1, max_size=3),
    path=st.lists(st.lists(coordinates, min_size=3, max_size=3), min_size=1, max_size=3),
)
def test_goal_distance_rewards_are_finite_and_accurate_for_any_magnitude(goals, path):
    params, items = np.array(goals), np.array(path)[None]  # one trajectory of len(path) positions
    with np.errstate(all="raise", under="ignore"):
        rewards = ap.GoalDistanceReward()(params, items)
    for goal, reward in zip(params, rewards[:, 0], strict=True):
        distances = [
            mpmath.sqrt(mpmath.fsum((mpmath.mpf(p) - mpmath.mpf(w)) ** 2 for p, w in zip(point, goal, strict=True)))
            for point in items[0]
        ]
        reference = -mpmath.fsum(distances)
        if float(reference) == -np.inf:
            assert reward == -np.inf or reward / exact.FLOAT_MAX < -(1 - 1e-12)
            continue
        # |p|^2 - 2 p.w + |w|^2 cancels for nearby points: its error is a few eps (|p|^2 + |w|^2), per position.
        scale = max(np.abs(items).max(), np.abs(goal).max())
        allowed = len(distances) * (np.sqrt(16 * exact.EPS) * 2 * scale + 4 * exact.EPS * abs(float(reference)))
        assert abs(reward - float(reference)) <= allowed


def test_item_major_rewards_are_the_transposed_rewards_contiguous(rng):
    """``item_major`` is ``__call__``'s transpose, C-contiguous: the linear family writes it directly (its
    products may round otherwise), every other family transposes its own rewards (the same bits)."""
    linear_items, params = rng.standard_normal((40, 6)), rng.standard_normal((9, 6))
    linear = ap.LinearReward().item_major(params, linear_items)
    assert linear.shape == (40, 9)
    assert linear.flags.c_contiguous
    np.testing.assert_allclose(linear, ap.LinearReward()(params, linear_items).T, rtol=1e-13, atol=1e-14)
    paths, goals = rng.standard_normal((12, 5, 3)), rng.standard_normal((9, 3))
    for family, items, family_params in [
        (ap.GoalDistanceReward(), paths, goals),
        (ap.FunctionReward(lambda w, x: w @ x.T + 1.0), linear_items, params),
    ]:
        major = family.item_major(family_params, items)
        assert major.flags.c_contiguous
        np.testing.assert_array_equal(major, family(family_params, items).T)
