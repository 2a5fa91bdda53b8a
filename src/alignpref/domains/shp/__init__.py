"""The NLP domain: Stanford Human Preferences comments grouped by post."""

from alignpref.domains.shp.data import SHP_HUB_DATASET, SHP_SPLITS, SHP_SUBREDDITS, Community, load_shp

__all__ = ["SHP_HUB_DATASET", "SHP_SPLITS", "SHP_SUBREDDITS", "Community", "load_shp"]
