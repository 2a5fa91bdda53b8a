"""Reward families ``R_w(xi)``: map parameter samples and items to a reward matrix.

A reward family is any callable ``reward(params, items) -> (M, n_items)``,
``params`` of shape ``(M, p)`` (one parameter vector per row) and ``items`` an
array whose first axis indexes the items (trajectories). The learner, the
acquisition functions and the metrics only ever call it that way, so a user
function with that signature is a reward family too (wrap it in
:class:`FunctionReward` to get input checks).
"""

from __future__ import annotations

import itertools
import numbers
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array, positive_int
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

    def item_major(self, params: FloatArray, items: Any) -> FloatArray:
        """Rewards ``(n_items, M)``, contiguous: the transpose of :meth:`__call__`'s, the layout acquisitions gather."""
        return np.ascontiguousarray(self(params, items).T)

    def check_items(self, items: Any, name: str = "items") -> NDArray[Any]:
        """Validate ``items`` once (at construction of a learner or metric) and return them as an array."""
        array = np.asarray(items)
        if array.ndim == 0 or array.shape[0] == 0:
            raise InvalidInputError(name, f"expected a non-empty array of items, got shape {array.shape}")
        return array

    def parameter_dimension(self, items: Any) -> int | None:
        """Length ``p`` of a parameter vector for these items, or ``None`` when the family cannot tell."""
        return None

    def feature_vectors(self, items: Any) -> FloatArray | None:
        """``(n_items, d)`` the items as the feature vectors the reward reads, or ``None`` for a family without
        them (feature-space acquisitions need them: :class:`~alignpref.acquisition.FeatureEntropyMI`)."""
        return None

    def check_params(self, params: Any, name: str = "params") -> FloatArray:
        """Validate a ``(M, p)`` batch of parameters (a 1-D vector is one row)."""
        array = as_float_array(params, name, ndim=(1, 2), min_size=1)
        return array[None, :] if array.ndim == 1 else array


class LinearReward(RewardFamily):
    """``R_w(xi) = w . phi(xi)``: items are feature vectors ``(n_items, d)``, params ``(M, d)``."""

    def __call__(self, params: FloatArray, items: FloatArray) -> FloatArray:
        return params @ items.T

    def item_major(self, params: FloatArray, items: FloatArray) -> FloatArray:
        rewards: FloatArray = items @ params.T  # written item-major: no transposing copy
        return rewards

    def check_items(self, items: Any, name: str = "items") -> FloatArray:
        return as_float_array(items, name, ndim=2, min_size=1)

    def parameter_dimension(self, items: Any) -> int:
        return int(np.shape(items)[1])

    def feature_vectors(self, items: Any) -> FloatArray:
        return np.asarray(items, dtype=np.float64)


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


#: The hidden layers' activations of :class:`MLPReward`, and the gain of their weights' prior scale.
MLP_ACTIVATIONS: dict[str, float] = {"relu": float(np.sqrt(2.0)), "tanh": 1.0}
#: Entries of the hidden activations ``(rows, items, width)`` computed at once by :meth:`MLPReward.__call__`.
_MLP_BLOCK_ENTRIES = 1 << 21


@dataclass(frozen=True)
class MLPLayout:
    """Where each layer's weights sit in the flat parameter vector of one network of :class:`MLPReward`.

    The network maps ``n_features`` inputs through the ``hidden`` layers (weights and biases) to one
    output (weights only: a constant reward offset changes no answer probability). Layer ``l`` takes
    ``fan_in`` inputs to ``fan_out`` outputs; its ``(fan_in, fan_out)`` weights are stored row-major,
    followed by its ``fan_out`` biases, and the layers follow each other from the input to the output.

    Attributes:
        n_features: ``d``, the length of an item's feature vector.
        hidden: the widths of the hidden layers (``()``: a linear reward ``w . x``).
    """

    n_features: int
    hidden: tuple[int, ...]

    @property
    def widths(self) -> tuple[int, ...]:
        """``(d, *hidden, 1)``."""
        return (self.n_features, *self.hidden, 1)

    @property
    def layers(self) -> tuple[tuple[slice, slice | None, int, int], ...]:
        """Per layer: the weights' slice, the biases' slice (``None`` for the output layer), fan-in, fan-out."""
        layers = []
        offset = 0
        for index, (fan_in, fan_out) in enumerate(itertools.pairwise(self.widths)):
            weights = slice(offset, offset + fan_in * fan_out)
            offset = weights.stop
            biases = None
            if index < len(self.hidden):
                biases = slice(offset, offset + fan_out)
                offset = biases.stop
            layers.append((weights, biases, fan_in, fan_out))
        return tuple(layers)

    @property
    def size(self) -> int:
        """Entries of one network's parameter vector."""
        return int(self.layers[-1][0].stop)


def mlp_forward(layout: MLPLayout, params: Any, items: Any, activation: Callable[[Any], Any]) -> Any:
    """Outputs ``(R, n)`` of the ``R`` networks ``params (R, layout.size)`` on ``items (n, d)``.

    Written with ``@``, slicing and reshapes only, so that numpy arrays and torch tensors (the
    ensemble's training, :mod:`alignpref.posterior.ensemble`) run the same code; ``activation`` is
    the hidden layers' activation in the arrays' library. The first layer is one matrix product for
    all networks (they share the inputs).
    """
    n_rows, n_items = params.shape[0], items.shape[0]
    hidden = items
    for index, (weights, biases, fan_in, fan_out) in enumerate(layout.layers):
        matrix = params[:, weights].reshape(n_rows, fan_in, fan_out)
        if index == 0:
            # (n, d) @ (d, R fan_out): the networks side by side, then (R, n, fan_out).
            stacked = items @ matrix.swapaxes(0, 1).reshape(fan_in, n_rows * fan_out)
            hidden = stacked.reshape(n_items, n_rows, fan_out).swapaxes(0, 1)
        elif biases is None:
            # The output: a product and a sum (a batched matrix-vector product is several times slower in torch).
            return (hidden * params[:, None, weights]).sum(-1)
        else:
            hidden = hidden @ matrix
        if biases is not None:
            hidden = activation(hidden + params[:, None, biases])
    return hidden[:, :, 0]


class MLPReward(RewardFamily):
    """A neural reward ``R(x) = f(x; theta) + f(x; theta_prior)``: a network plus its randomized prior function.

    Items are feature vectors ``(n_items, d)``. ``f`` is a fully connected network with the
    ``hidden`` layers (``activation`` after each) and one linear output. A parameter vector holds two
    networks of the same :class:`MLPLayout`: the trained one, ``theta`` (the first ``layout.size``
    entries), and the randomized prior function of Osband et al. (2018), ``theta_prior`` (the last
    ``layout.size`` entries), drawn once from the prior and never trained
    (:class:`~alignpref.posterior.EnsemblePosterior`). So each row of a ``(M, 2 layout.size)``
    batch is a complete reward: the acquisitions and the metrics evaluate the members of an ensemble
    like any other samples, without knowing which member a row is. Evaluation is numpy (no torch).

    Args:
        hidden: the widths of the hidden layers, positive ints; ``()`` is a linear reward.
        activation: ``"relu"`` or ``"tanh"``.
    """

    def __init__(self, hidden: Iterable[int] = (64,), activation: str = "relu") -> None:
        if isinstance(hidden, str) or not isinstance(hidden, Iterable):
            raise InvalidInputError("hidden", f"expected a tuple of layer widths (positive ints), got {hidden!r}")
        widths = tuple(hidden)
        for width in widths:
            if isinstance(width, bool) or not isinstance(width, numbers.Integral) or int(width) < 1:
                raise InvalidInputError("hidden", f"layer widths must be positive ints, got {width!r} in {widths!r}")
        if activation not in MLP_ACTIVATIONS:
            raise InvalidInputError(
                "activation", f"unknown activation {activation!r}; choose one of {', '.join(MLP_ACTIVATIONS)}"
            )
        self.hidden = tuple(int(width) for width in widths)
        self.activation = activation

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MLPReward) and (self.hidden, self.activation) == (other.hidden, other.activation)

    def __hash__(self) -> int:
        return hash((MLPReward, self.hidden, self.activation))

    def __repr__(self) -> str:
        return f"MLPReward(hidden={self.hidden!r}, activation={self.activation!r})"

    def layout(self, n_features: int) -> MLPLayout:
        """The layout of one network on ``n_features`` inputs (a parameter vector holds two)."""
        return MLPLayout(positive_int(n_features, "n_features"), self.hidden)

    def check_items(self, items: Any, name: str = "items") -> FloatArray:
        return as_float_array(items, name, ndim=2, min_size=1)

    def parameter_dimension(self, items: Any) -> int:
        return 2 * self.layout(int(np.shape(items)[1])).size

    def feature_vectors(self, items: Any) -> FloatArray:
        return np.asarray(items, dtype=np.float64)

    def __call__(self, params: FloatArray, items: FloatArray) -> FloatArray:
        layout = self.layout(items.shape[1])
        if params.ndim != 2 or params.shape[1] != 2 * layout.size:
            raise InvalidInputError(
                "params",
                f"expected rows of {2 * layout.size} parameters (two networks of {layout.size} on "
                f"{layout.n_features} features), got shape {params.shape}",
            )
        n_rows = params.shape[0]
        networks = params.reshape(2 * n_rows, layout.size)  # row 2m: member m's network, 2m + 1: its prior function
        rewards = np.empty((n_rows, items.shape[0]))
        width = max(layout.widths)
        block = max(1, _MLP_BLOCK_ENTRIES // (2 * n_rows * width))
        for start in range(0, items.shape[0], block):
            outputs = mlp_forward(layout, networks, items[start : start + block], self.activation_function)
            rewards[:, start : start + block] = outputs.reshape(n_rows, 2, -1).sum(axis=1)
        return rewards

    def activation_function(self, values: FloatArray) -> FloatArray:
        """The activation, in numpy."""
        activated: FloatArray = np.maximum(values, 0.0) if self.activation == "relu" else np.tanh(values)
        return activated
