"""The NLP domain: Stanford Human Preferences comments grouped by post, and their features."""

from alignpref.domains.shp.data import SHP_HUB_DATASET, SHP_SPLITS, SHP_SUBREDDITS, Community, load_shp
from alignpref.domains.shp.readability import READABILITY_FEATURES, ReadabilityScorer

__all__ = [
    "READABILITY_FEATURES",
    "SHP_HUB_DATASET",
    "SHP_SPLITS",
    "SHP_SUBREDDITS",
    "Community",
    "ReadabilityScorer",
    "load_shp",
]
