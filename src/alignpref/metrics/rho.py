"""The rho-projection alignment ``f^rho`` (Balakrishnan et al. 2020; the paper's pi^rho metric).

``rho(R) = softmax(beta R(xi_1..xi_N))`` over a set of target trajectories
and ``f^rho(w, w') = -||rho(R_w) - rho(R_w')||_2``. The paper writes the
softmax without a beta (``beta = 1``); here beta is a parameter. Softmax is
computed by log-sum-exp, so rewards of any magnitude stay finite.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import softmax

from alignpref._validation import as_float_array, positive_scalar
from alignpref.errors import InvalidInputError
from alignpref.metrics.base import AlignmentMetric
from alignpref.rewards import RewardFamily

FloatArray = NDArray[np.float64]


def rho_projection(rewards: Any, beta: float = 1.0) -> FloatArray:
    """``rho(R)`` of shape ``(M, n_items)``: each row a distribution over the items."""
    matrix = as_float_array(rewards, "rewards", ndim=2, min_size=1)
    return softmax(positive_scalar(beta, "beta") * matrix, axis=1)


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
    return _distance_alignment(softmax(beta * a, axis=1), softmax(beta * b, axis=1))


def _distance_alignment(rho_a: FloatArray, rho_b: FloatArray) -> FloatArray:
    """``-||x_i - y_j||`` for all rows, via ``|x|^2 + |y|^2 - 2 x.y`` (one matrix product)."""
    squared = (rho_a * rho_a).sum(axis=1)[:, None] + (rho_b * rho_b).sum(axis=1)[None, :] - 2.0 * rho_a @ rho_b.T
    return -np.sqrt(np.maximum(squared, 0.0))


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
        rho_a = softmax(self.beta * self.reward(params_a, self.items), axis=1)
        rho_b = rho_a if params_b is params_a else softmax(self.beta * self.reward(params_b, self.items), axis=1)
        return _distance_alignment(rho_a, rho_b)
