"""Sweeps over (seed, policy): simulate a person, run the learner, record the metrics.

Every run of a seed uses the same problem (true reward, pools, target sets),
the same random stream for the simulated person's answers and the same seed
for the learner, so policies are compared with common random numbers. A run
depends only on its (seed, policy) and the sweep's settings, and it runs with
one BLAS thread wherever it runs, so a sweep gives the same table whether it
runs in one process, on the local cores or on a Dask cluster, and whether or
not it was interrupted: finished runs are stored one file each and skipped
when the same command runs again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from alignpref._validation import positive_int
from alignpref.acquisition import canonical_policy_name
from alignpref.domains.base import Problem
from alignpref.errors import AlignprefError, InvalidInputError
from alignpref.experiments.registry import get_experiment
from alignpref.experiments.results import ResultStore
from alignpref.metrics.target import METRIC_NAMES
from alignpref.response import SimulatedHuman

#: Spawn keys of the per-seed random streams (the problem itself uses the first children of the seed).
HUMAN_STREAM, LEARNER_STREAM = 1001, 1002
#: A belief summary reported next to the alignment metrics: distance of the posterior mean to the truth.
MEAN_DISTANCE = "mean_distance"


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs: the runs are ``seeds x policies``.

    Attributes:
        experiment: experiment name.
        seeds: seeds to run.
        policies: query policies (canonical names).
        n_queries: answers per run (K).
        n_samples: posterior samples (M).
        settings: domain settings (field name -> value), complete.
    """

    experiment: str
    seeds: tuple[int, ...]
    policies: tuple[str, ...]
    n_queries: int
    n_samples: int
    settings: Mapping[str, Any] = field(default_factory=dict)

    def fingerprint(self) -> str:
        """Hash of everything a single run depends on besides its seed and policy."""
        payload = {
            "experiment": self.experiment,
            "n_queries": self.n_queries,
            "n_samples": self.n_samples,
            "settings": dict(self.settings),
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]

    def to_toml_dict(self) -> dict[str, Any]:
        """The spec as a ``--config`` file."""
        return {
            "experiment": self.experiment,
            "seeds": list(self.seeds),
            "policies": list(self.policies),
            "n_queries": self.n_queries,
            "n_samples": self.n_samples,
            "fingerprint": self.fingerprint(),
            "settings": dict(self.settings),
        }


def build_spec(
    experiment_name: str,
    *,
    config: Mapping[str, Any] | None = None,
    quick: bool = False,
    seeds: int | Sequence[int] | None = None,
    policies: Sequence[str] | None = None,
    n_queries: int | None = None,
    n_samples: int | None = None,
    pool_size: int | None = None,
    settings: Mapping[str, Any] | None = None,
) -> SweepSpec:
    """Combine the experiment's defaults, ``--quick``, a config file and explicit options (later wins)."""
    experiment = get_experiment(experiment_name)
    config = dict(config or {})
    if config.get("experiment", experiment_name) != experiment_name:
        raise InvalidInputError("config", f"is for experiment {config['experiment']!r}, not {experiment_name!r}")
    quick_overrides = dict(experiment.quick) if quick else {}
    domain: dict[str, Any] = {
        k: v for k, v in quick_overrides.items() if k not in ("n_seeds", "n_queries", "n_samples")
    }
    domain.update(config.get("settings", {}))
    domain.update(settings or {})
    if pool_size is not None:
        domain[experiment.pool_size_setting] = pool_size
    chosen_seeds = _first_given(seeds, config.get("seeds"), quick_overrides.get("n_seeds"), experiment.n_seeds)
    seed_list = (
        tuple(range(positive_int(chosen_seeds, "seeds")))
        if isinstance(chosen_seeds, int)
        else tuple(int(s) for s in chosen_seeds)
    )
    if not seed_list or len(set(seed_list)) != len(seed_list) or min(seed_list) < 0:
        raise InvalidInputError("seeds", f"expected distinct non-negative seeds, got {list(seed_list)}")
    chosen_policies = tuple(
        map(canonical_policy_name, _first_given(policies, config.get("policies"), experiment.policies))
    )
    if not chosen_policies:
        raise InvalidInputError("policies", "no policy given")
    if len(set(chosen_policies)) != len(chosen_policies):
        raise InvalidInputError("policies", f"lists a policy twice: {list(chosen_policies)}")
    resolved = dataclasses.asdict(experiment.settings(domain))
    return SweepSpec(
        experiment=experiment_name,
        seeds=seed_list,
        policies=chosen_policies,
        n_queries=positive_int(
            _first_given(n_queries, config.get("n_queries"), quick_overrides.get("n_queries"), experiment.n_queries),
            "n_queries",
        ),
        n_samples=positive_int(
            _first_given(n_samples, config.get("n_samples"), quick_overrides.get("n_samples"), experiment.n_samples),
            "n_samples",
            minimum=2,
        ),
        settings=resolved,
    )


def _first_given(*values: Any) -> Any:
    """The first value that is not ``None`` (the experiment's default comes last)."""
    return next(value for value in values if value is not None)


def _evaluate(learner: Any, problem: Problem, n_queries: int, seed: int, policy: str) -> list[dict[str, Any]]:
    alignment = [m for m in problem.metrics if m in METRIC_NAMES]
    values = learner.evaluate(problem.true_params, alignment)
    if MEAN_DISTANCE in problem.metrics:
        values[MEAN_DISTANCE] = float(np.linalg.norm(learner.belief().mean() - problem.true_params))
    return [
        {"seed": seed, "policy": policy, "n_queries": n_queries, "metric": name, "value": value}
        for name, value in values.items()
    ]


def simulated_person(problem: Problem, seed: int) -> SimulatedHuman:
    """The simulated person of seed ``seed``: the same answer stream for every policy."""
    return SimulatedHuman(
        problem.true_item_rewards(), problem.beta, random_state=np.random.SeedSequence(seed, spawn_key=(HUMAN_STREAM,))
    )


def run_single(spec: SweepSpec, seed: int, policy: str, prepared: Any = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One run: ``spec.n_queries`` simulated answers to the queries ``policy`` asks on seed ``seed``.

    Returns:
        The metric rows (after 0, 1, ..., K answers) and the query rows.
    """
    with threadpool_limits(limits=1):
        experiment = get_experiment(spec.experiment)
        problem = experiment.make_problem(seed, experiment.settings(spec.settings), prepared)
        human = simulated_person(problem, seed)
        learner = problem.learner(
            policy, n_samples=spec.n_samples, random_state=np.random.SeedSequence(seed, spawn_key=(LEARNER_STREAM,))
        )
        rows = _evaluate(learner, problem, 0, seed, policy)
        asked = []
        for index in range(spec.n_queries):
            query = learner.ask()
            answer = human.answer(query)
            learner.tell(query, answer)
            asked.append(
                {
                    "seed": seed,
                    "policy": policy,
                    "index": index,
                    **{f"item_{i}": int(v) for i, v in enumerate(query)},
                    "answer": answer,
                }
            )
            rows.extend(_evaluate(learner, problem, index + 1, seed, policy))
    return pd.DataFrame(rows), pd.DataFrame(asked)


class RunFailedError(AlignprefError):
    """Some runs of a sweep raised; the others were stored."""


def run_sweep(
    spec: SweepSpec,
    results_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    on_run_finished: Callable[[int, str], None] | None = None,
) -> pd.DataFrame:
    """Run every unfinished (seed, policy) of ``spec`` and combine the results.

    Args:
        spec: the sweep.
        results_dir: results folder; finished runs found there are skipped.
        workers: local worker processes (default: the number of cores; 1 runs in this process).
        scheduler: address of a Dask distributed scheduler (``tcp://host:8786``); runs go there instead.
        progress: show a progress bar over runs.
        on_run_finished: called after each run is stored.

    Returns:
        The combined tidy metrics table.
    """
    store = ResultStore(results_dir)
    previous = store.read_settings()
    if previous is not None and previous.get("fingerprint") != spec.fingerprint():
        raise InvalidInputError(
            "results_dir",
            f"{results_dir} holds a sweep with other settings (fingerprint {previous.get('fingerprint')} vs "
            f"{spec.fingerprint()}); choose another results folder",
        )
    store.write_settings(spec.to_toml_dict())
    pending = [(seed, policy) for seed in spec.seeds for policy in spec.policies if not store.is_finished(seed, policy)]
    experiment = get_experiment(spec.experiment)
    prepared = experiment.prepare(experiment.settings(spec.settings)) if pending else None
    total = len(spec.seeds) * len(spec.policies)
    bar = _progress_bar(total, total - len(pending), spec, enabled=progress)
    failures: list[str] = []

    def record(seed: int, policy: str, outcome: tuple[pd.DataFrame, pd.DataFrame] | BaseException) -> None:
        if isinstance(outcome, BaseException):
            failures.append(f"seed={seed} policy={policy}: {type(outcome).__name__}: {outcome}")
        else:
            store.write_run(seed, policy, *outcome)
            if on_run_finished is not None:
                on_run_finished(seed, policy)
        bar.update(1)

    try:
        if scheduler is not None:
            _run_on_dask(spec, pending, prepared, scheduler, record)
        elif (workers or os.cpu_count() or 1) == 1 or len(pending) <= 1:
            for seed, policy in pending:
                record(seed, policy, _outcome(run_single, spec, seed, policy, prepared))
        else:
            _run_on_processes(spec, pending, prepared, positive_int(workers or os.cpu_count() or 1, "workers"), record)
    finally:
        bar.close()
    if failures:
        raise RunFailedError(f"{len(failures)} run(s) failed (finished runs are stored):\n" + "\n".join(failures))
    metrics, _ = store.combine(spec.seeds, spec.policies)
    return metrics


def _outcome(function: Callable[..., Any], *args: Any) -> Any:
    try:
        return function(*args)
    except Exception as error:  # noqa: BLE001 - a failing run is reported with its seed and policy, the sweep goes on
        return error


def _run_on_processes(
    spec: SweepSpec, pending: Iterable[tuple[int, str]], prepared: Any, workers: int, record: Callable
) -> None:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(run_single, spec, seed, policy, prepared): (seed, policy) for seed, policy in pending}
        for future in as_completed(futures):
            error = future.exception()
            record(*futures[future], error if error is not None else future.result())


def _run_on_dask(
    spec: SweepSpec, pending: Sequence[tuple[int, str]], prepared: Any, address: str, record: Callable
) -> None:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as error:
        raise InvalidInputError("scheduler", "needs Dask distributed: pip install 'alignpref[cluster]'") from error
    with Client(address, timeout="30s") as client:
        shared = client.scatter(prepared, broadcast=True) if prepared is not None else None
        futures = {
            client.submit(
                run_single,
                spec,
                seed,
                policy,
                shared,
                key=f"alignpref-{spec.fingerprint()}-{seed}-{policy}",
                pure=False,
            ): (seed, policy)
            for seed, policy in pending
        }
        for future in dask_completed(list(futures)):
            error = future.exception()
            record(*futures[future], error if error is not None else future.result())


def _progress_bar(total: int, done: int, spec: SweepSpec, *, enabled: bool) -> Any:
    from tqdm.auto import tqdm

    return tqdm(
        total=total, initial=done, desc=f"{spec.experiment} runs", unit="run", disable=not enabled, dynamic_ncols=True
    )
