"""Summary tables: mean +- se per policy at chosen query counts, gains over pi^MI, paired tests.

For each metric and query count ``K``: the mean and standard error over seeds
of every policy; for every other policy its relative improvement over the
baseline (pi^MI), ``(mean_policy - mean_MI) / |mean_MI|`` (sign flipped for
metrics where smaller is better), and the two-sided Wilcoxon signed-rank test
of the per-seed differences (the runs are paired by seed).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.stats import wilcoxon

from alignpref.errors import InvalidInputError
from alignpref.experiments.plotting import PANEL_ORDER, POLICY_ORDER
from alignpref.metrics.registry import larger_is_better

BASELINE = "mutual_information"


@dataclass(frozen=True)
class Comparison:
    """One cell of a summary: a policy's result at one query count."""

    mean: float
    se: float
    n_seeds: int
    improvement: float | None  # relative to the baseline; None for the baseline itself
    p_value: float | None


def default_query_counts(metrics: pd.DataFrame) -> list[int]:
    """``K/5``, ``K/2`` and ``K`` for the largest ``K`` in the table."""
    largest = int(metrics["n_queries"].max())
    return sorted({max(1, largest // 5), max(1, largest // 2), largest})


def compare(metrics: pd.DataFrame, metric: str, n_queries: int, baseline: str = BASELINE) -> dict[str, Comparison]:
    """Every policy's :class:`Comparison` for ``metric`` after ``n_queries`` answers."""
    rows = metrics[(metrics["metric"] == metric) & (metrics["n_queries"] == n_queries)]
    if rows.empty:
        raise InvalidInputError("n_queries", f"no results for metric {metric!r} after {n_queries} queries")
    by_seed = rows.pivot_table(index="seed", columns="policy", values="value")
    sign = 1.0 if larger_is_better(metric) else -1.0
    out = {}
    for policy in by_seed.columns:
        values = by_seed[policy].dropna()
        mean, se = float(values.mean()), float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else 0.0
        improvement = p_value = None
        if policy != baseline and baseline in by_seed.columns:
            paired = by_seed[[policy, baseline]].dropna()
            reference = float(paired[baseline].mean())
            improvement = sign * (float(paired[policy].mean()) - reference) / abs(reference) if reference else None
            differences = (paired[policy] - paired[baseline]).to_numpy()
            p_value = float(wilcoxon(differences).pvalue) if len(differences) > 1 and np.any(differences != 0) else 1.0
        out[policy] = Comparison(mean, se, len(values), improvement, p_value)
    return out


def summary_markdown(metrics: pd.DataFrame, query_counts: Sequence[int] | None = None, baseline: str = BASELINE) -> str:
    """One Markdown table per metric: rows are policies, columns are query counts."""
    counts = list(query_counts or default_query_counts(metrics))
    present = set(metrics["metric"])
    preamble = (
        f"Mean ± standard error over {metrics['seed'].nunique()} seeds; Δ is the relative improvement over "
        "π^MI and p the paired two-sided Wilcoxon signed-rank test across seeds."
    )
    sections = [preamble]
    for metric in [m for m in PANEL_ORDER if m in present] + sorted(present - set(PANEL_ORDER)):
        direction = "higher is better" if larger_is_better(metric) else "lower is better"
        header = "| policy | " + " | ".join(f"K = {k}" for k in counts) + " |"
        lines = [f"### {metric} ({direction})", "", header, "|---|" + "---|" * len(counts)]
        tables = {k: compare(metrics, metric, k, baseline) for k in counts}
        policies = [p for p in POLICY_ORDER if p in tables[counts[0]]] + sorted(
            set(tables[counts[0]]) - set(POLICY_ORDER)
        )
        for policy in policies:
            cells = [_cell(tables[k][policy]) for k in counts]
            lines.append(f"| {policy} | " + " | ".join(cells) + " |")
        sections.append("\n".join(lines))
    return "\n\n".join(sections) + "\n"


def _cell(comparison: Comparison) -> str:
    text = f"{comparison.mean:.4g} ± {comparison.se:.2g}"
    if comparison.improvement is not None:
        text += f" (Δ {100 * comparison.improvement:+.1f}%, p = {comparison.p_value:.2g})"
    return text
