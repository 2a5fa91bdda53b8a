"""The results folder of a sweep: settings, one file per finished run, combined tables.

Layout of ``RESULTS/``:

- ``settings.toml``: the settings actually used (a valid ``--config`` file);
- ``runs/<policy>/seed-<seed>.metrics.parquet`` and ``.queries.parquet``: one
  finished run each, written atomically (a run without its metrics file is not
  finished and is run again);
- ``metrics.parquet``: the tidy table, one row per (seed, policy, n_queries, metric);
- ``queries.parquet``: every query asked and the simulated answer.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd
import tomli_w

from alignpref.errors import InvalidInputError, StateError

METRICS_FILE = "metrics.parquet"
QUERIES_FILE = "queries.parquet"
SETTINGS_FILE = "settings.toml"
METRIC_COLUMNS = ["seed", "policy", "n_queries", "metric", "value"]


def _atomic_write_parquet(frame: pd.DataFrame, path: Path) -> None:
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    frame.to_parquet(temporary, index=False)
    os.replace(temporary, path)


class ResultStore:
    """Reads and writes one results folder."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def _run_path(self, seed: int, policy: str, kind: str) -> Path:
        return self.root / "runs" / policy / f"seed-{seed:04d}.{kind}.parquet"

    def is_finished(self, seed: int, policy: str) -> bool:
        return self._run_path(seed, policy, "metrics").exists()

    def write_run(self, seed: int, policy: str, metrics: pd.DataFrame, queries: pd.DataFrame) -> None:
        """Store a finished run; the metrics file, written last, marks it finished."""
        self._run_path(seed, policy, "metrics").parent.mkdir(parents=True, exist_ok=True)
        _atomic_write_parquet(queries, self._run_path(seed, policy, "queries"))
        _atomic_write_parquet(metrics, self._run_path(seed, policy, "metrics"))

    def read_settings(self) -> dict[str, Any] | None:
        path = self.root / SETTINGS_FILE
        return tomllib.loads(path.read_text()) if path.exists() else None

    def write_settings(self, settings: dict[str, Any]) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        temporary = self.root / f".{SETTINGS_FILE}.tmp"
        temporary.write_text(tomli_w.dumps(settings))
        os.replace(temporary, self.root / SETTINGS_FILE)

    def combine(self, seeds: Iterable[int], policies: Iterable[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
        """Concatenate the runs of ``seeds x policies`` into the two tables and write them."""
        metrics, queries = [], []
        for policy in sorted(policies):
            for seed in sorted(seeds):
                if not self.is_finished(seed, policy):
                    raise StateError(f"run seed={seed} policy={policy} has not finished")
                metrics.append(pd.read_parquet(self._run_path(seed, policy, "metrics")))
                queries.append(pd.read_parquet(self._run_path(seed, policy, "queries")))
        metric_table = pd.concat(metrics, ignore_index=True).sort_values(
            ["policy", "seed", "metric", "n_queries"], kind="stable"
        )
        query_table = pd.concat(queries, ignore_index=True).sort_values(["policy", "seed", "index"], kind="stable")
        metric_table, query_table = metric_table.reset_index(drop=True), query_table.reset_index(drop=True)
        _atomic_write_parquet(metric_table, self.root / METRICS_FILE)
        _atomic_write_parquet(query_table, self.root / QUERIES_FILE)
        return metric_table, query_table


def load_metrics(results: str | Path) -> pd.DataFrame:
    """The tidy metrics table of a results folder (or of a ``metrics.parquet`` file)."""
    path = Path(results)
    path = path / METRICS_FILE if path.is_dir() else path
    if not path.exists():
        raise InvalidInputError("results", f"no {METRICS_FILE} at {path}; run `alignpref run` first")
    table = pd.read_parquet(path)
    missing = set(METRIC_COLUMNS) - set(table.columns)
    if missing:
        raise InvalidInputError("results", f"{path} is not a metrics table (missing columns {sorted(missing)})")
    return table
