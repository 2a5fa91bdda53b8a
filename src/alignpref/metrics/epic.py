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

**Expectations.** Every reward compared uses the same state samples ``S_j``
and action samples ``A_l``, in one of two ways:

- Monte Carlo (no weights given): ``m`` states and ``m`` actions drawn
  independently, used in pairs: ``E[r(x, A, S')]`` averages ``r(x, A_j, S_j)``
  and ``E[r(S, A, S')]`` averages ``r(S_j, A_j, S_{j+1})`` (indices mod ``m``),
  ``n m + m`` reward evaluations. Because the same states play ``S`` and
  ``S'``, shaping invariance holds exactly on the samples.
- Exact (``state_weights`` and/or ``action_weights`` given; a missing one
  means equal weights): the samples are the support of finite distributions
  with those probabilities, and the expectations are the exact sums over every
  combination, ``E[r(x, A, S')] = sum_{l, j} alpha_l sigma_j r(x, A_l, S_j)``
  and ``E[r(S, A, S')] = sum_{j, l, j'} sigma_j alpha_l sigma_j' r(S_j, A_l, S_j')``:
  ``n m_a m_s + m_s^2 m_a`` evaluations, for small finite (tabular) distributions.

Two exact reductions avoid the reward evaluations of the general case:

- :class:`NextStateReward`, ``r = g(s')``: ``C(r) = g(s') - E[g(S)]``, so
  EPIC is the Pearson distance of ``g`` over the coverage next states.
- :class:`LinearTransitionReward`, ``r = w . phi(s, a, s')``: ``C(r) = w . psi``
  with canonical features ``psi`` computed once. With ``Psi = R^T R`` the
  weighted centred ``psi`` factored by QR, the standardized canonical reward
  of ``w`` is ``R w / |R w|`` in ``d`` dimensions instead of ``n``.

**Numerics.** A reward whose canonical form is zero up to the rounding of
the canonicalization (a pure shaping reward: about ``1e-16`` times its scale)
has no direction to correlate: it counts as constant when its weighted
standard deviation is below a bound on that rounding error,
``2 (3 c + 4 n + 4 n d + 32) u`` times the largest reward (or ``sum_k |w_k|``
times the largest feature ``k``) met in the canonicalization, with ``c`` the
terms of the largest expectation, ``n`` the coverage size, ``d`` the feature
count of a linear reward (0 otherwise) and ``u = 2^-53`` (the rounding of
``c``-term means, the four-term sum, the centring and the QR). A constant
reward has correlation 0 with everything: distance ``sqrt(1/2)``, the value
the linear, next-state and general paths all give. Rounding inside the reward
function itself (a difference of large potentials) is beyond this bound.
Distances are ``|u_a - u_b| / 2`` of the standardized (unit) canonical
rewards, which equals ``sqrt((1 - corr) / 2)`` without its cancellation near
``corr = 1`` (``1e-8`` for equivalent rewards): see
:func:`alignpref.metrics._distances.row_distances`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import as_float_array, fraction, sample_weights
from alignpref.errors import InvalidInputError
from alignpref.metrics._distances import row_distances
from alignpref.metrics.base import AlignmentMetric

FloatArray = NDArray[np.float64]

#: Reward entries evaluated per block in the general canonicalization.
_BLOCK_ENTRIES = 4_000_000
_UNIT_ROUNDOFF = 2.0**-53
_HALF_SQRT = float(np.sqrt(0.5))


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
            raise InvalidInputError(
                "next_states", f"expected shape {states.shape} like states, got {next_states.shape}"
            )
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
        return params @ as_float_array(self.features(transitions), "transition features", ndim=2).T


@dataclass(frozen=True)
class _Expectations:
    """The sample combinations (and their weights) behind the three expectations of the canonical shaping.

    Attributes:
        actions, next_states: ``(c, d_a)``, ``(c, d_s)``: the ``(A, S')`` pairs of ``E[r(x, A, S')]``.
        weights: ``(c,)`` their probabilities, ``None`` for equal weights (a plain mean).
        between: the ``c2`` transitions ``(S, A, S')`` of ``E[r(S, A, S')]``.
        between_weights: ``(c2,)``, ``None`` for equal weights.
        states, action_samples: the ``(m_s, d_s)`` and ``(m_a, d_a)`` samples given.
        state_weights, action_weights: their probabilities (``None``: Monte Carlo draws); the state
            weights also give the next-state reduction's ``E[g(S)]``.
    """

    actions: FloatArray
    next_states: FloatArray
    weights: FloatArray | None
    between: Transitions
    between_weights: FloatArray | None
    states: FloatArray
    action_samples: FloatArray
    state_weights: FloatArray | None
    action_weights: FloatArray | None

    @property
    def n_terms(self) -> int:
        """Terms of the largest expectation (for the rounding bound)."""
        return max(int(self.actions.shape[0]), len(self.between))


def _expectations(
    states: FloatArray, actions: FloatArray, state_weights: FloatArray | None, action_weights: FloatArray | None
) -> _Expectations:
    """Paired Monte Carlo samples without weights, every combination with them (see the module doc)."""
    if state_weights is None and action_weights is None:
        between = Transitions(states, actions, np.roll(states, -1, axis=0))
        return _Expectations(actions, states, None, between, None, states, actions, None, None)
    sigma = np.full(states.shape[0], 1.0 / states.shape[0]) if state_weights is None else state_weights
    alpha = np.full(actions.shape[0], 1.0 / actions.shape[0]) if action_weights is None else action_weights
    m_s, m_a = states.shape[0], actions.shape[0]
    # (A_l, S_j), l major.
    pair_actions, pair_states = np.repeat(actions, m_s, axis=0), np.tile(states, (m_a, 1))
    pair_weights = np.outer(alpha, sigma).ravel()
    # (S_j, A_l, S_j'), j major, then l, then j'.
    between = Transitions(
        np.repeat(states, m_a * m_s, axis=0), np.tile(pair_actions, (m_s, 1)), np.tile(pair_states, (m_s, 1))
    )
    between_weights = np.outer(sigma, pair_weights).ravel()
    return _Expectations(
        pair_actions, pair_states, pair_weights, between, between_weights, states, actions, sigma, alpha
    )


def _expectation(values: FloatArray, weights: FloatArray | None) -> FloatArray:
    """Mean over the last axis, weighted by ``weights`` (``None``: equal weights)."""
    return values.mean(axis=-1) if weights is None else values @ weights


def _rounding_factor(n_terms: int, n_coverage: int, n_features: int = 0) -> float:
    """Bound on the canonical rewards' rounding error (weighted RMS) per unit of reward scale (module doc)."""
    return 2.0 * (3 * n_terms + 4 * n_coverage + 4 * n_coverage * n_features + 32) * _UNIT_ROUNDOFF


def _canonicalize(
    evaluate: Callable[[Transitions], FloatArray], coverage: Transitions, expectations: _Expectations, discount: float
) -> tuple[FloatArray, FloatArray]:
    """``C`` of every row of ``evaluate(transitions) -> (rows, T)`` on the coverage, by the general formula.

    Returns:
        ``(rows, n)`` canonical values and ``(rows,)`` largest ``|value|`` met in any evaluation.
    """
    n, n_inner = len(coverage), expectations.actions.shape[0]
    direct = evaluate(coverage)
    n_rows = direct.shape[0]
    scale = np.abs(direct).max(axis=1)
    next_mean, current_mean = np.empty((n_rows, n)), np.empty((n_rows, n))
    chunk = max(1, _BLOCK_ENTRIES // (2 * n_rows * n_inner))
    for start in range(0, n, chunk):
        part = slice(start, min(start + chunk, n))
        size = part.stop - part.start
        tiled_actions = np.tile(expectations.actions, (size, 1))
        tiled_states = np.tile(expectations.next_states, (size, 1))
        for origins, target in ((coverage.next_states, next_mean), (coverage.states, current_mean)):
            batch = Transitions(np.repeat(origins[part], n_inner, axis=0), tiled_actions, tiled_states)
            values = evaluate(batch).reshape(n_rows, size, n_inner)
            scale = np.maximum(scale, np.abs(values).max(axis=(1, 2)))
            target[:, part] = _expectation(values, expectations.weights)
    between, weights = expectations.between, expectations.between_weights
    step = max(1, _BLOCK_ENTRIES // n_rows)
    if len(between) <= step:
        values = evaluate(between)
        scale = np.maximum(scale, np.abs(values).max(axis=1))
        sample_mean = _expectation(values, weights)
    else:
        sample_mean = np.zeros(n_rows)
        for start in range(0, len(between), step):
            part = slice(start, min(start + step, len(between)))
            piece = Transitions(between.states[part], between.actions[part], between.next_states[part])
            values = evaluate(piece)
            scale = np.maximum(scale, np.abs(values).max(axis=1))
            sample_mean += values.sum(axis=1) / len(between) if weights is None else values @ weights[part]
    canonical = direct + discount * next_mean - current_mean - discount * sample_mean[:, None]
    return canonical, scale


def _reward_canonicalization(
    reward: TransitionReward, params: FloatArray, coverage: Transitions, expectations: _Expectations, discount: float
) -> tuple[FloatArray, FloatArray]:
    """``C(r_w)`` ``(M, n)`` and the rounding bound ``(M,)`` of each row, in blocks of parameter rows."""
    n = len(coverage)
    rows = max(1, _BLOCK_ENTRIES // (2 * n * expectations.actions.shape[0]))
    canonical, noise = [], []
    for start in range(0, params.shape[0], rows):
        block = params[start : start + rows]
        values, scale = _canonicalize(partial(reward, block), coverage, expectations, discount)
        canonical.append(values)
        noise.append(_rounding_factor(expectations.n_terms, n) * scale)
    return np.concatenate(canonical), np.concatenate(noise)


def canonically_shaped_rewards(
    reward: TransitionReward,
    params: Any,
    coverage: Transitions,
    state_samples: Any,
    action_samples: Any,
    discount: float,
    *,
    state_weights: Any = None,
    action_weights: Any = None,
    return_noise: bool = False,
) -> FloatArray | tuple[FloatArray, FloatArray]:
    """``C(r_w)`` on the coverage transitions for every parameter row, by the general sample formula.

    Args:
        reward: transition reward ``r(params, transitions) -> (M, n)``.
        params: ``(M, p)`` parameters.
        coverage: the ``n`` transitions the distance is measured on.
        state_samples: ``(m_s, d_s)`` states: Monte Carlo draws (``m_s >= 2``), or the support of a finite
            state distribution when weights are given.
        action_samples: ``(m_a, d_a)`` actions (``m_a = m_s`` for Monte Carlo draws).
        discount: ``gamma`` in ``[0, 1]``.
        state_weights: optional ``(m_s,)`` probabilities of the states: exact expectations (module doc).
        action_weights: optional ``(m_a,)`` probabilities of the actions: exact expectations.
        return_noise: also return the bound on each row's rounding error, to pass to
            :func:`epic_distance_matrix`.

    Returns:
        ``(M, n)`` canonically shaped rewards, and with ``return_noise`` the ``(M,)`` bounds.
    """
    matrix = as_float_array(params, "params", ndim=2, min_size=1)
    expectations = _checked_expectations(coverage, state_samples, action_samples, state_weights, action_weights)
    gamma = fraction(discount, "discount", open_interval=False)
    canonical, noise = _reward_canonicalization(reward, matrix, coverage, expectations, gamma)
    return (canonical, noise) if return_noise else canonical


def epic_distance_matrix(
    canonical_a: Any, canonical_b: Any, weights: Any = None, *, noise_a: Any = None, noise_b: Any = None
) -> FloatArray:
    """Pearson distance ``sqrt((1 - corr) / 2)`` between rows of canonical rewards.

    Args:
        canonical_a: ``(Ma, n)`` canonically shaped rewards on ``n`` coverage transitions.
        canonical_b: ``(Mb, n)``.
        weights: optional ``(n,)`` coverage probabilities (default uniform).
        noise_a: optional ``(Ma,)`` bounds on the rounding error of each row (as returned by
            :func:`canonically_shaped_rewards` with ``return_noise``): a row whose weighted standard
            deviation is below it counts as constant. Default: the rounding of the centring alone.
        noise_b: ``(Mb,)``, likewise.

    Returns:
        ``(Ma, Mb)`` distances in ``[0, 1]``. A reward constant on the coverage
        (zero variance, up to the noise) has correlation 0 with everything: distance ``sqrt(1/2)``.
    """
    a = as_float_array(canonical_a, "canonical_a", ndim=2, min_size=1)
    b = as_float_array(canonical_b, "canonical_b", ndim=2, min_size=1)
    if a.shape[1] != b.shape[1]:
        raise InvalidInputError("canonical_b", f"expected {a.shape[1]} transitions like canonical_a, got {b.shape[1]}")
    w = sample_weights(weights, a.shape[1], "weights")
    standard_a = _standardize(a, w, _checked_noise(noise_a, a, "noise_a"))
    standard_b = _standardize(b, w, _checked_noise(noise_b, b, "noise_b"))
    return _pearson_distance(standard_a, standard_b)


def _checked_noise(noise: Any, values: FloatArray, name: str) -> FloatArray:
    if noise is None:
        centring: FloatArray = _rounding_factor(0, values.shape[1]) * np.abs(values).max(axis=1)
        return centring
    checked = as_float_array(noise, name, ndim=1)
    if checked.shape != (values.shape[0],) or (checked < 0).any():
        raise InvalidInputError(name, f"expected {values.shape[0]} bounds >= 0 (one per row), got {checked.tolist()}")
    return checked


@dataclass(frozen=True)
class _Standardized:
    """Rows scaled to unit length (``units``), and which rows are constant up to rounding (their unit rows are 0)."""

    units: FloatArray
    constant: NDArray[np.bool_]


def _standardize(values: FloatArray, weights: FloatArray, noise: FloatArray) -> _Standardized:
    """Rows centred and scaled so that the weighted correlation is a plain dot product of unit vectors."""
    centred = values - (values @ weights)[:, None]
    scaled = centred * np.sqrt(weights)[None, :]
    return _unit_rows(scaled, noise)


def _unit_rows(vectors: FloatArray, noise: FloatArray) -> _Standardized:
    norms = np.linalg.norm(vectors, axis=1)
    constant = ~(norms > noise)  # a norm of 0 with a noise of 0 is constant too
    units = vectors / np.where(constant, np.inf, norms)[:, None]
    return _Standardized(units, constant)


def _pearson_distance(standard_a: _Standardized, standard_b: _Standardized) -> FloatArray:
    """``|u_a - u_b| / 2`` of unit rows (``sqrt((1 - corr) / 2)`` without cancellation); ``sqrt(1/2)`` for constants."""
    same = standard_b is standard_a
    distances = row_distances(standard_a.units, standard_a.units if same else standard_b.units)
    distances *= 0.5
    np.minimum(distances, 1.0, out=distances)  # |u - v| <= 2 up to rounding
    distances[standard_a.constant, :] = _HALF_SQRT
    distances[:, standard_b.constant] = _HALF_SQRT
    return distances


def _checked_expectations(
    coverage: Transitions, state_samples: Any, action_samples: Any, state_weights: Any, action_weights: Any
) -> _Expectations:
    if not isinstance(coverage, Transitions):
        raise InvalidInputError("coverage", f"expected Transitions, got {type(coverage).__name__}")
    states = as_float_array(state_samples, "state_samples", ndim=2)
    actions = as_float_array(action_samples, "action_samples", ndim=2)
    exact = state_weights is not None or action_weights is not None
    if states.shape[0] < (1 if exact else 2):
        raise InvalidInputError(
            "state_samples", f"need at least {1 if exact else 2} state samples, got {states.shape[0]}"
        )
    if states.shape[1] != coverage.states.shape[1]:
        raise InvalidInputError(
            "state_samples", f"expected state dimension {coverage.states.shape[1]}, got {states.shape[1]}"
        )
    if actions.shape[1:] != coverage.actions.shape[1:] or actions.shape[0] < 1:
        raise InvalidInputError(
            "action_samples", f"expected action dimension {coverage.actions.shape[1]}, got shape {actions.shape}"
        )
    if not exact and actions.shape[0] != states.shape[0]:
        raise InvalidInputError(
            "action_samples",
            f"Monte Carlo samples are used in pairs: expected {states.shape[0]} actions like the states, "
            f"got {actions.shape[0]} (give state_weights/action_weights for exact expectations over all pairs)",
        )
    sigma = None if state_weights is None else sample_weights(state_weights, states.shape[0], "state_weights")
    alpha = None if action_weights is None else sample_weights(action_weights, actions.shape[0], "action_weights")
    return _expectations(states, actions, sigma, alpha)


class EPICAlignment(AlignmentMetric):
    """``f^EPIC = -EPIC`` on a coverage set of target-domain transitions.

    Args:
        reward: transition reward; :class:`NextStateReward` and
            :class:`LinearTransitionReward` use their exact reductions, any other
            callable ``r(params, transitions) -> (M, n)`` the general formula.
        coverage: ``n`` transitions the correlation is taken over.
        state_samples: ``(m_s, d_s)`` states, shared by all rewards: Monte Carlo draws of the state
            distribution, or the support of a finite one when weights are given (module doc).
        action_samples: ``(m_a, d_a)`` actions, likewise (``m_a = m_s`` for Monte Carlo draws).
        discount: ``gamma``.
        coverage_weights: optional ``(n,)`` probabilities of the coverage transitions.
        state_weights: optional ``(m_s,)`` probabilities of the states: exact expectations.
        action_weights: optional ``(m_a,)`` probabilities of the actions: exact expectations.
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
        state_weights: Any = None,
        action_weights: Any = None,
    ) -> None:
        if not callable(reward):
            raise InvalidInputError("reward", f"expected a transition reward callable, got {type(reward).__name__}")
        self.transition_reward = reward
        self.coverage = coverage
        self._expectations = _checked_expectations(
            coverage, state_samples, action_samples, state_weights, action_weights
        )
        self.state_samples, self.action_samples = self._expectations.states, self._expectations.action_samples
        self.state_weights, self.action_weights = self._expectations.state_weights, self._expectations.action_weights
        self.discount = fraction(discount, "discount", open_interval=False)
        self.coverage_weights = sample_weights(coverage_weights, len(coverage), "coverage_weights")
        if isinstance(reward, LinearTransitionReward):
            self._features, feature_scale = self._canonical_features(reward)
            centred = self._features - self.coverage_weights @ self._features
            # Psi = R^T R with Psi the weighted covariance of psi: |R w| is the standard deviation of w . psi.
            self._factor = cast(FloatArray, np.linalg.qr(centred * np.sqrt(self.coverage_weights)[:, None], mode="r"))
            n_features = self._features.shape[1]
            self._feature_noise = (
                _rounding_factor(self._expectations.n_terms, len(coverage), n_features) * feature_scale
            )

    def _canonical_features(self, reward: LinearTransitionReward) -> tuple[FloatArray, FloatArray]:
        """``psi (n, d)``, the canonical shaping of the features (it is linear), and each feature's largest value."""

        def features(transitions: Transitions) -> FloatArray:
            return as_float_array(reward.features(transitions), "transition features", ndim=2).T

        canonical, scale = _canonicalize(features, self.coverage, self._expectations, self.discount)
        return canonical.T, scale

    def canonical_rewards(self, params: FloatArray) -> FloatArray:
        """``(M, n)`` canonically shaped rewards of ``params (M, p)`` on the coverage."""
        return self._canonical_rewards_and_noise(params)[0]

    def _canonical_rewards_and_noise(self, params: FloatArray) -> tuple[FloatArray, FloatArray]:
        reward = self.transition_reward
        if isinstance(reward, LinearTransitionReward):
            return params @ self._features.T, np.abs(params) @ self._feature_noise
        expectations = self._expectations
        if isinstance(reward, NextStateReward):
            on_coverage = reward.state_reward(params, self.coverage.next_states)
            on_samples = reward.state_reward(params, expectations.states)
            scale = np.maximum(np.abs(on_coverage).max(axis=1), np.abs(on_samples).max(axis=1))
            noise = _rounding_factor(expectations.states.shape[0], len(self.coverage)) * scale
            return on_coverage - _expectation(on_samples, expectations.state_weights)[:, None], noise
        return _reward_canonicalization(reward, params, self.coverage, expectations, self.discount)

    def _standardized(self, params: FloatArray) -> _Standardized:
        if isinstance(self.transition_reward, LinearTransitionReward):
            return _unit_rows(params @ self._factor.T, np.abs(params) @ self._feature_noise)
        canonical, noise = self._canonical_rewards_and_noise(params)
        return _standardize(canonical, self.coverage_weights, noise)

    def distance_matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        """EPIC distances ``(Ma, Mb)`` in ``[0, 1]``."""
        standard_a = self._standardized(params_a)
        standard_b = standard_a if params_b is params_a else self._standardized(params_b)
        return _pearson_distance(standard_a, standard_b)

    def matrix(self, params_a: FloatArray, params_b: FloatArray) -> FloatArray:
        distances = self.distance_matrix(params_a, params_b)
        return np.subtract(0.0, distances, out=distances)
