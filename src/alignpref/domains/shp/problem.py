"""The NLP experiment as a :class:`~alignpref.domains.base.Problem` (paper, Results / NLP Task).

Each comment is a trajectory with the 11 features of :mod:`~alignpref.domains.shp.features`,
z-scored with the **source** community's statistics (applied to both
communities). A linear reward over them is learned from preferences between
comments of the same source post and evaluated on the target community:
``f^LL`` on every pair of comments of the same target post, ``f^rho`` over all
target comments. Per seed, the true weights are uniform on the unit sphere and
beta is calibrated to 95% agreement on the source pairs.

The paper's data is SHP's r/askvet -> r/askphilosophy (``data =
"stanfordnlp/SHP"``, the default; needs the Hugging Face hub). Offline, the
Stack Exchange stand-in shipped with alignpref (``data = "stackexchange"``,
``pets`` -> ``philosophy``; ``configs/shp-stackexchange.toml``) or any folder of
SHP-format files works.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import fraction, positive_int
from alignpref.domains.base import Problem, TextDisplay
from alignpref.domains.shp.data import SHP_HUB_DATASET, load_shp
from alignpref.domains.shp.features import compute_features, normalize
from alignpref.metrics.target import TargetDomain
from alignpref.priors import UnitSpherePrior
from alignpref.queries import grouped_queries
from alignpref.response import calibrate_beta
from alignpref.rewards import LinearReward

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SHPSettings:
    """Data and features of the NLP experiment.

    Attributes:
        data: ``"stanfordnlp/SHP"`` (the hub), ``"stackexchange"`` (shipped with
            alignpref), or a folder/file of SHP-format JSON lines (relative to the
            current directory; ``./stackexchange`` for a local folder of that name).
        source: community the person answers about (``askvet``; offline ``pets``).
        target: community the reward is deployed on (``askphilosophy``; offline ``philosophy``).
        backend: feature backend, ``"offline"`` or ``"roberta"``.
        tweeteval_data: TweetEval data to train the offline classifiers on: a
            ``datasets`` folder in TweetEval's layout or ``"cardiffnlp/tweet_eval"``
            (the hub). Empty: ``$ALIGNPREF_TWEETEVAL_DIR``, else the classifiers
            shipped with alignpref.
        max_source_posts: keep only the first this many source posts (0: all).
        agreement: beta is calibrated to this agreement on the source pairs.
        rho_beta: inverse temperature of the rho projection.
    """

    data: str = SHP_HUB_DATASET
    source: str = "askvet"
    target: str = "askphilosophy"
    backend: str = "offline"
    tweeteval_data: str = ""
    max_source_posts: int = 0
    agreement: float = 0.95
    rho_beta: float = 1.0

    def __post_init__(self) -> None:
        positive_int(self.max_source_posts, "max_source_posts", minimum=0)
        fraction(self.agreement, "agreement", low=0.5)


@dataclass(frozen=True)
class SHPData:
    """Normalized features and texts of both communities (computed once per sweep).

    Attributes:
        source_features: ``(n_source, 11)`` z-scored features of the source comments.
        source_groups: ``(n_source,)`` post index of each source comment.
        source_comments: source comment texts.
        source_posts: the post text of each source comment.
        target_features: ``(n_target, 11)`` target features, z-scored with the source's statistics.
        target_groups: ``(n_target,)`` post index of each target comment.
        feature_names: the 11 names.
    """

    source_features: FloatArray
    source_groups: NDArray[np.intp]
    source_comments: tuple[str, ...]
    source_posts: tuple[str, ...]
    target_features: FloatArray
    target_groups: NDArray[np.intp]
    feature_names: tuple[str, ...]


def prepare_shp(settings: SHPSettings) -> SHPData:
    """Load both communities and compute (or read from the cache) their normalized features."""
    source = load_shp(settings.data, subreddit=settings.source)
    target = load_shp(settings.data, subreddit=settings.target)
    tweeteval = settings.tweeteval_data or None
    source_raw = compute_features(source, settings.backend, tweeteval_data=tweeteval)
    target_raw = compute_features(target, settings.backend, tweeteval_data=tweeteval)
    source_z, target_z = normalize(source_raw, target_raw)
    keep = np.arange(source.n_comments)
    if settings.max_source_posts:
        keep = np.flatnonzero(source.groups < settings.max_source_posts)
    return SHPData(
        source_features=np.asarray(source_z.values)[keep],
        source_groups=np.asarray(source.groups)[keep],
        source_comments=tuple(source.comments[i] for i in keep),
        source_posts=tuple(source.comment_post_texts[i] for i in keep),
        target_features=np.asarray(target_z.values),
        target_groups=np.asarray(target.groups),
        feature_names=tuple(source_z.names),
    )


def shp_problem(seed: int, settings: SHPSettings | None = None, data: SHPData | None = None) -> Problem:
    """The NLP instance of seed ``seed`` (``data`` from :func:`prepare_shp`, computed if not given)."""
    settings = settings or SHPSettings()
    data = data if data is not None else prepare_shp(settings)
    seed = positive_int(seed, "seed", minimum=0)
    prior = UnitSpherePrior(data.source_features.shape[1])
    truth = prior.sample(1, np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0]))[0]
    candidates = grouped_queries(data.source_groups)
    beta = calibrate_beta(data.source_features @ truth, candidates, settings.agreement)
    return Problem(
        domain="shp",
        seed=seed,
        reward=LinearReward(),
        prior=prior,
        source_items=data.source_features,
        candidates=candidates,
        target=TargetDomain(items=data.target_features, queries=grouped_queries(data.target_groups)),
        beta=beta,
        true_params=truth,
        metrics=("loglikelihood", "rho", "cosine"),
        display=TextDisplay(data.source_comments, data.source_posts),
        metric_options={"rho": {"beta": settings.rho_beta}},
    )


#: Environment variable naming a TOML file whose ``[settings]`` table configures :func:`labeling_problem`
#: (the format of ``alignpref run --config``, e.g. ``configs/shp-stackexchange.toml``).
LABELING_CONFIG_ENV = "ALIGNPREF_SHP_CONFIG"


def labeling_problem(seed: int) -> Problem:
    """The NLP problem for a real person: comments of one source post side by side, no true weights.

    The data comes from the settings in ``$ALIGNPREF_SHP_CONFIG`` (default: SHP from the
    hub). Beta is the one calibrated for random true weights of this seed, a stand-in
    for a person's consistency on normalized features.
    """
    config_path = os.environ.get(LABELING_CONFIG_ENV)
    configured = tomllib.loads(Path(config_path).read_text()).get("settings", {}) if config_path else {}
    settings = SHPSettings(**configured)
    return replace(shp_problem(seed, settings), true_params=None)
