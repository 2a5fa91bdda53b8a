"""Data shipped inside the package, each folder with its licence and provenance (README.md).

- ``stackexchange``: the Stack Exchange sites pets, philosophy and beer as SHP-format
  JSON lines (gzip), CC BY-SA 4.0. ``load_shp("stackexchange", subreddit="pets")``
  and ``data = "stackexchange"`` in a config name it.
- ``tweeteval``: the offline backend's TF-IDF + logistic-regression classifiers for
  TweetEval's emotion, hate, irony and offensive tasks, as arrays (``.npz``) and JSON
  vocabularies, with a model card; used when no TweetEval data is given.

:func:`builtin_dataset` resolves a name to its folder wherever the package is installed,
independent of the current directory.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from alignpref.errors import InvalidInputError, ResourceUnavailableError

__all__ = ["BUILTIN_DATASETS", "builtin_dataset"]

BUILTIN_DATASETS: dict[str, str] = {
    "stackexchange": "Stack Exchange pets, philosophy and beer in SHP's format (CC BY-SA 4.0)",
    "tweeteval": "TF-IDF classifiers trained on TweetEval's emotion, hate, irony and offensive tasks",
}
"""The shipped folders by name, with a one-line description."""


def builtin_dataset(name: str) -> Path:
    """The folder of the shipped data set ``name`` (one of :data:`BUILTIN_DATASETS`)."""
    if name not in BUILTIN_DATASETS:
        raise InvalidInputError("name", f"no built-in data set {name!r}; built-in: {', '.join(BUILTIN_DATASETS)}")
    folder = files(__name__) / name
    if not isinstance(folder, Path) or not folder.is_dir():
        raise ResourceUnavailableError(
            f"the built-in data set {name!r} is missing from the installed package ({folder}); reinstall alignpref"
        )
    return folder
