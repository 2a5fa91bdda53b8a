"""Acquisition functions: each scores every candidate query at once.

- :func:`mutual_information` / :class:`MutualInformation`: pi^MI, the baseline.
- :func:`expected_alignment` / :class:`ExpectedAlignment`: the paper's pi^f for any metric f.
- :func:`volume_removal`, :func:`max_regret`, :class:`RandomAcquisition`: further baselines.

:func:`make_acquisition` builds a policy from its name, as the experiments
and the command line do.
"""

from __future__ import annotations

from alignpref.acquisition.base import AcquisitionFunction, QueryContext
from alignpref.acquisition.baselines import MaxRegret, RandomAcquisition, VolumeRemoval, max_regret, volume_removal
from alignpref.acquisition.expected_alignment import ExpectedAlignment, expected_alignment
from alignpref.acquisition.mutual_information import MutualInformation, mutual_information
from alignpref.errors import InvalidInputError
from alignpref.metrics.target import TargetDomain, build_metric
from alignpref.rewards import RewardFamily

#: Policy names: pi^MI, the paper's pi^f for each metric, and the extra baselines.
POLICY_NAMES = ("mutual_information", "loglikelihood", "rho", "epic", "volume_removal", "max_regret", "random")
_POLICY_ALIASES = {"mi": "mutual_information", "ll": "loglikelihood", "volume": "volume_removal", "regret": "max_regret"}


def canonical_policy_name(name: str) -> str:
    """The canonical spelling of a policy name (``"mi"`` -> ``"mutual_information"``)."""
    canonical = _POLICY_ALIASES.get(name, name)
    if canonical not in POLICY_NAMES:
        aliases = ", ".join(sorted(_POLICY_ALIASES))
        raise InvalidInputError("policy", f"unknown policy {name!r}; choose one of {', '.join(POLICY_NAMES)} (aliases: {aliases})")
    return canonical


def make_acquisition(
    name: str, *, reward: RewardFamily | None = None, target: TargetDomain | None = None, beta: float | None = None
) -> AcquisitionFunction:
    """The acquisition function of policy ``name``.

    ``loglikelihood`` (alias ``ll``), ``rho`` and ``epic`` are the paper's
    pi^f with that metric on ``target``; they need ``reward``, ``target`` and
    (for ``loglikelihood``) ``beta``.
    """
    canonical = canonical_policy_name(name)
    if canonical == "mutual_information":
        return MutualInformation()
    if canonical == "volume_removal":
        return VolumeRemoval()
    if canonical == "max_regret":
        return MaxRegret()
    if canonical == "random":
        return RandomAcquisition()
    if reward is None or beta is None:
        raise InvalidInputError("policy", f"policy {canonical!r} needs the reward family and beta")
    return ExpectedAlignment(build_metric(canonical, reward, target, beta))


__all__ = [
    "POLICY_NAMES",
    "AcquisitionFunction",
    "ExpectedAlignment",
    "MaxRegret",
    "MutualInformation",
    "QueryContext",
    "RandomAcquisition",
    "VolumeRemoval",
    "canonical_policy_name",
    "expected_alignment",
    "make_acquisition",
    "max_regret",
    "mutual_information",
    "volume_removal",
]
