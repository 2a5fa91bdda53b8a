"""The target (deployment) domain, a first-class input, and the metrics measured on it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from alignpref.errors import InvalidInputError
from alignpref.metrics.base import AlignmentMetric
from alignpref.metrics.cosine import CosineAlignment
from alignpref.metrics.epic import EPICAlignment
from alignpref.metrics.loglikelihood import LogLikelihoodAlignment
from alignpref.metrics.rho import RhoAlignment
from alignpref.rewards import RewardFamily

METRIC_NAMES = ("loglikelihood", "rho", "epic", "cosine")
_ALIASES = {"ll": "loglikelihood", "log_likelihood": "loglikelihood"}


@dataclass(frozen=True)
class TargetDomain:
    """Where the learned reward will be deployed: the data the alignment metrics use.

    Attributes:
        items: target trajectories in the reward family's format (first axis =
            item): the trajectory set of ``f^rho`` and the items ``queries`` index.
        queries: ``(n_queries, k)`` target query set of ``f^LL``.
        epic: ``f^EPIC`` on target transitions; it needs ``(s, a, s')`` data and a
            reward on transitions, so the domain builds it.
        rho_beta: inverse temperature of the rho projection (the paper: 1).
    """

    items: Any = None
    queries: Any = None
    epic: EPICAlignment | None = None
    rho_beta: float = 1.0


def canonical_metric_name(name: str) -> str:
    """The canonical spelling of a metric name (``"ll"`` -> ``"loglikelihood"``)."""
    canonical = _ALIASES.get(name, name)
    if canonical not in METRIC_NAMES:
        raise InvalidInputError("metric", f"unknown metric {name!r}; choose one of {', '.join(METRIC_NAMES)} (or 'll')")
    return canonical


def build_metric(name: str, reward: RewardFamily, target: TargetDomain | None, beta: float) -> AlignmentMetric:
    """The metric ``name`` on ``target``: ``loglikelihood`` (alias ``ll``), ``rho``, ``epic`` or ``cosine``.

    Args:
        name: metric name.
        reward: the reward family.
        target: the target domain (not needed for ``cosine``).
        beta: the response model's rationality coefficient (used by ``loglikelihood``).
    """
    canonical = canonical_metric_name(name)
    if canonical == "cosine":
        return CosineAlignment()
    if target is None:
        raise InvalidInputError("target", f"metric {canonical!r} is measured on a target domain; none was given")
    if canonical == "epic":
        if target.epic is None:
            raise InvalidInputError("target", "metric 'epic' needs target.epic (transitions of the target domain)")
        return target.epic
    if target.items is None:
        raise InvalidInputError("target", f"metric {canonical!r} needs target.items")
    if canonical == "rho":
        return RhoAlignment(reward, target.items, beta=target.rho_beta)
    if target.queries is None:
        raise InvalidInputError("target", "metric 'loglikelihood' needs target.queries (a target query set)")
    return LogLikelihoodAlignment(reward, target.items, target.queries, beta)
