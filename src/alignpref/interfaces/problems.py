"""The domains a labeling session can use, by name.

A session stores its domain as a string and rebuilds the :class:`~alignpref.domains.base.Problem`
from it and the stored seed whenever it resumes, so a builder must be deterministic in its seed.
A domain is a built-in name (:data:`BUILTIN_DOMAINS`: ``synthetic``; ``feeding``, the
experiment's Sawyer/Jaco problem with 30 paths to compare; ``shp``, comments configured by
``$ALIGNPREF_SHP_CONFIG``) or ``MODULE:FUNCTION``, a function
``f(seed: int) -> Problem`` importable from the Python path (for example a domain of your own).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from alignpref._validation import positive_int
from alignpref.domains.base import Problem
from alignpref.domains.synthetic import synthetic_problem
from alignpref.errors import InvalidInputError

ProblemBuilder = Callable[[int], Problem]


def _feeding(seed: int) -> Problem:
    from alignpref.domains.feeding.problem import labeling_problem

    return labeling_problem(seed)


def _shp(seed: int) -> Problem:
    from alignpref.domains.shp.problem import labeling_problem

    return labeling_problem(seed)


BUILTIN_DOMAINS: dict[str, ProblemBuilder] = {
    "synthetic": synthetic_problem,
    "feeding": _feeding,
    "shp": _shp,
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
