"""How each reported metric is labelled and which direction is better."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MetricInfo:
    """Display name and orientation of a metric."""

    label: str
    larger_is_better: bool = True


METRICS = {
    "loglikelihood": MetricInfo("log-likelihood alignment $f^{LL}$ (target)"),
    "rho": MetricInfo(r"$\rho$-projection alignment $f^{\rho}$ (target)"),
    "epic": MetricInfo("EPIC alignment $f^{EPIC}$ (target)"),
    "cosine": MetricInfo("cosine similarity to $w^*$"),
    "mean_distance": MetricInfo("distance of posterior mean to true goal (m)", larger_is_better=False),
}

#: Policy labels in figures and tables.
POLICY_LABELS = {
    "mutual_information": r"$\pi^{MI}$",
    "loglikelihood": r"$\pi^{LL}$",
    "rho": r"$\pi^{\rho}$",
    "epic": r"$\pi^{EPIC}$",
    "volume_removal": "volume removal",
    "max_regret": "max regret",
    "random": "random",
}


def metric_info(name: str) -> MetricInfo:
    """The info of ``name``; unknown metrics are shown by name, larger being better."""
    return METRICS.get(name, MetricInfo(name))
