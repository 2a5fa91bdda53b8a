"""The tables of docs/feedback.md: what each feedback type buys per question, from the results folders of its runs.

Usage: ``python docs/feedback_tables.py BASELINE=FOLDER NAME=FOLDER ...`` (the first is the baseline, choices between
two). For every metric that means the same under every response model (f^rho and the cosine: neither depends on how
the person answers), policy and query count, prints the mean +- standard error over seeds and the paired difference
to the baseline's run of the same seed and policy (mean +- se, two-sided Wilcoxon signed-rank p). f^LL is left out:
it scores each run's target queries under that run's own response model, so its values differ in kind across runs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from alignpref.experiments.statistics import paired_wilcoxon

METRICS = ("rho", "cosine")
AT = (3, 7, 15)


def _se(values: np.ndarray) -> float:
    return float(values.std(ddof=1) / np.sqrt(len(values)))


def main(arguments: list[str]) -> None:
    runs = {
        name: pd.read_parquet(Path(folder) / "metrics.parquet")
        for name, folder in (a.rsplit("=", 1) for a in arguments)
    }
    baseline_name = next(iter(runs))
    baseline = runs[baseline_name].set_index(["metric", "policy", "n_queries", "seed"])["value"].sort_index()
    for metric in METRICS:
        print(f"\n#### {metric} (higher is better; difference to {baseline_name} of the same seed and policy)\n")
        print("| feedback | policy | " + " | ".join(f"K = {k}" for k in AT) + " |")
        print("|---|---|" + "---|" * len(AT))
        for name, table in runs.items():
            values = table.set_index(["metric", "policy", "n_queries", "seed"])["value"].sort_index()
            for policy in sorted(table["policy"].unique()):
                cells = []
                for k in AT:
                    ours = values.loc[(metric, policy, k)].sort_index()
                    cell = f"{ours.mean():.4g} ± {_se(ours.to_numpy()):.2g}"
                    if name != baseline_name:
                        theirs = baseline.loc[(metric, policy, k)].reindex(ours.index)
                        difference = (ours - theirs).to_numpy()
                        p = paired_wilcoxon(difference)
                        cell += f" (Δ {difference.mean():+.3g} ± {_se(difference):.2g}, p = {p:.2g})"
                    cells.append(cell)
                print(f"| {name} | {policy} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
