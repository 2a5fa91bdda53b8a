"""Test data of the feeding domain, shipped in ``tests/data/assistive`` (see its NOTICE.md).

The kinematics-only URDFs of Assistive Gym's arms and the reset fixtures measured from
Assistive Gym's feeding environments. They are test fixtures only: the product builds its
arms from the robosuite wheel's models.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from alignpref.domains.feeding import ArmKinematics, load_arm

ASSISTIVE_DIR = Path(__file__).resolve().parents[2] / "data" / "assistive"
URDF_FILES = {"sawyer": "sawyer_kin.urdf", "jaco": "jaco_kin.urdf"}


@pytest.fixture(scope="session")
def assistive_dir() -> Path:
    return ASSISTIVE_DIR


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
