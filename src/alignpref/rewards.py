"""Reward families ``R_w(xi)``: map parameter samples and items to a reward matrix.

A reward family is any callable ``reward(params, items) -> (M, n_items)``,
``params`` of shape ``(M, p)`` (one parameter vector per row) and ``items`` an
array whose first axis indexes the items (trajectories). The learner, the
acquisition functions and the metrics only ever call it that way, so a user
function with that signature is a reward family too (wrap it in
:class:`FunctionReward` to get input checks).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array
from alignpref.errors import InvalidInputError

FloatArray = NDArray[np.float64]

#: Coordinates between 1 / this and this have squares (and sums of a few) in the normal float64 range.
_SQUARABLE = 1e150
#: Entries of the differences taken at once by the direct distance computation.
_BLOCK_ENTRIES = 1 << 20


class RewardFamily(ABC):
    """A parametric family of rewards over items."""

    @abstractmethod
    def __call__(self, params: FloatArray, items: Any) -> FloatArray:
        """Rewards ``(M, n_items)`` of every item under every parameter row of ``params (M, p)``."""

    def check_items(self, items: Any, name: str = "items") -> NDArray[Any]:
        """Validate ``items`` once (at construction of a learner or metric) and return them as an array."""
        array = np.asarray(items)
        if array.ndim == 0 or array.shape[0] == 0:
            raise InvalidInputError(name, f"expected a non-empty array of items, got shape {array.shape}")
        return array

    def parameter_dimension(self, items: Any) -> int | None:
        """Length ``p`` of a parameter vector for these items, or ``None`` when the family cannot tell."""
        return None

    def check_params(self, params: Any, name: str = "params") -> FloatArray:
        """Validate a ``(M, p)`` batch of parameters (a 1-D vector is one row)."""
        array = as_float_array(params, name, ndim=(1, 2), min_size=1)
        return array[None, :] if array.ndim == 1 else array


class LinearReward(RewardFamily):
    """``R_w(xi) = w . phi(xi)``: items are feature vectors ``(n_items, d)``, params ``(M, d)``."""

    def __call__(self, params: FloatArray, items: FloatArray) -> FloatArray:
        return params @ items.T

    def check_items(self, items: Any, name: str = "items") -> FloatArray:
        return as_float_array(items, name, ndim=2, min_size=1)

    def parameter_dimension(self, items: Any) -> int:
        return int(np.shape(items)[1])


class GoalDistanceReward(RewardFamily):
    """``R_w(xi) = -sum_t ||p_t(xi) - w||``: distance of a trajectory of positions to a goal ``w``.

    Items are position trajectories ``(n_items, T, D)``; params are goals ``(M, D)``.

    Args:
        final_step_only: use ``-||p_T(xi) - w||`` (the last position only) instead of the sum.
    """

    def __init__(self, final_step_only: bool = False) -> None:
        self.final_step_only = final_step_only

    def __call__(self, params: FloatArray, items: FloatArray) -> FloatArray:
        positions = items[:, -1:, :] if self.final_step_only else items
        n_items, n_steps, dim = positions.shape
        flat = positions.reshape(n_items * n_steps, dim)
        largest = max(float(np.abs(flat).max(initial=0.0)), float(np.abs(params).max(initial=0.0)))
        smallest_nonzero = min(_smallest_nonzero(flat), _smallest_nonzero(params))
        if largest <= _SQUARABLE and smallest_nonzero >= 1.0 / _SQUARABLE:
            # ||p - w||^2 = |p|^2 - 2 p.w + |w|^2 as one matrix product; clipped against rounding below zero.
            squared = (flat * flat).sum(axis=1)[None, :] - 2.0 * params @ flat.T
            squared += (params * params).sum(axis=1)[:, None]
            distances = np.sqrt(np.maximum(squared, 0.0))
        else:
            # Squares beyond 1e300 overflow and below 1e-300 underflow: differences, with each norm scaled.
            distances = _direct_distances(params, flat)
        with np.errstate(over="ignore"):  # a sum beyond the range is -inf, its float64 rounding
            rewards: FloatArray = -distances.reshape(params.shape[0], n_items, n_steps).sum(axis=2)
        return rewards

    def check_items(self, items: Any, name: str = "items") -> FloatArray:
        return as_float_array(items, name, ndim=3, min_size=1)

    def parameter_dimension(self, items: Any) -> int:
        return int(np.shape(items)[2])


def _smallest_nonzero(values: FloatArray) -> float:
    magnitudes = np.abs(values)
    return float(magnitudes[magnitudes > 0].min(initial=np.inf))


def _direct_distances(params: FloatArray, points: FloatArray) -> FloatArray:
    """``||w_i - p_j||`` ``(M, n)`` from the differences, each scaled by a power of two before squaring (exact)."""
    distances = np.empty((params.shape[0], points.shape[0]))
    rows = max(1, _BLOCK_ENTRIES // max(points.size, 1))
    with np.errstate(over="ignore"):  # a difference or a distance beyond the range is inf, its rounding
        for start in range(0, params.shape[0], rows):
            difference = params[start : start + rows, None, :] - points[None, :, :]
            exponent = np.frexp(np.abs(difference).max(axis=2, keepdims=True))[1]
            norm = np.sqrt((np.ldexp(difference, -exponent) ** 2).sum(axis=2))
            distances[start : start + rows] = np.ldexp(norm, exponent[:, :, 0])
    return distances


class FunctionReward(RewardFamily):
    """A user reward ``function(params (M, p), items) -> (M, n_items)``, with its output checked.

    Args:
        function: the reward; ``items`` is passed through unchanged.
    """

    def __init__(self, function: Callable[[FloatArray, Any], Any]) -> None:
        if not callable(function):
            raise InvalidInputError("function", f"expected a callable, got {type(function).__name__}")
        self.function = function

    def __call__(self, params: FloatArray, items: Any) -> FloatArray:
        rewards = as_float_array(self.function(params, items), "reward function output", ndim=2)
        expected = (params.shape[0], len(items))
        if rewards.shape != expected:
            raise InvalidInputError(
                "reward function output", f"expected shape {expected} (n_samples, n_items), got {rewards.shape}"
            )
        return rewards
