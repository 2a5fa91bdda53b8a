"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` beside the checkout (CI has it there), or ``$ALIGNPREF_SHARED_DATA``."""
    root = Path(os.environ.get("ALIGNPREF_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    if not root.is_dir():
        pytest.fail(f"shared test data not found at {root}; set ALIGNPREF_SHARED_DATA")
    return root
