"""The experiments the command line can run, and what each one needs.

An :class:`Experiment` says how to build the :class:`~alignpref.domains.base.Problem`
of a seed from its settings, which policies and metrics it uses by default, and
which smaller settings ``--quick`` uses.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from alignpref.domains.base import Problem
from alignpref.domains.synthetic import SyntheticSettings, synthetic_problem
from alignpref.errors import InvalidInputError

#: The paper's baseline, its pi^f policies, and the extra baselines.
ALL_BASELINES = ("random", "volume_removal", "max_regret")


@dataclass(frozen=True)
class Experiment:
    """How to run one of the paper's experiments.

    Attributes:
        name: the name on the command line (``alignpref run NAME``).
        settings_type: frozen dataclass of the domain's settings (sizes, distributions).
        make_problem: ``(seed, settings, prepared) -> Problem``.
        prepare: ``settings -> prepared``, run once by the driver before the
            runs (for example features computed from a data set); its result is
            shipped to every worker. ``None`` means nothing to prepare.
        policies: default policies.
        pool_size_setting: the settings field that ``--pool-size`` sets.
        n_seeds: default number of seeds (the paper's).
        n_queries: default queries per run.
        n_samples: default posterior samples.
        quick: overrides of ``n_seeds``, ``n_queries``, ``n_samples`` and of domain settings for ``--quick``.
    """

    name: str
    settings_type: type
    make_problem: Callable[[int, Any, Any], Problem]
    policies: tuple[str, ...]
    pool_size_setting: str
    n_seeds: int
    n_queries: int = 50
    n_samples: int = 500
    prepare: Callable[[Any], Any] | None = None
    quick: Mapping[str, Any] = field(default_factory=dict)

    def settings(self, overrides: Mapping[str, Any] | None = None) -> Any:
        """The domain settings with ``overrides`` applied (unknown names are an error)."""
        known = {f.name: f for f in dataclasses.fields(self.settings_type)}
        values = {}
        for key, value in (overrides or {}).items():
            if key not in known:
                raise InvalidInputError("settings", f"{self.name} has no setting {key!r}; known: {', '.join(known)}")
            values[key] = _coerce(value, known[key], key)
        return self.settings_type(**values)


def _coerce(value: Any, spec: dataclasses.Field, key: str) -> Any:
    """Turn command-line strings into the type of the settings field."""
    default = spec.default
    if not isinstance(value, str) or isinstance(default, str):
        return value
    try:
        if isinstance(default, bool):
            return value.lower() in ("1", "true", "yes", "on")
        if isinstance(default, int):
            return int(value)
        if isinstance(default, float):
            return float(value)
    except ValueError as error:
        raise InvalidInputError("settings", f"{key}={value!r} is not a {type(default).__name__}") from error
    return value


def _synthetic(seed: int, settings: SyntheticSettings, prepared: None) -> Problem:
    return synthetic_problem(seed, settings)


EXPERIMENTS: dict[str, Experiment] = {
    "synthetic": Experiment(
        name="synthetic",
        settings_type=SyntheticSettings,
        make_problem=_synthetic,
        policies=("mutual_information", "loglikelihood", "rho", *ALL_BASELINES),
        pool_size_setting="n_source",
        n_seeds=50,
        n_queries=50,
        n_samples=500,
        quick={"n_seeds": 3, "n_queries": 8, "n_samples": 150, "n_source": 30, "n_target_items": 30, "n_target_queries": 30},
    ),
}


def get_experiment(name: str) -> Experiment:
    """The experiment called ``name``."""
    if name not in EXPERIMENTS:
        raise InvalidInputError("experiment", f"unknown experiment {name!r}; choose one of {', '.join(EXPERIMENTS)}")
    return EXPERIMENTS[name]
