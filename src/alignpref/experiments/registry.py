"""The experiments the command line can run, and what each one needs.

An :class:`Experiment` says how to build the :class:`~alignpref.domains.base.Problem`
of a seed from its settings, which policies it uses by default, which smaller
settings ``--quick`` uses, and which :class:`Claim` s the summaries test.

A settings type may have a method ``inactive_settings() -> frozenset[str]``
naming the settings that do not change the problem given the others (the
synthetic domain's ``target_scale`` unless ``shift = "scale"``). Sweeps store
those at their defaults (:meth:`Experiment.resolved_settings`), so two settings
that make the same problem are one sweep, and a grid's cells that only differ
in them are one cell.
"""

from __future__ import annotations

import dataclasses
import importlib
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from alignpref.domains.base import Problem
from alignpref.errors import InvalidInputError, ResourceUnavailableError

#: The paper's baseline, its pi^f policies, and the extra baselines.
ALL_BASELINES = ("random", "volume_removal", "max_regret")


def _resolve(path: str, extra: str | None) -> Any:
    """The object at ``"package.module:name"`` (imported on first use, so optional domains stay optional)."""
    module, _, name = path.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except ModuleNotFoundError as error:
        install = f"pip install 'alignpref[{extra}]'" if extra else "reinstall alignpref"
        raise ResourceUnavailableError(
            f"{path} needs the package {error.name!r}, which is not installed: {install}"
        ) from error


@dataclass(frozen=True)
class Claim:
    """A claim of the paper that the summaries test: ``policy`` beats ``baseline`` on ``metric``.

    Attributes:
        name: short name in tables and figures (``"C-LL"``).
        policy: the policy claimed to be better (canonical name).
        metric: the metric it is better on.
        baseline: the policy it is compared with (paired by seed).
    """

    name: str
    policy: str
    metric: str
    baseline: str = "mutual_information"


#: pi^LL on f^LL and pi^rho on f^rho against pi^MI: the paper's claims in every experiment.
CORE_CLAIMS = (Claim("C-LL", "loglikelihood", "loglikelihood"), Claim("C-rho", "rho", "rho"))


@dataclass(frozen=True)
class Experiment:
    """How to run one of the paper's experiments.

    The domain code is named by ``"module:name"`` paths and imported only when
    the experiment runs, so an experiment whose optional dependencies are
    missing does not break the others.

    Attributes:
        name: the name on the command line (``alignpref run NAME``).
        settings_path: frozen dataclass of the domain's settings (sizes, distributions).
        problem_path: ``(seed, settings[, prepared]) -> Problem``.
        prepare_path: ``settings -> prepared``, run once by the driver before the
            runs (for example features computed from a data set); its result is
            shipped to every worker and passed to the problem function.
        policies: default policies.
        pool_size_setting: the settings field that ``--pool-size`` sets.
        n_seeds: default number of seeds (the paper's).
        n_queries: default queries per run.
        n_samples: default posterior samples.
        quick: overrides of ``n_seeds``, ``n_queries``, ``n_samples`` and of domain settings for ``--quick``.
        extra: the optional-dependency extra the domain needs (``None``: only the core).
        claims: the paper's claims about this experiment, tested by ``alignpref summarize``.
        settings_added: settings added after results folders were made, each with the value that makes the
            problems of before it existed; a sweep's fingerprint leaves a setting out at that value, so those
            folders still resume.
    """

    name: str
    settings_path: str
    problem_path: str
    policies: tuple[str, ...]
    pool_size_setting: str
    n_seeds: int
    n_queries: int = 50
    n_samples: int = 500
    prepare_path: str | None = None
    quick: Mapping[str, Any] = field(default_factory=dict)
    extra: str | None = None
    claims: tuple[Claim, ...] = CORE_CLAIMS
    settings_added: Mapping[str, Any] = field(default_factory=dict)

    @property
    def settings_type(self) -> type:
        return _resolve(self.settings_path, self.extra)

    def coerce_setting(self, name: str, value: Any) -> Any:
        """``value`` as the type of setting ``name`` (command-line strings parsed, integers for floats made floats).

        Raises:
            InvalidInputError: the experiment has no setting ``name``, or ``value`` does not parse.
        """
        known = {f.name: f for f in dataclasses.fields(self.settings_type)}
        if name not in known:
            raise InvalidInputError("settings", f"{self.name} has no setting {name!r}; known: {', '.join(known)}")
        return _coerce(value, known[name], name)

    def settings(self, overrides: Mapping[str, Any] | None = None) -> Any:
        """The domain settings with ``overrides`` applied (unknown names are an error)."""
        values = {key: self.coerce_setting(key, value) for key, value in (overrides or {}).items()}
        return self.settings_type(**values)

    def resolved_settings(self, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Every setting, as a sweep stores it: ``overrides`` applied and checked, the inactive ones at their defaults.

        Returns:
            Field name -> value, in the settings type's field order.
        """
        settings = self.settings(overrides)
        resolved = dataclasses.asdict(settings)
        inactive = self.inactive_settings(settings)
        if inactive:
            defaults = dataclasses.asdict(self.settings_type())
            resolved.update({name: defaults[name] for name in inactive})
            self.settings_type(**resolved)  # the defaults fit (checked, so a domain's mistake shows here)
        return resolved

    def inactive_settings(self, settings: Any) -> frozenset[str]:
        """The names of the settings that do not change the problem given the others (settings object or mapping)."""
        if isinstance(settings, Mapping):
            settings = self.settings_type(**settings)
        method = getattr(settings, "inactive_settings", None)
        return frozenset(method()) if method is not None else frozenset()

    def prepare(self, settings: Any) -> Any:
        """The data shared by every run (``None`` when the experiment needs none)."""
        return _resolve(self.prepare_path, self.extra)(settings) if self.prepare_path else None

    def make_problem(self, seed: int, settings: Any, prepared: Any = None) -> Problem:
        """The problem of ``seed``."""
        build: Callable[..., Problem] = _resolve(self.problem_path, self.extra)
        return build(seed, settings, prepared) if self.prepare_path else build(seed, settings)


def _coerce(value: Any, spec: dataclasses.Field, key: str) -> Any:
    """Turn command-line strings into the type of the settings field."""
    default = spec.default
    if isinstance(default, float) and isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return float(value)  # a TOML or Python integer for a float setting: 4 and 4.0 are one setting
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
        kind = "an integer" if isinstance(default, int) else "a number"
        raise InvalidInputError("settings", f"{key}={value!r} is not {kind}") from error
    return value


EXPERIMENTS: dict[str, Experiment] = {
    "synthetic": Experiment(
        name="synthetic",
        settings_path="alignpref.domains.synthetic:SyntheticSettings",
        problem_path="alignpref.domains.synthetic:synthetic_problem",
        policies=("mutual_information", "loglikelihood", "rho", *ALL_BASELINES),
        pool_size_setting="n_source",
        n_seeds=50,
        settings_added={"shift": "mixture", "target_scale": 1.0},
        quick={
            "n_seeds": 3,
            "n_queries": 8,
            "n_samples": 150,
            "n_source": 30,
            "n_target_items": 30,
            "n_target_queries": 30,
        },
    ),
    "feeding": Experiment(
        name="feeding",
        settings_path="alignpref.domains.feeding.problem:FeedingSettings",
        problem_path="alignpref.domains.feeding.problem:feeding_problem",
        policies=("mutual_information", "loglikelihood", "epic", "rho", *ALL_BASELINES),
        pool_size_setting="n_source",
        n_seeds=100,
        extra="feeding",
        claims=(*CORE_CLAIMS, Claim("C-EPIC", "epic", "epic")),
        quick={
            "n_seeds": 2,
            "n_queries": 5,
            "n_samples": 100,
            "n_source": 20,
            "n_target": 20,
            "n_target_queries": 20,
            "n_epic_samples": 50,
        },
    ),
    "shp": Experiment(
        name="shp",
        settings_path="alignpref.domains.shp.problem:SHPSettings",
        problem_path="alignpref.domains.shp.problem:shp_problem",
        prepare_path="alignpref.domains.shp.problem:prepare_shp",
        policies=("mutual_information", "loglikelihood", "rho", *ALL_BASELINES),
        pool_size_setting="max_source_posts",
        n_seeds=50,
        extra="nlp",
        claims=(*CORE_CLAIMS, Claim("C-LL-vs-rho", "loglikelihood", "rho", baseline="rho")),
        quick={"n_seeds": 2, "n_queries": 5, "n_samples": 100, "max_source_posts": 30},
    ),
}


def get_experiment(name: str) -> Experiment:
    """The experiment called ``name``."""
    if name not in EXPERIMENTS:
        raise InvalidInputError("experiment", f"unknown experiment {name!r}; choose one of {', '.join(EXPERIMENTS)}")
    return EXPERIMENTS[name]
