"""The domains a labeling session can use, by name.

A session stores its domain as a string and rebuilds the :class:`~alignpref.domains.base.Problem`
from it and the stored seed whenever it resumes, so a builder must be deterministic in its seed.
A domain is a built-in name (:data:`BUILTIN_DOMAINS`) or ``MODULE:FUNCTION``, a function
``f(seed: int) -> Problem`` importable from the Python path (for example a domain of your own).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import numpy as np

from alignpref._validation import positive_int
from alignpref.domains.base import Problem, TrajectoryDisplay
from alignpref.domains.synthetic import synthetic_problem
from alignpref.errors import InvalidInputError
from alignpref.metrics.target import TargetDomain
from alignpref.priors import BoxPrior
from alignpref.queries import all_queries, subsample_queries
from alignpref.response import calibrate_beta
from alignpref.rewards import GoalDistanceReward

ProblemBuilder = Callable[[int], Problem]


def feeding_labeling_problem(seed: int, n_trajectories: int = 30) -> Problem:
    """A feeding problem for a real person: compare Sawyer spoon paths, deploy on the Jaco.

    Every pair of ``n_trajectories`` Sawyer trajectories is a candidate; the target
    domain is as many Jaco trajectories and 100 of their pairs. There is no true goal
    (a person answers); beta is the one at which a person whose goal is the mouth
    agrees with the goal-distance reward on 95% of the candidate pairs.
    """
    from alignpref.domains.feeding import MOUTH, PRIOR_BOX, SOURCE_ARM, TARGET_ARM, generate_trajectories

    seed = positive_int(seed, "seed", minimum=0)
    n_trajectories = positive_int(n_trajectories, "n_trajectories", minimum=2)
    source_rng, target_rng, query_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3))
    source = generate_trajectories(SOURCE_ARM, n_trajectories, source_rng)
    target = generate_trajectories(TARGET_ARM, n_trajectories, target_rng)
    reward = GoalDistanceReward()
    candidates = all_queries(n_trajectories)
    beta = calibrate_beta(reward(MOUTH[None, :], source.spoon_positions)[0], candidates)
    return Problem(
        domain="feeding",
        seed=seed,
        reward=reward,
        prior=BoxPrior(PRIOR_BOX.low, PRIOR_BOX.high),
        source_items=source.spoon_positions,
        candidates=candidates,
        target=TargetDomain(
            items=target.spoon_positions, queries=subsample_queries(all_queries(n_trajectories), 100, query_rng)
        ),
        beta=beta,
        true_params=None,
        metrics=("loglikelihood", "rho"),
        display=TrajectoryDisplay(paths=source.spoon_path, landmarks={"mouth": np.asarray(MOUTH)}),
    )


BUILTIN_DOMAINS: dict[str, ProblemBuilder] = {
    "synthetic": synthetic_problem,
    "feeding": feeding_labeling_problem,
}
"""Domains known by name."""


def domain_builder(domain: str) -> ProblemBuilder:
    """The problem builder of ``domain``: a name of :data:`BUILTIN_DOMAINS` or ``MODULE:FUNCTION``."""
    if not isinstance(domain, str) or not domain:
        raise InvalidInputError("domain", f"expected a domain name, got {domain!r}")
    if domain in BUILTIN_DOMAINS:
        return BUILTIN_DOMAINS[domain]
    module_name, colon, function_name = domain.partition(":")
    if not colon or not module_name or not function_name:
        raise InvalidInputError(
            "domain", f"unknown domain {domain!r}; choose one of {', '.join(BUILTIN_DOMAINS)} or give MODULE:FUNCTION"
        )
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise InvalidInputError("domain", f"cannot import module {module_name!r} of {domain!r}: {exc}") from exc
    builder = getattr(module, function_name, None)
    if not callable(builder):
        raise InvalidInputError("domain", f"module {module_name!r} has no function {function_name!r}")
    return builder


def load_problem(domain: str, seed: int) -> Problem:
    """The instance ``seed`` of ``domain``, checked to be a :class:`Problem`."""
    seed = positive_int(seed, "seed", minimum=0)
    problem = domain_builder(domain)(seed)
    if not isinstance(problem, Problem):
        raise InvalidInputError("domain", f"{domain!r} returned {type(problem).__name__}, not a Problem")
    return problem
