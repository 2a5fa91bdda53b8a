"""``alignpref run``, ``alignpref plot`` and ``alignpref summarize``."""

from __future__ import annotations

import functools
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from alignpref.errors import AlignprefError
from alignpref.experiments.registry import EXPERIMENTS

DEFAULT_RESULTS = Path("results")


def friendly_errors(command: Callable[..., Any]) -> Callable[..., Any]:
    """Turn alignpref's own errors into one-line command-line errors (no traceback)."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except AlignprefError as error:
            raise click.ClickException(str(error)) from error

    return wrapper


def _parse_seeds(text: str | None) -> int | list[int] | None:
    """``"50"`` (seeds 0..49), ``"3-7"`` or ``"0,4,9"``."""
    if text is None:
        return None
    try:
        if "," in text:
            return [int(part) for part in text.split(",") if part.strip()]
        if "-" in text.strip("-"):
            low, high = text.split("-", 1)
            return list(range(int(low), int(high) + 1))
        return int(text)
    except ValueError as error:
        raise click.BadParameter(f"{text!r}: expected a count (50), a range (0-9) or a list (0,4,9)") from error


def _parse_settings(pairs: tuple[str, ...]) -> dict[str, str]:
    settings = {}
    for pair in pairs:
        name, separator, value = pair.partition("=")
        if not separator or not name:
            raise click.BadParameter(f"{pair!r}: expected NAME=VALUE")
        settings[name.strip()] = value.strip()
    return settings


@click.command()
@click.argument("experiment", type=click.Choice(sorted(EXPERIMENTS)))
@click.option(
    "--config",
    "config_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="TOML file with the same settings as the options (a results folder's settings.toml works).",
)
@click.option("--quick", is_flag=True, help="A small run for smoke tests.")
@click.option("--seeds", help="Number of seeds (50), a range (0-9) or a list (0,4,9). Default: the paper's.")
@click.option("--policies", help="Comma-separated policies, e.g. mi,ll,rho,random. Default: all of the experiment's.")
@click.option("--queries", "n_queries", type=int, help="Answers per run (K).")
@click.option("--samples", "n_samples", type=int, help="Posterior samples (M).")
@click.option("--pool-size", type=int, help="Size of the source pool whose pairs are the candidates.")
@click.option("--set", "settings", multiple=True, metavar="NAME=VALUE", help="Any domain setting (repeatable).")
@click.option(
    "--out",
    "results_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Results folder. Default: results/EXPERIMENT (results/EXPERIMENT-quick with --quick).",
)
@click.option("--workers", type=int, help="Local worker processes (default: all cores).")
@click.option("--scheduler", help="Run on a Dask distributed cluster at this address (tcp://host:8786).")
@click.option("--progress/--no-progress", default=True, help="Progress bar over runs.")
@friendly_errors
def run(
    experiment: str,
    config_file: Path | None,
    quick: bool,
    seeds: str | None,
    policies: str | None,
    n_queries: int | None,
    n_samples: int | None,
    pool_size: int | None,
    settings: tuple[str, ...],
    results_dir: Path | None,
    workers: int | None,
    scheduler: str | None,
    progress: bool,
) -> None:
    """Run EXPERIMENT's sweep over seeds and policies (finished runs are kept and skipped)."""
    from alignpref.experiments.sweep import build_spec, run_sweep

    config = tomllib.loads(config_file.read_text()) if config_file else None
    spec = build_spec(
        experiment,
        config=config,
        quick=quick,
        seeds=_parse_seeds(seeds),
        policies=[p.strip() for p in policies.split(",") if p.strip()] if policies else None,
        n_queries=n_queries,
        n_samples=n_samples,
        pool_size=pool_size,
        settings=_parse_settings(settings),
    )
    folder = results_dir or DEFAULT_RESULTS / (f"{experiment}-quick" if quick else experiment)
    click.echo(
        f"{experiment}: {len(spec.seeds)} seeds x {len(spec.policies)} policies ({', '.join(spec.policies)}), "
        f"K = {spec.n_queries} queries, M = {spec.n_samples} samples -> {folder}"
    )
    start = time.perf_counter()
    metrics = run_sweep(spec, folder, workers=workers, scheduler=scheduler, progress=progress)
    click.echo(
        f"done in {time.perf_counter() - start:.1f} s: {len(metrics)} metric rows in {folder / 'metrics.parquet'}"
    )


@click.command()
@click.argument("results", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--out",
    "output",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Figure path (default RESULTS/figure); .png and .pdf are written.",
)
@friendly_errors
def plot(results: Path, output: Path | None) -> None:
    """Draw the paper's figure for RESULTS: mean +- se over seeds against the number of queries."""
    from alignpref.experiments.plotting import plot_results
    from alignpref.experiments.results import load_metrics

    folder = results if results.is_dir() else results.parent
    for path in plot_results(load_metrics(results), output or folder / "figure"):
        click.echo(f"wrote {path}")


@click.command()
@click.argument("results", type=click.Path(exists=True, path_type=Path))
@click.option("--at", "query_counts", help="Comma-separated query counts (default K/5, K/2, K).")
@click.option(
    "--out",
    "output",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Markdown file (default RESULTS/summary.md).",
)
@friendly_errors
def summarize(results: Path, query_counts: str | None, output: Path | None) -> None:
    """Print and write the summary tables of RESULTS (mean +- se, gain over pi^MI, Wilcoxon p)."""
    from alignpref.experiments.results import load_metrics
    from alignpref.experiments.summary import summary_markdown

    try:
        counts = [int(k) for k in query_counts.split(",")] if query_counts else None
    except ValueError as error:
        raise click.BadParameter(f"{query_counts!r}: expected comma-separated integers", param_hint="--at") from error
    text = summary_markdown(load_metrics(results), counts)
    click.echo(text)
    folder = results if results.is_dir() else results.parent
    target = output or folder / "summary.md"
    target.write_text(text)
    click.echo(f"wrote {target}")
