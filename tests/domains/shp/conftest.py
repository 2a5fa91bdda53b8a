"""Fixtures of the SHP domain tests: the shared data folder, a session cache, trained classifiers."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from alignpref.datasets import builtin_dataset

# Hermetic Hugging Face libraries: no hub, an empty cache. Set before any of them is imported
# (alignpref imports them lazily), since they read these variables at import time.
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["HF_DATASETS_OFFLINE"] = "1"
os.environ["TRANSFORMERS_OFFLINE"] = "1"
os.environ["HF_HOME"] = tempfile.mkdtemp(prefix="alignpref-hf-home-")

REPO_ROOT = Path(__file__).resolve().parents[3]


def _shared_data() -> Path:
    return Path(os.environ.get("ALIGNPREF_SHARED_DATA") or REPO_ROOT.parent / "shared" / "data")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``<repo root>/../shared/data``, or ``$ALIGNPREF_SHARED_DATA``."""
    path = _shared_data()
    if not (path / "stackexchange").is_dir() or not (path / "tweeteval").is_dir():
        pytest.fail(f"shared data not found at {path} (set ALIGNPREF_SHARED_DATA)")
    return path


@pytest.fixture(scope="session")
def stackexchange() -> Path:
    """The Stack Exchange communities shipped in the package (``alignpref/datasets/stackexchange``)."""
    return builtin_dataset("stackexchange")


@pytest.fixture(scope="session")
def tweeteval_dir(shared_data: Path) -> Path:
    return shared_data / "tweeteval"


@pytest.fixture(scope="session", autouse=True)
def session_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Point alignpref's cache at a fresh folder for the whole session (never the user's)."""
    path = tmp_path_factory.mktemp("alignpref-cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ALIGNPREF_CACHE_DIR", str(path))
        patch.delenv("ALIGNPREF_TWEETEVAL_DIR", raising=False)
        yield path


@pytest.fixture(scope="session")
def offline(tweeteval_dir: Path) -> Any:
    """The offline backend with its TweetEval classifiers trained once for the session."""
    from alignpref.domains.shp import TfidfTweetEvalScorer, offline_backend

    backend = offline_backend(tweeteval_dir)
    classifiers = backend.scorers[0]
    assert isinstance(classifiers, TfidfTweetEvalScorer)
    classifiers.models()
    return backend
