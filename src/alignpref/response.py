"""The human response model: Boltzmann-rational choice among the items of a query.

``P(q = xi | Q, R) = exp(beta R(xi)) / sum_{xi' in Q} exp(beta R(xi'))`` (the
paper's human response model).

Numerics: for any finite rewards and any finite beta > 0 every result is
accurate to a few roundings (tests check it against exact arithmetic for
rewards up to 1.8e308 and beta up to 1e10), and never NaN. The softmax is
taken from the gaps ``beta (R(xi) - max_Q R) <= 0``: the difference is taken
before the scaling (``beta R`` alone overflows for large rewards, and
``inf - inf`` is NaN), of halved rewards so that the difference of two finite
rewards cannot overflow either (halving is exact above ``2^-1021``). A gap
whose exact value is below ``-1.8e308`` (for example ``beta = 1e10`` and a
reward difference of ``1e300``) rounds to ``-inf``: its probability is the
exact limit 0, and its log-probability ``-inf``, the float64 rounding of a
value below the range (sums of such log-probabilities, f^LL, are ``-inf``
too). The answer the reward ranks first gets ``-log1p(sum of the others)``,
so a near-certain answer keeps the relative precision of its log-probability
(``log(1 + 1e-20)`` would round to 0).

Shapes: ``M`` reward samples (parameter vectors), ``n_items`` items
(trajectories), ``N`` queries of ``k`` items each.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import (
    RandomState,
    as_float_array,
    as_generator,
    as_queries,
    fraction,
    positive_int,
    positive_scalar,
)
from alignpref.errors import InvalidInputError

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]

_FLOAT_MAX = float(np.finfo(np.float64).max)


def _reward_matrix(rewards: Any, name: str = "rewards") -> FloatArray:
    array = as_float_array(rewards, name, ndim=(1, 2), min_size=1)
    return array[None, :] if array.ndim == 1 else array


def scale_halved(halved_differences: FloatArray, beta: float) -> FloatArray:
    """Multiply differences of halved rewards by ``2 beta`` in place: ``beta (a - b)`` from ``a/2 - b/2``.

    ``2 beta`` is exact, so the result is the one rounding of ``beta (a - b)``
    (``-inf``/``inf`` where its exact value is beyond the float64 range), never
    ``0 * inf``.
    """
    with np.errstate(over="ignore"):  # an exact value beyond the range rounds to +-inf, as intended
        if beta <= 0.5 * _FLOAT_MAX:
            halved_differences *= 2.0 * beta
        else:
            halved_differences *= beta
            halved_differences *= 2.0
    return halved_differences


def scaled_gaps(values: FloatArray, beta: float, axis: int, *, halved: bool = False) -> FloatArray:
    """``beta (values - max(values))`` along ``axis``: ``<= 0``, 0 at the maximum, finite or ``-inf``, never NaN.

    Args:
        values: any float64 array of finite values.
        beta: scale, > 0.
        axis: the axis of the maximum.
        halved: ``values`` are already halved (``values = rewards / 2``), which
            callers that gather from a smaller reward matrix do before the gather.
    """
    half = values if halved else 0.5 * values
    return scale_halved(half - half.max(axis=axis, keepdims=True), beta)


def _log_normalizer(gaps: FloatArray, axis: int) -> tuple[FloatArray, FloatArray]:
    """``exp(gaps)`` and ``log sum exp(gaps)`` along ``axis`` (keepdims), as ``log1p`` of the non-maximal terms."""
    exponentials = np.exp(gaps)
    at_top = gaps == 0.0  # the maximum and its ties (their exponentials are exactly 1)
    others = np.where(at_top, 0.0, exponentials).sum(axis=axis, keepdims=True)
    others += at_top.sum(axis=axis, keepdims=True) - 1.0
    return exponentials, np.log1p(others)


def scaled_log_softmax(values: FloatArray, beta: float, axis: int, *, halved: bool = False) -> FloatArray:
    """``log softmax(beta * values)`` along ``axis``, accurate for any finite values and beta (see the module doc).

    ``halved`` as in :func:`scaled_gaps`.
    """
    gaps = scaled_gaps(values, beta, axis, halved=halved)
    gaps -= _log_normalizer(gaps, axis)[1]
    return gaps


def scaled_softmax(values: FloatArray, beta: float, axis: int, *, halved: bool = False) -> FloatArray:
    """``softmax(beta * values)`` along ``axis``: finite, in ``[0, 1]``, summing to 1, for finite values and beta."""
    exponentials = np.exp(scaled_gaps(values, beta, axis, halved=halved))
    exponentials /= exponentials.sum(axis=axis, keepdims=True)
    return exponentials


def query_log_probabilities(
    item_major_rewards: FloatArray, queries: IndexArray, beta: float, *, halved: bool = False
) -> FloatArray:
    """Log choice probabilities without input checks (the hot path).

    Args:
        item_major_rewards: ``(n_items, M)`` rewards, item-major (the transpose
            of the public ``(M, n_items)`` layout) so the gather is contiguous.
        queries: ``(N, k)`` item indices.
        beta: rationality coefficient, > 0.
        halved: the rewards are already halved (``R / 2``), as in :func:`pairwise_margins`.

    Returns:
        ``(N, k, M)`` array, ``[n, a, i] = log P(answer a | query n, sample i)``.
    """
    halves = item_major_rewards if halved else 0.5 * item_major_rewards
    if queries.shape[1] == 2:
        # Pairwise: log P(first) = min(m, 0) - log1p(exp(-|m|)) with m = beta (r_0 - r_1); stable for any m.
        margin = pairwise_margins(halves, queries, beta, halved=True)  # (N, M)
        softplus = np.log1p(np.exp(-np.abs(margin)))
        out = np.empty((queries.shape[0], 2, margin.shape[1]))
        np.subtract(np.minimum(margin, 0.0), softplus, out=out[:, 0])
        np.subtract(np.minimum(-margin, 0.0), softplus, out=out[:, 1])
        return out
    return scaled_log_softmax(halves[queries], beta, axis=1, halved=True)


def pairwise_margins(
    item_major_rewards: FloatArray,
    queries: IndexArray,
    beta: float,
    out: FloatArray | None = None,
    *,
    halved: bool = False,
) -> FloatArray:
    """Scaled reward differences ``beta (R[q_0] - R[q_1])`` of pairwise queries, without input checks.

    ``P(first item | query n, sample i) = sigmoid(margin[n, i])``: every pairwise
    quantity follows from this one ``(N, M)`` array. The difference is taken
    before the scaling, of halved rewards: no intermediate overflow, and
    ``inf`` only where the exact margin is beyond the float64 range.

    Args:
        item_major_rewards: ``(n_items, M)`` rewards, item-major.
        queries: ``(N, 2)`` item indices.
        beta: rationality coefficient, > 0.
        out: optional ``(N, M)`` float64 buffer to write into.
        halved: the rewards are already halved (``R / 2``): saves a pass when
            one reward matrix serves many calls.

    Returns:
        ``(N, M)`` margins (``out`` when given).
    """
    halves = item_major_rewards if halved else 0.5 * item_major_rewards
    margin = np.empty((queries.shape[0], halves.shape[1])) if out is None else out
    np.take(halves, queries[:, 0], axis=0, out=margin)
    margin -= np.take(halves, queries[:, 1], axis=0)
    return scale_halved(margin, beta)


def sigmoid(values: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """``1 / (1 + exp(-values))`` elementwise, with full relative precision everywhere.

    Built from numpy's vectorized ``exp`` (``scipy.special.expit`` is about ten
    times slower per element). Below -709, ``exp`` overflows to ``inf`` and the
    result is the exact limit 0.
    """
    result = np.negative(values, out=out)
    with np.errstate(over="ignore"):
        np.exp(result, out=result)
    result += 1.0
    return np.divide(1.0, result, out=result)


def choice_log_probabilities(rewards: Any, queries: Any, beta: float) -> FloatArray:
    """Log-probabilities of every answer of every query under every reward sample.

    Args:
        rewards: ``(M, n_items)`` rewards (a 1-D ``(n_items,)`` array is one sample).
        queries: ``(N, k)`` integer item indices, ``k >= 2`` distinct items per query.
        beta: rationality coefficient, > 0.

    Returns:
        ``(N, k, M)`` array of log-probabilities; each ``[n, :, i]`` log-sums to 0.
    """
    matrix = _reward_matrix(rewards)
    beta = positive_scalar(beta, "beta")
    checked = as_queries(queries, "queries", n_items=matrix.shape[1])
    return query_log_probabilities(np.ascontiguousarray(matrix.T), checked, beta)


def choice_probabilities(rewards: Any, queries: Any, beta: float) -> FloatArray:
    """Probabilities of every answer of every query under every reward sample.

    Args:
        rewards: ``(M, n_items)`` rewards (a 1-D ``(n_items,)`` array is one sample).
        queries: ``(N, k)`` integer item indices, ``k >= 2`` distinct items per query.
        beta: rationality coefficient, > 0.

    Returns:
        ``P`` of shape ``(N, k, M)``: ``P[n, a, i] = P(answer queries[n, a] | query n, sample i)``.
    """
    return np.exp(choice_log_probabilities(rewards, queries, beta))


def agreement(true_rewards: Any, queries: Any, beta: float) -> float:
    """Expected fraction of Boltzmann answers that pick the item the true reward ranks first.

    Args:
        true_rewards: ``(n_items,)`` rewards under the true reward.
        queries: ``(N, k)`` item indices.
        beta: rationality coefficient, > 0.
    """
    rewards = as_float_array(true_rewards, "true_rewards", ndim=1, min_size=1)
    checked = as_queries(queries, "queries", n_items=rewards.shape[0])
    return _agreement(rewards, checked, positive_scalar(beta, "beta"))


def _agreement(rewards: FloatArray, queries: IndexArray, beta: float) -> float:
    values = rewards[queries]  # (N, k)
    log_p = scaled_log_softmax(values, beta, axis=1)
    best = np.argmax(values, axis=1)
    return float(np.exp(log_p[np.arange(len(queries)), best]).mean())


def calibrate_beta(
    true_rewards: Any,
    queries: Any,
    target: float = 0.95,
    *,
    tolerance: float = 1e-4,
    max_iterations: int = 200,
) -> float:
    """Find the beta at which a fraction ``target`` of answers agree with the true reward.

    The expected agreement (mean over queries of the probability of the answer
    the true reward prefers) increases monotonically with beta, from ``1/k``
    at beta -> 0 to 1 as beta -> infinity (for queries without ties), so it is
    solved by bisection on ``log(beta)`` in ``[-30, 30]``. The returned beta
    always meets the tolerance: when the bisection cannot get there, an error
    says why instead.

    Args:
        true_rewards: ``(n_items,)`` rewards of the items under the true reward.
        queries: ``(N, k)`` item indices of the queries to calibrate on.
        target: wanted agreement, strictly between the chance level and the
            largest agreement reachable (ties cap it below 1).
        tolerance: absolute tolerance on the agreement, in ``(0, 1)``.
        max_iterations: bisection steps before giving up, ``>= 1``.

    Returns:
        beta > 0 with ``|agreement(beta) - target| <= tolerance``.

    Raises:
        InvalidInputError: a bad argument, an unreachable ``target``, or no beta
            within ``tolerance`` after ``max_iterations`` steps (naming
            ``max_iterations``) or at the resolution of float64 (naming ``tolerance``).
    """
    rewards = as_float_array(true_rewards, "true_rewards", ndim=1, min_size=1)
    checked = as_queries(queries, "queries", n_items=rewards.shape[0])
    target = fraction(target, "target")
    tolerance = fraction(tolerance, "tolerance")
    max_iterations = positive_int(max_iterations, "max_iterations")
    chance = float(np.mean(1.0 / checked.shape[1]))
    values = rewards[checked]
    n_best = (values == values.max(axis=1, keepdims=True)).sum(axis=1)
    ceiling = float(np.mean(1.0 / n_best))
    if not chance < target < ceiling:
        raise InvalidInputError(
            "target",
            f"agreement {target!r} is not reachable: it must lie strictly between chance {chance:.4f} "
            f"and the ceiling {ceiling:.4f} set by tied rewards",
        )
    low, high = -30.0, 30.0  # bracket in log(beta)
    if _agreement(rewards, checked, np.exp(high)) < target:
        raise InvalidInputError("target", f"agreement {target!r} needs beta > exp(30); rewards are nearly tied")
    closest = (np.inf, np.nan)  # (|agreement - target|, log beta)
    for _ in range(max_iterations):
        middle = 0.5 * (low + high)
        if not low < middle < high:
            raise InvalidInputError(
                "tolerance",
                f"no beta gives agreement within {tolerance!r} of {target!r} at float64 resolution; the closest is "
                f"{_agreement(rewards, checked, np.exp(closest[1])):.17g} at beta = {float(np.exp(closest[1]))!r}",
            )
        value = _agreement(rewards, checked, np.exp(middle))
        if abs(value - target) <= tolerance:
            return float(np.exp(middle))
        closest = min(closest, (abs(value - target), middle))
        if value < target:
            low = middle
        else:
            high = middle
    raise InvalidInputError(
        "max_iterations",
        f"{max_iterations} bisection steps did not reach agreement within {tolerance!r} of {target!r}; the closest was "
        f"{_agreement(rewards, checked, np.exp(closest[1])):.6f} at beta = {np.exp(closest[1]):.6g}",
    )


class SimulatedHuman:
    """A Boltzmann-rational person who answers with a fixed true reward.

    Each answer consumes exactly one uniform draw of the generator, so two
    humans built from the same seed answer with common random numbers: the
    comparison of two query policies on one seed is paired.

    Args:
        true_rewards: ``(n_items,)`` rewards of the pool's items under the true reward.
        beta: rationality coefficient, > 0.
        random_state: seed or ``numpy.random.Generator`` driving the answers.
    """

    def __init__(self, true_rewards: Any, beta: float, random_state: RandomState = None) -> None:
        self.true_rewards = as_float_array(true_rewards, "true_rewards", ndim=1, min_size=1)
        self.beta = positive_scalar(beta, "beta")
        self.random_state = random_state
        self._rng = as_generator(random_state)

    def answer(self, query: Any) -> int:
        """Return the chosen item (an index into the pool) for one ``(k,)`` query."""
        return int(self.answer_all(np.asarray(query)[None, :], name="query")[0])

    def answer_all(self, queries: Any, *, name: str = "queries") -> IndexArray:
        """Chosen items ``(N,)`` for ``(N, k)`` queries: the same as :meth:`answer` on each in turn."""
        checked = as_queries(queries, name, n_items=self.true_rewards.shape[0])
        cumulative = np.cumsum(scaled_softmax(self.true_rewards[checked], self.beta, axis=1), axis=1)
        # One uniform draw per answer, so humans sharing a seed share their random stream.
        draws = self._rng.random(int(checked.shape[0]))[:, None] * cumulative[:, -1:]
        positions = np.minimum((cumulative <= draws).sum(axis=1), checked.shape[1] - 1)
        chosen: IndexArray = checked[np.arange(checked.shape[0]), positions]
        return chosen
