"""The rho-projection alignment ``f^rho`` (Balakrishnan et al. 2020; the paper's pi^rho metric).

``rho(R) = softmax(beta R(xi_1..xi_N))`` over a set of target trajectories
and ``f^rho(w, w') = -||rho(R_w) - rho(R_w')||_2``. The paper writes the
softmax without a beta (``beta = 1``); here beta is a parameter. The softmax
is taken from the scaled gaps to the row maximum
(:func:`alignpref.response.scaled_softmax`), so any finite rewards and beta
give finite probabilities.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array, positive_scalar
from alignpref.errors import InvalidInputError
from alignpref.metrics._distances import row_distances
from alignpref.metrics.base import AlignmentMetric
from alignpref.response import scaled_softmax
from alignpref.rewards import RewardFamily

FloatArray = NDArray[np.float64]


def rho_projection(rewards: Any, beta: float = 1.0) -> FloatArray:
    """``rho(R)`` of shape ``(M, n_items)``: each row a distribution over the items."""
    matrix = as_float_array(rewards, "rewards", ndim=2, min_size=1)
    return scaled_softmax(matrix, positive_scalar(beta, "beta"), axis=1)


def rho_matrix(rewards_a: Any, rewards_b: Any, beta: float = 1.0) -> FloatArray:
    """``f^rho`` between two batches of rewards on the same target items.

    Args:
        rewards_a: ``(Ma, n_items)``.
        rewards_b: ``(Mb, n_items)``.
        beta: inverse temperature of the projection (the paper: 1).

    Returns:
        ``(Ma, Mb)`` matrix of ``-||rho(a_i) - rho(b_j)||_2`` (in ``[-sqrt 2, 0]``).
    """
    a = as_float_array(rewards_a, "rewards_a", ndim=2, min_size=1)
    b = as_float_array(rewards_b, "rewards_b", ndim=2, min_size=1)
    if a.shape[1] != b.shape[1]:
        raise InvalidInputError("rewards_b", f"expected {a.shape[1]} items like rewards_a, got {b.shape[1]}")
    beta = positive_scalar(beta, "beta")
    return _distance_alignment(scaled_softmax(a, beta, axis=1), scaled_softmax(b, beta, axis=1))


def _distance_alignment(rho_a: FloatArray, rho_b: FloatArray) -> FloatArray:
    """``-||x_i - y_j||`` for all rows: one matrix product, and exactly 0 for equal rows (see ``_distances``)."""
    distances = row_distances(rho_a, rho_b)
    return np.subtract(0.0, distances, out=distances)  # 0 - d: +0.0 for equal rows, not -0.0


class RhoAlignment(AlignmentMetric):
    """``f^rho`` on a set of target trajectories.

    Args:
        reward: the reward family.
        items: target-domain items (first axis = item).
        beta: inverse temperature of the projection (the paper: 1).
    """

    name = "rho"

    def __init__(self, reward: RewardFamily, items: Any, beta: float = 1.0) -> None:
        self.reward = reward
        self.items = reward.check_items(items, "items")
        self.beta = positive_scalar(beta, "beta")

    def matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        rho_a = scaled_softmax(self.reward(params_a, self.items), self.beta, axis=1)
        rho_b = rho_a if params_b is params_a else scaled_softmax(self.reward(params_b, self.items), self.beta, axis=1)
        return _distance_alignment(rho_a, rho_b)
