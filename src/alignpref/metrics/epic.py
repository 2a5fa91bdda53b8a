"""EPIC distance (Gleave et al. 2021) and the alignment ``f^EPIC = -EPIC``.

EPIC compares rewards ``r(s, a, s')`` of transitions after removing potential
shaping. The canonically shaped reward is

    C(r)(s, a, s') = r(s, a, s') + gamma E[r(s', A, S')] - E[r(s, A, S')] - gamma E[r(S, A, S')]

with ``S, S'`` from a state distribution and ``A`` from an action
distribution, all independent; EPIC is the Pearson distance
``sqrt((1 - corr) / 2)`` of the canonical rewards over a coverage
distribution of transitions. It lies in ``[0, 1]``, is 0 for rewards equal up
to potential shaping and positive scaling, and satisfies the triangle
inequality.

Expectations use **one shared sample set** for every reward compared: ``m``
state samples ``S_j`` and action samples ``A_j``; ``E[r(x, A, S')]`` averages
``r(x, A_j, S_j)`` and ``E[r(S, A, S')]`` averages ``r(S_j, A_j, S_{j+1})``
(indices mod ``m``). Because the same states play ``S`` and ``S'``, shaping
invariance holds exactly on the samples, not only in expectation.

Two exact reductions avoid the ``n m`` reward evaluations of the general case:

- :class:`NextStateReward`, ``r = g(s')``: ``C(r) = g(s') - mean_j g(S_j)``, so
  EPIC is the Pearson distance of ``g`` over the coverage next states.
- :class:`LinearTransitionReward`, ``r = w . phi(s, a, s')``: ``C(r) = w . psi``
  with canonical features ``psi`` computed once, hence
  ``corr(w, w') = w' Sigma w / sqrt(w' Sigma w' . w Sigma w)`` with ``Sigma``
  the coverage covariance of ``psi`` (a ``d x d`` matrix instead of ``n`` samples).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array, fraction, sample_weights
from alignpref.errors import InvalidInputError
from alignpref.metrics.base import AlignmentMetric

FloatArray = NDArray[np.float64]

#: Reward entries evaluated per block in the general canonicalization.
_BLOCK_ENTRIES = 4_000_000


@dataclass(frozen=True)
class Transitions:
    """A batch of ``n`` transitions ``(s, a, s')``.

    Attributes:
        states: ``(n, d_s)``.
        actions: ``(n, d_a)``.
        next_states: ``(n, d_s)``.
    """

    states: FloatArray
    actions: FloatArray
    next_states: FloatArray

    def __post_init__(self) -> None:
        states = as_float_array(self.states, "states", ndim=2, min_size=1)
        actions = as_float_array(self.actions, "actions", ndim=2, min_size=1)
        next_states = as_float_array(self.next_states, "next_states", ndim=2, min_size=1)
        if next_states.shape != states.shape:
            raise InvalidInputError("next_states", f"expected shape {states.shape} like states, got {next_states.shape}")
        if actions.shape[0] != states.shape[0]:
            raise InvalidInputError("actions", f"expected {states.shape[0]} rows like states, got {actions.shape[0]}")
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "next_states", next_states)

    def __len__(self) -> int:
        return int(self.states.shape[0])


TransitionReward = Callable[[FloatArray, Transitions], FloatArray]
"""``r(params (M, p), transitions (n)) -> (M, n)``."""


class NextStateReward:
    """A transition reward that depends on the next state only: ``r(s, a, s') = g(params, s')``.

    Args:
        state_reward: ``g(params (M, p), states (n, d_s)) -> (M, n)``.
    """

    def __init__(self, state_reward: Callable[[FloatArray, FloatArray], FloatArray]) -> None:
        self.state_reward = state_reward

    def __call__(self, params: FloatArray, transitions: Transitions) -> FloatArray:
        return self.state_reward(params, transitions.next_states)


class LinearTransitionReward:
    """A transition reward linear in transition features: ``r(s, a, s') = w . phi(s, a, s')``.

    Args:
        features: ``phi(transitions (n)) -> (n, d)``.
    """

    def __init__(self, features: Callable[[Transitions], FloatArray]) -> None:
        self.features = features

    def __call__(self, params: FloatArray, transitions: Transitions) -> FloatArray:
        return params @ np.asarray(self.features(transitions), dtype=np.float64).T


def _mean_sample_batches(
    coverage: Transitions, state_samples: FloatArray, action_samples: FloatArray
) -> tuple[Transitions, Transitions, Transitions]:
    """The transitions whose rewards give the three expectations of the canonical shaping.

    Returns ``(from_next, from_current, between_samples)`` of ``n m``, ``n m`` and
    ``m`` transitions: ``(s'_i, A_j, S_j)``, ``(s_i, A_j, S_j)`` and ``(S_j, A_j, S_{j+1})``,
    ordered with ``i`` major.
    """
    n, m = len(coverage), state_samples.shape[0]
    tiled_actions = np.tile(action_samples, (n, 1))
    tiled_states = np.tile(state_samples, (n, 1))
    from_next = Transitions(np.repeat(coverage.next_states, m, axis=0), tiled_actions, tiled_states)
    from_current = Transitions(np.repeat(coverage.states, m, axis=0), tiled_actions, tiled_states)
    between = Transitions(state_samples, action_samples, np.roll(state_samples, -1, axis=0))
    return from_next, from_current, between


def canonically_shaped_rewards(
    reward: TransitionReward,
    params: Any,
    coverage: Transitions,
    state_samples: Any,
    action_samples: Any,
    discount: float,
) -> FloatArray:
    """``C(r_w)`` on the coverage transitions for every parameter row, by the general sample formula.

    Args:
        reward: transition reward ``r(params, transitions) -> (M, n)``.
        params: ``(M, p)`` parameters.
        coverage: the ``n`` transitions the distance is measured on.
        state_samples: ``(m, d_s)`` draws of the state distribution (``m >= 2``).
        action_samples: ``(m, d_a)`` draws of the action distribution.
        discount: ``gamma`` in ``[0, 1]``.

    Returns:
        ``(M, n)`` canonically shaped rewards.
    """
    matrix = as_float_array(params, "params", ndim=2, min_size=1)
    states, actions = _check_samples(coverage, state_samples, action_samples)
    gamma = fraction(discount, "discount", open_interval=False)
    from_next, from_current, between = _mean_sample_batches(coverage, states, actions)
    n, m = len(coverage), states.shape[0]
    rows = max(1, _BLOCK_ENTRIES // (2 * n * m))
    blocks = []
    for start in range(0, matrix.shape[0], rows):
        block = matrix[start : start + rows]
        direct = reward(block, coverage)
        next_mean = reward(block, from_next).reshape(-1, n, m).mean(axis=2)
        current_mean = reward(block, from_current).reshape(-1, n, m).mean(axis=2)
        sample_mean = reward(block, between).mean(axis=1, keepdims=True)
        blocks.append(direct + gamma * next_mean - current_mean - gamma * sample_mean)
    return np.concatenate(blocks)


def epic_distance_matrix(canonical_a: Any, canonical_b: Any, weights: Any = None) -> FloatArray:
    """Pearson distance ``sqrt((1 - corr) / 2)`` between rows of canonical rewards.

    Args:
        canonical_a: ``(Ma, n)`` canonically shaped rewards on ``n`` coverage transitions.
        canonical_b: ``(Mb, n)``.
        weights: optional ``(n,)`` coverage probabilities (default uniform).

    Returns:
        ``(Ma, Mb)`` distances in ``[0, 1]``. A reward constant on the coverage
        (zero variance) has correlation 0 with everything: distance ``sqrt(1/2)``.
    """
    a = as_float_array(canonical_a, "canonical_a", ndim=2, min_size=1)
    b = as_float_array(canonical_b, "canonical_b", ndim=2, min_size=1)
    if a.shape[1] != b.shape[1]:
        raise InvalidInputError("canonical_b", f"expected {a.shape[1]} transitions like canonical_a, got {b.shape[1]}")
    w = sample_weights(weights, a.shape[1], "weights")
    return _pearson_distance(_standardize(a, w), _standardize(b, w))


def _standardize(values: FloatArray, weights: FloatArray) -> FloatArray:
    """Rows centred and scaled so that the weighted correlation is a plain dot product."""
    centred = values - (values @ weights)[:, None]
    scaled = centred * np.sqrt(weights)[None, :]
    norms = np.linalg.norm(scaled, axis=1, keepdims=True)
    return scaled / np.where(norms > 1e-300, norms, np.inf)


def _pearson_distance(standard_a: FloatArray, standard_b: FloatArray) -> FloatArray:
    correlation = np.clip(standard_a @ standard_b.T, -1.0, 1.0)
    return np.sqrt((1.0 - correlation) / 2.0)


def _check_samples(coverage: Transitions, state_samples: Any, action_samples: Any) -> tuple[FloatArray, FloatArray]:
    if not isinstance(coverage, Transitions):
        raise InvalidInputError("coverage", f"expected Transitions, got {type(coverage).__name__}")
    states = as_float_array(state_samples, "state_samples", ndim=2)
    actions = as_float_array(action_samples, "action_samples", ndim=2)
    if states.shape[0] < 2:
        raise InvalidInputError("state_samples", f"need at least 2 state samples, got {states.shape[0]}")
    if states.shape[1] != coverage.states.shape[1]:
        raise InvalidInputError("state_samples", f"expected state dimension {coverage.states.shape[1]}, got {states.shape[1]}")
    if actions.shape != (states.shape[0], coverage.actions.shape[1]):
        raise InvalidInputError(
            "action_samples", f"expected shape {(states.shape[0], coverage.actions.shape[1])}, got {actions.shape}"
        )
    return states, actions


class EPICAlignment(AlignmentMetric):
    """``f^EPIC = -EPIC`` on a coverage set of target-domain transitions.

    Args:
        reward: transition reward; :class:`NextStateReward` and
            :class:`LinearTransitionReward` use their exact reductions, any other
            callable ``r(params, transitions) -> (M, n)`` the general formula.
        coverage: ``n`` transitions the correlation is taken over.
        state_samples: ``(m, d_s)`` draws of the state distribution (shared by all rewards).
        action_samples: ``(m, d_a)`` draws of the action distribution.
        discount: ``gamma``.
        coverage_weights: optional ``(n,)`` probabilities of the coverage transitions.
    """

    name = "epic"

    def __init__(
        self,
        reward: TransitionReward,
        coverage: Transitions,
        state_samples: Any,
        action_samples: Any,
        discount: float = 0.99,
        coverage_weights: Any = None,
    ) -> None:
        if not callable(reward):
            raise InvalidInputError("reward", f"expected a transition reward callable, got {type(reward).__name__}")
        self.transition_reward = reward
        self.coverage = coverage
        self.state_samples, self.action_samples = _check_samples(coverage, state_samples, action_samples)
        self.discount = fraction(discount, "discount", open_interval=False)
        self.coverage_weights = sample_weights(coverage_weights, len(coverage), "coverage_weights")
        if isinstance(reward, LinearTransitionReward):
            self._features = self._canonical_features(reward)
            centred = self._features - self.coverage_weights @ self._features
            self._covariance = (centred * self.coverage_weights[:, None]).T @ centred

    def _canonical_features(self, reward: LinearTransitionReward) -> FloatArray:
        """``psi (n, d)``: canonical shaping applied to the features (it is linear)."""
        from_next, from_current, between = _mean_sample_batches(self.coverage, self.state_samples, self.action_samples)
        n, m = len(self.coverage), self.state_samples.shape[0]

        def features(transitions: Transitions) -> FloatArray:
            return as_float_array(reward.features(transitions), "transition features", ndim=2)

        direct = features(self.coverage)
        next_mean = features(from_next).reshape(n, m, -1).mean(axis=1)
        current_mean = features(from_current).reshape(n, m, -1).mean(axis=1)
        sample_mean = features(between).mean(axis=0)
        return direct + self.discount * next_mean - current_mean - self.discount * sample_mean

    def canonical_rewards(self, params: FloatArray) -> FloatArray:
        """``(M, n)`` canonically shaped rewards of ``params (M, p)`` on the coverage."""
        if isinstance(self.transition_reward, LinearTransitionReward):
            return params @ self._features.T
        if isinstance(self.transition_reward, NextStateReward):
            on_coverage = self.transition_reward.state_reward(params, self.coverage.next_states)
            return on_coverage - self.transition_reward.state_reward(params, self.state_samples).mean(axis=1, keepdims=True)
        return canonically_shaped_rewards(
            self.transition_reward, params, self.coverage, self.state_samples, self.action_samples, self.discount
        )

    def distance_matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        """EPIC distances ``(Ma, Mb)`` in ``[0, 1]``."""
        if isinstance(self.transition_reward, LinearTransitionReward):
            cross = params_a @ self._covariance @ params_b.T
            scale_a = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", params_a, self._covariance, params_a), 0.0))
            scale_b = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", params_b, self._covariance, params_b), 0.0))
            denominator = scale_a[:, None] * scale_b[None, :]
            correlation = np.divide(cross, denominator, out=np.zeros_like(cross), where=denominator > 1e-300)
            return np.sqrt((1.0 - np.clip(correlation, -1.0, 1.0)) / 2.0)
        standard_a = _standardize(self.canonical_rewards(params_a), self.coverage_weights)
        standard_b = standard_a if params_b is params_a else _standardize(self.canonical_rewards(params_b), self.coverage_weights)
        return _pearson_distance(standard_a, standard_b)

    def matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        return -self.distance_matrix(params_a, params_b)
