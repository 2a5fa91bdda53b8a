"""The paper's figures: one panel per metric, mean +- standard error over seeds against queries."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from alignpref.acquisition.registry import policy_label
from alignpref.metrics.registry import metric_label

#: Policy order and colours shared by all figures (pi^f first, then pi^MI, then the extra baselines).
POLICY_ORDER = ("loglikelihood", "rho", "epic", "mutual_information", "volume_removal", "max_regret", "random")
PANEL_ORDER = ("loglikelihood", "rho", "epic", "cosine", "mean_distance")
_COLOURS = {
    "loglikelihood": "#1b9e77",
    "rho": "#d95f02",
    "epic": "#7570b3",
    "mutual_information": "#000000",
    "volume_removal": "#e7298a",
    "max_regret": "#66a61e",
    "random": "#999999",
}


def curves(metrics: pd.DataFrame) -> pd.DataFrame:
    """Mean, standard error and seed count per (metric, policy, n_queries)."""
    grouped = metrics.groupby(["metric", "policy", "n_queries"])["value"]
    table = grouped.agg(mean="mean", std="std", n_seeds="count").reset_index()
    table["se"] = (table["std"] / np.sqrt(table["n_seeds"])).fillna(0.0)
    return table.drop(columns="std")


def plot_results(
    metrics: pd.DataFrame, path: str | Path, *, title: str | None = None, metric_order: Sequence[str] | None = None
) -> list[Path]:
    """Draw the figure and write it as ``path`` with suffixes ``.png`` and ``.pdf``.

    Args:
        metrics: the tidy metrics table (``seed, policy, n_queries, metric, value``).
        path: output path; its suffix is replaced.
        title: figure title (default: the number of seeds).
        metric_order: panels to draw (default: every metric in the table).

    Returns:
        The written files.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summary = curves(metrics)
    present = set(summary["metric"])
    panels = list(metric_order or [m for m in PANEL_ORDER if m in present] + sorted(present - set(PANEL_ORDER)))
    policies = [p for p in POLICY_ORDER if p in set(summary["policy"])] + sorted(
        set(summary["policy"]) - set(POLICY_ORDER)
    )
    figure, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.8), squeeze=False)
    for axis, metric in zip(axes[0], panels, strict=True):
        for policy in policies:
            line = summary[(summary["metric"] == metric) & (summary["policy"] == policy)].sort_values("n_queries")
            if line.empty:
                continue
            colour = _COLOURS.get(policy)
            width = 2.2 if policy in ("loglikelihood", "rho", "epic", "mutual_information") else 1.2
            axis.plot(line["n_queries"], line["mean"], color=colour, linewidth=width, label=policy_label(policy))
            axis.fill_between(
                line["n_queries"],
                line["mean"] - line["se"],
                line["mean"] + line["se"],
                color=colour,
                alpha=0.18,
                linewidth=0,
            )
        axis.set_xlabel("number of queries")
        axis.set_title(metric_label(metric), fontsize=10)
        axis.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, frameon=False)
    n_seeds = metrics["seed"].nunique()
    figure.suptitle(title or f"mean $\\pm$ standard error over {n_seeds} seeds", fontsize=11)
    figure.tight_layout()
    base = Path(path)
    written = []
    for suffix in (".png", ".pdf"):
        target = base.with_suffix(suffix)
        target.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(target, dpi=150)
        written.append(target)
    plt.close(figure)
    return written


def plot_gain_map(table: pd.DataFrame, path: str | Path, *, title: str | None = None) -> list[Path]:
    """Draw a grid's gain map and write it as ``path`` with suffixes ``.png`` and ``.pdf``.

    One panel per claim; rows are the grid's cells (in the table's order), columns the query counts ``K``; the
    colour and the number are the relative gain in percent. ``*`` marks where the claim holds (gain > 0 and
    rejected after Holm), ``+`` where the cell's shift adds to the gain over its no-shift control.

    Args:
        table: the grid's claims table (:func:`alignpref.experiments.summary.grid_table`).
        path: output path; its suffix is replaced.
        title: figure title.

    Returns:
        The written files.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    claims = list(dict.fromkeys(table["claim"]))
    cells = list(dict.fromkeys(table["cell"]))
    counts = sorted(set(table["k"]))
    gains = 100 * table["gain"].astype(float)
    limit = float(np.nanmax(np.abs(gains))) if np.isfinite(gains).any() else 1.0
    height = 1.6 + 0.32 * len(cells)
    figure, axes = plt.subplots(
        1,
        len(claims),
        figsize=(2.6 + 1.1 * len(counts) * len(claims) + 2.2, height),
        squeeze=False,
        sharey=True,
        layout="constrained",
    )
    for axis, claim in zip(axes[0], claims, strict=True):
        rows = table[table["claim"] == claim].set_index(["cell", "k"])
        values = np.full((len(cells), len(counts)), np.nan)
        for i, cell in enumerate(cells):
            for j, k in enumerate(counts):
                if (cell, k) not in rows.index:
                    continue
                row = rows.loc[(cell, k)]
                gain = row["gain"]
                values[i, j] = 100 * gain if gain is not None and not pd.isna(gain) else np.nan
                marks = ("*" if _flag(row["holds"]) else "") + ("+" if _flag(row.get("shift_adds")) else "")
                text = "—" if np.isnan(values[i, j]) else f"{values[i, j]:+.0f}%{marks}"
                dark = abs(values[i, j]) > 0.6 * limit  # white on the darkest tiles
                axis.text(j, i, text, ha="center", va="center", fontsize=7, color="white" if dark else "black")
        image = axis.imshow(values, cmap="RdBu", vmin=-limit, vmax=limit, aspect="auto")
        first = table[table["claim"] == claim].iloc[0]
        axis.set_title(
            f"{claim}: {policy_label(first['policy'])} vs "
            f"{policy_label(first['baseline'])}\non {metric_label(first['metric'])}",
            fontsize=8,
        )
        axis.set_xticks(range(len(counts)), [f"K = {k}" for k in counts], fontsize=8)
        axis.set_yticks(range(len(cells)), [cell.replace(",", ", ") for cell in cells], fontsize=7)
    figure.colorbar(image, ax=axes[0].tolist(), label="relative gain (%)", shrink=0.8)
    figure.suptitle(title or "relative gain over the baseline; * holds (Holm), + the shift adds to it", fontsize=9)
    base = Path(path)
    written = []
    for suffix in (".png", ".pdf"):
        target = base.with_suffix(suffix)
        target.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(target, dpi=150, bbox_inches="tight")
        written.append(target)
    plt.close(figure)
    return written


def _flag(value: object) -> bool:
    """A decision of the claims table (``None`` or NaN where it was not tested)."""
    return value is not None and not pd.isna(value) and bool(value)
