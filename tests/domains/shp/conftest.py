"""Fixtures of the SHP domain tests: the shipped data, a session cache, the offline backend, a tiny TweetEval."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from tweeteval_helpers import write_tiny_tweeteval

from alignpref.datasets import builtin_dataset

# Hermetic Hugging Face libraries: no hub, an empty cache. Set before any of them is imported
# (alignpref imports them lazily), since they read these variables at import time.
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["HF_DATASETS_OFFLINE"] = "1"
os.environ["TRANSFORMERS_OFFLINE"] = "1"
os.environ["HF_HOME"] = tempfile.mkdtemp(prefix="alignpref-hf-home-")


@pytest.fixture(scope="session")
def stackexchange() -> Path:
    """The Stack Exchange communities shipped in the package (``alignpref/datasets/stackexchange``)."""
    return builtin_dataset("stackexchange")


@pytest.fixture(scope="session", autouse=True)
def session_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Point alignpref's cache at a fresh folder for the whole session (never the user's)."""
    path = tmp_path_factory.mktemp("alignpref-cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("ALIGNPREF_CACHE_DIR", str(path))
        patch.delenv("ALIGNPREF_TWEETEVAL_DIR", raising=False)
        yield path


@pytest.fixture(scope="session")
def offline() -> Any:
    """The offline backend as a user gets it: the shipped TweetEval classifiers, VADER, textstat, MiniLM."""
    from alignpref.domains.shp import offline_backend

    return offline_backend()


@pytest.fixture(scope="session")
def tiny_tweeteval(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small folder in TweetEval's layout (all five tasks, synthetic tweets), for the training code."""
    return write_tiny_tweeteval(tmp_path_factory.mktemp("tiny-tweeteval"))
