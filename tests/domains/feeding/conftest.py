"""Shared test data for the feeding domain.

The kinematics-only URDFs and the reset fixtures measured from Assistive Gym live in
``<repo root>/../shared/data/assistive`` (``$ALIGNPREF_SHARED_DATA`` overrides
``<repo root>/../shared/data``). The product never reads that folder.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from alignpref.domains.feeding import ArmKinematics, load_arm

REPO_ROOT = Path(__file__).resolve().parents[3]
URDF_FILES = {"sawyer": "sawyer_kin.urdf", "jaco": "jaco_kin.urdf"}


def assistive_data_dir() -> Path:
    root = Path(os.environ.get("ALIGNPREF_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))
    return root / "assistive"


@pytest.fixture(scope="session")
def assistive_dir() -> Path:
    folder = assistive_data_dir()
    if not (folder / "ag_reset_fixtures.json").is_file():
        pytest.fail(f"shared Assistive Gym test data not found in {folder} (set ALIGNPREF_SHARED_DATA)")
    return folder


@pytest.fixture(scope="session")
def reset_fixtures(assistive_dir: Path) -> dict:
    return json.loads((assistive_dir / "ag_reset_fixtures.json").read_text())


@pytest.fixture(scope="session")
def urdf_paths(assistive_dir: Path) -> dict[str, Path]:
    """Assistive Gym's kinematics-only URDF of each arm."""
    return {arm: assistive_dir / name for arm, name in URDF_FILES.items()}


@pytest.fixture(scope="session")
def urdf_arms(urdf_paths: dict[str, Path]) -> dict[str, ArmKinematics]:
    """Kinematics of both arms compiled from Assistive Gym's URDFs."""
    return {arm: load_arm(arm, model_file=path) for arm, path in urdf_paths.items()}
