"""The statistics of the summaries: paired tests, Holm's correction and data efficiency over seeds.

Runs are paired by seed (every policy of a seed sees the same problem and the
same answer stream), so every comparison here is paired:

- :func:`relative_gain`: ``(mean_policy - mean_baseline) / |mean_baseline|``
  (sign flipped where smaller is better).
- :func:`paired_wilcoxon`: the two-sided Wilcoxon signed-rank test of the
  per-seed differences, as ``scipy.stats.wilcoxon`` computes it by default:
  zero differences are dropped (Wilcoxon's convention); without ties or zeros
  and for at most 50 seeds the p-value is exact; otherwise it comes from the
  normal approximation with the tie correction and no continuity correction
  (with ties or zeros and at most 13 seeds, from the exact permutation
  distribution).
- :func:`holm`: the Holm-Bonferroni step-down correction over a family of tests.
- :func:`reached_at` and :func:`queries_saved`: data efficiency. ``K'`` is the
  number of queries at which a policy's mean curve first reaches the
  baseline's mean after ``K`` queries, interpolated linearly between query
  counts (``inf`` when the curve never reaches it); the queries saved are
  ``K - K'``. The interval is a percentile bootstrap over seeds: the seeds are
  resampled with replacement, the same resamples for both policies, and both
  ``K'`` and the baseline's level at ``K`` are recomputed on each resample. Its
  bounds are order statistics of the resampled values (numpy's
  ``inverted_cdf`` quantiles, no interpolation), so a resample in which the
  policy never reaches the level (``saved = -inf``) is counted, not dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import wilcoxon

from alignpref._validation import RandomState, as_float_array, as_generator, fraction, positive_int
from alignpref.errors import InvalidInputError

FloatArray = NDArray[np.float64]

#: Bootstrap resamples of the seeds (the study protocol's).
N_RESAMPLES = 2000
#: Seed of the bootstrap, so that a summary is the same table every time it is made.
BOOTSTRAP_SEED = 0


def relative_gain(policy_mean: float, baseline_mean: float, *, larger_is_better: bool = True) -> float | None:
    """``(policy_mean - baseline_mean) / |baseline_mean|`` (negated where smaller is better); ``None`` if it is 0."""
    if baseline_mean == 0:
        return None
    sign = 1.0 if larger_is_better else -1.0
    return sign * (policy_mean - baseline_mean) / abs(baseline_mean)


def paired_wilcoxon(differences: ArrayLike) -> float:
    """Two-sided p-value of the Wilcoxon signed-rank test of paired differences ``(n,)``.

    Returns 1.0 when fewer than two differences are given or all are zero (nothing to test).
    """
    values = as_float_array(differences, "differences", ndim=1)
    if len(values) < 2 or not np.any(values != 0):
        return 1.0
    return float(wilcoxon(values).pvalue)


def holm(p_values: ArrayLike, alpha: float = 0.05) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Holm-Bonferroni correction of a family of ``m`` tests.

    The ``i``-th smallest p-value ``p_(i)`` (``i = 1..m``) is adjusted to
    ``max_{j <= i} min(1, (m - j + 1) p_(j))``; a test is rejected when its adjusted p-value is at most ``alpha``
    (the step-down procedure: reject while ``p_(i) <= alpha / (m - i + 1)``).

    Args:
        p_values: ``(m,)`` raw p-values in [0, 1].
        alpha: family-wise error rate.

    Returns:
        The ``(m,)`` adjusted p-values and the ``(m,)`` rejections, in the order of ``p_values``.
    """
    raw = as_float_array(p_values, "p_values", ndim=1)
    if np.any((raw < 0) | (raw > 1)):
        raise InvalidInputError("p_values", f"must lie in [0, 1], got {float(raw[(raw < 0) | (raw > 1)][0])!r}")
    alpha = fraction(alpha, "alpha")
    m = len(raw)
    order = np.argsort(raw, kind="stable")
    scaled = np.minimum(1.0, (m - np.arange(m)) * raw[order])
    adjusted = np.empty(m)
    adjusted[order] = np.maximum.accumulate(scaled)
    return adjusted, adjusted <= alpha


def reached_at(query_counts: ArrayLike, curves: ArrayLike, levels: ArrayLike) -> FloatArray:
    """Where each curve first reaches its level, interpolated linearly between query counts.

    Args:
        query_counts: ``(Q,)`` increasing query counts.
        curves: ``(..., Q)`` values at those counts (larger is better).
        levels: ``(...)`` the level each curve has to reach.

    Returns:
        ``(...)`` query counts; ``query_counts[0]`` where a curve starts at or above its level, ``inf`` where it
        never reaches it.
    """
    counts = as_float_array(query_counts, "query_counts", ndim=1, min_size=1)
    if np.any(np.diff(counts) <= 0):
        raise InvalidInputError("query_counts", "must be increasing")
    values = as_float_array(curves, "curves")
    targets = np.broadcast_to(as_float_array(levels, "levels"), values.shape[:-1])
    if values.shape[-1:] != counts.shape:
        raise InvalidInputError("curves", f"expected {len(counts)} values per curve, got shape {values.shape}")
    reached = values >= targets[..., None]
    first = np.argmax(reached, axis=-1)
    ever = np.any(reached, axis=-1)
    before = np.maximum(first - 1, 0)
    low = np.take_along_axis(values, before[..., None], axis=-1)[..., 0]
    high = np.take_along_axis(values, first[..., None], axis=-1)[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        fraction_of_step = np.where(first > 0, (targets - low) / (high - low), 0.0)
    crossing = counts[before] + fraction_of_step * (counts[first] - counts[before])
    return np.where(ever, crossing, np.inf)


@dataclass(frozen=True)
class QueriesSaved:
    """How many queries a policy needs to reach the baseline's mean after ``k`` queries.

    Attributes:
        k: the baseline's number of queries.
        reached_at: ``K'``, where the policy's mean curve first reaches that level (``inf``: never, within the
            query counts measured).
        saved: ``k - reached_at`` (negative when ``K' > k``: the protocol reports those as "not reached").
        low, high: the percentile bootstrap interval of ``saved`` over seeds (``-inf``: some resamples never
            reach the level).
        confidence: the interval's coverage.
    """

    k: float
    reached_at: float
    saved: float
    low: float
    high: float
    confidence: float

    @property
    def reached(self) -> bool:
        """Whether the policy reaches the baseline's level by ``k`` queries (``K' <= k``)."""
        return self.reached_at <= self.k


def queries_saved(
    policy: ArrayLike,
    baseline: ArrayLike,
    query_counts: ArrayLike,
    k: float,
    *,
    larger_is_better: bool = True,
    n_resamples: int = N_RESAMPLES,
    confidence: float = 0.95,
    random_state: RandomState = BOOTSTRAP_SEED,
) -> QueriesSaved:
    """Data efficiency of ``policy`` against ``baseline`` at ``k`` queries, with a bootstrap interval over seeds.

    Args:
        policy: ``(S, Q)`` the policy's metric per seed (rows) and query count (columns).
        baseline: ``(S, Q)`` the baseline's, same seeds in the same order.
        query_counts: ``(Q,)`` increasing query counts of the columns; ``k`` must be one of them.
        k: the baseline's number of queries.
        larger_is_better: the metric's orientation (curves are negated otherwise).
        n_resamples: bootstrap resamples of the seeds.
        confidence: coverage of the percentile interval.
        random_state: seed of the resampling.
    """
    ours = as_float_array(policy, "policy", ndim=2, min_size=1)
    theirs = as_float_array(baseline, "baseline", ndim=2, min_size=1)
    counts = as_float_array(query_counts, "query_counts", ndim=1)
    if ours.shape != theirs.shape or ours.shape[1] != len(counts):
        raise InvalidInputError(
            "baseline", f"policy {ours.shape}, baseline {theirs.shape} and {len(counts)} query counts do not match"
        )
    matches = np.flatnonzero(counts == k)
    if not len(matches):
        raise InvalidInputError("k", f"{k!r} is not one of the query counts")
    column = int(matches[0])
    n_resamples = positive_int(n_resamples, "n_resamples")
    confidence = fraction(confidence, "confidence")
    if not larger_is_better:
        ours, theirs = -ours, -theirs
    n_seeds = len(ours)
    resampled = as_generator(random_state).integers(0, n_seeds, size=(n_resamples, n_seeds))
    times_drawn = np.zeros((n_resamples, n_seeds))  # (B, S): how often each seed is in each resample
    np.add.at(times_drawn, (np.arange(n_resamples)[:, None], resampled), 1.0)
    policy_means = np.vstack([ours.mean(axis=0), times_drawn @ ours / n_seeds])
    baseline_levels = np.concatenate([[theirs[:, column].mean()], times_drawn @ theirs[:, column] / n_seeds])
    where = reached_at(counts, policy_means, baseline_levels)
    saved = k - where
    tail = (1 - confidence) / 2
    low, high = np.quantile(saved[1:], [tail, 1 - tail], method="inverted_cdf")
    return QueriesSaved(float(k), float(where[0]), float(saved[0]), float(low), float(high), confidence)
