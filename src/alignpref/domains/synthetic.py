"""The paper's synthetic domain-shift environment (section Results / Synthetic Environment).

Source trajectories have ``n_features = 15`` features i.i.d. ``N(0, 1)``. In the
target domain the first ``n_shifted = 10`` features follow the mixture
``0.5 N(-1, 1e-4) + 0.5 N(1, 1e-4)`` and the other 5 stay ``N(0, 1)``. The
reward is linear, the true weights are uniform on the unit sphere (one draw per
seed), and beta is calibrated so that 95% of simulated answers on the source
pool's pairs agree with the true reward.

Sizes (all settings of :class:`SyntheticSettings`): a source pool of 100
trajectories whose 4,950 pairs are the candidates (as in the authors' code);
100 target trajectories, which are the trajectory set of ``f^rho``; and 100
distinct random pairs of those target trajectories, the query set of ``f^LL``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import fraction, positive_int, positive_scalar
from alignpref.domains.base import FeatureDisplay, Problem
from alignpref.errors import InvalidInputError
from alignpref.metrics.target import TargetDomain
from alignpref.priors import UnitSpherePrior
from alignpref.queries import all_queries, subsample_queries
from alignpref.response import calibrate_beta
from alignpref.rewards import LinearReward

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SyntheticSettings:
    """Sizes and distributions of the synthetic environment (defaults: the paper's)."""

    n_features: int = 15
    n_shifted: int = 10
    mixture_mean: float = 1.0
    mixture_std: float = 0.01  # variance 1e-4
    n_source: int = 100
    n_target_items: int = 100
    n_target_queries: int = 100
    agreement: float = 0.95
    rho_beta: float = 1.0

    def __post_init__(self) -> None:
        positive_int(self.n_features, "n_features", minimum=1)
        positive_int(self.n_source, "n_source", minimum=2)
        positive_int(self.n_target_items, "n_target_items", minimum=2)
        positive_int(self.n_target_queries, "n_target_queries")
        positive_scalar(self.mixture_std, "mixture_std")
        positive_scalar(self.rho_beta, "rho_beta")
        fraction(self.agreement, "agreement", low=0.5)
        if not 0 <= self.n_shifted <= self.n_features:
            raise InvalidInputError(
                "n_shifted", f"must lie in [0, n_features = {self.n_features}], got {self.n_shifted}"
            )


def source_features(n: int, settings: SyntheticSettings, rng: np.random.Generator) -> FloatArray:
    """``(n, d)`` source trajectories: features i.i.d. N(0, 1)."""
    return rng.standard_normal((n, settings.n_features))


def target_features(n: int, settings: SyntheticSettings, rng: np.random.Generator) -> FloatArray:
    """``(n, d)`` target trajectories: the first ``n_shifted`` features from the two-point mixture."""
    features = rng.standard_normal((n, settings.n_features))
    signs = rng.choice([-1.0, 1.0], size=(n, settings.n_shifted))
    features[:, : settings.n_shifted] = signs * settings.mixture_mean + settings.mixture_std * rng.standard_normal(
        (n, settings.n_shifted)
    )
    return features


def synthetic_problem(seed: int, settings: SyntheticSettings | None = None) -> Problem:
    """The instance of seed ``seed``: true weights, source pool, target set and calibrated beta."""
    settings = settings or SyntheticSettings()
    seed = positive_int(seed, "seed", minimum=0)
    truth_rng, source_rng, target_rng, query_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)
    )
    prior = UnitSpherePrior(settings.n_features)
    truth = prior.sample(1, truth_rng)[0]
    source = source_features(settings.n_source, settings, source_rng)
    target_items = target_features(settings.n_target_items, settings, target_rng)
    target_queries = subsample_queries(all_queries(settings.n_target_items), settings.n_target_queries, query_rng)
    candidates = all_queries(settings.n_source)
    beta = calibrate_beta(source @ truth, candidates, settings.agreement)
    return Problem(
        domain="synthetic",
        seed=seed,
        reward=LinearReward(),
        prior=prior,
        source_items=source,
        candidates=candidates,
        target=TargetDomain(items=target_items, queries=target_queries),
        beta=beta,
        true_params=truth,
        metrics=("loglikelihood", "rho", "cosine"),
        display=FeatureDisplay(tuple(f"feature {i + 1}" for i in range(settings.n_features)), source),
        metric_options={"rho": {"beta": settings.rho_beta}},
    )
