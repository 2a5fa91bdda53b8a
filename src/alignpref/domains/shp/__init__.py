"""The NLP domain: Stanford Human Preferences comments and their 11 features.

Each comment is a "trajectory" with 11 features (:data:`FEATURE_NAMES`); a
linear reward over normalized features is learned from preferences between
comments of the same post in a source community and evaluated on a target
community (the paper's r/askvet -> r/askphilosophy, or here, offline, the
Stack Exchange sites pets -> philosophy in SHP's format).

Typical use::

    from alignpref.domains.shp import load_shp, compute_features, normalize

    source = load_shp("stackexchange", subreddit="pets")   # shipped; or load_shp("stanfordnlp/SHP", subreddit="askvet")
    target = load_shp("stackexchange", subreddit="philosophy")
    phi_s = compute_features(source)                            # with the shipped TweetEval classifiers
    phi_t = compute_features(target)
    z_s, z_t = normalize(phi_s, phi_t)                          # source statistics for both
    queries = source.within_post_pairs()                        # (n_queries, 2) comment indices

See ``docs/shp.md`` for data sources, backends, the cache and the choices made.
"""

from alignpref.domains.shp.data import (
    SHP_BUILTIN_DATASETS,
    SHP_HUB_DATASET,
    SHP_SPLITS,
    SHP_SUBREDDITS,
    Community,
    load_shp,
)
from alignpref.domains.shp.features import (
    FEATURE_NAMES,
    TWEETEVAL_DIR_ENV,
    CommentScorer,
    FeatureBackend,
    FeatureScaling,
    FeatureTable,
    compute_features,
    normalize,
    offline_backend,
    roberta_backend,
)
from alignpref.domains.shp.readability import READABILITY_FEATURES, ReadabilityScorer
from alignpref.domains.shp.relevance import EmbeddingRelevanceScorer
from alignpref.domains.shp.tweeteval import (
    PRETRAINED_TASKS,
    TWEETEVAL_HUB_DATASET,
    TWEETEVAL_LABELS,
    TWEETEVAL_TASKS,
    PretrainedTweetEvalScorer,
    RobertaTweetEvalScorer,
    TfidfTweetEvalModel,
    TfidfTweetEvalScorer,
    TweetEvalData,
    TweetEvalScores,
    VaderSentimentScorer,
    evaluate_tweeteval,
    task_score,
    tweet_preprocess,
)

__all__ = [
    "FEATURE_NAMES",
    "PRETRAINED_TASKS",
    "READABILITY_FEATURES",
    "SHP_BUILTIN_DATASETS",
    "SHP_HUB_DATASET",
    "SHP_SPLITS",
    "SHP_SUBREDDITS",
    "TWEETEVAL_DIR_ENV",
    "TWEETEVAL_HUB_DATASET",
    "TWEETEVAL_LABELS",
    "TWEETEVAL_TASKS",
    "CommentScorer",
    "Community",
    "EmbeddingRelevanceScorer",
    "FeatureBackend",
    "FeatureScaling",
    "FeatureTable",
    "PretrainedTweetEvalScorer",
    "ReadabilityScorer",
    "RobertaTweetEvalScorer",
    "TfidfTweetEvalModel",
    "TfidfTweetEvalScorer",
    "TweetEvalData",
    "TweetEvalScores",
    "VaderSentimentScorer",
    "compute_features",
    "evaluate_tweeteval",
    "load_shp",
    "normalize",
    "offline_backend",
    "roberta_backend",
    "task_score",
    "tweet_preprocess",
]
