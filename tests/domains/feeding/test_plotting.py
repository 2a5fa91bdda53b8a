from __future__ import annotations

import pytest

from alignpref.domains.feeding import ARMS, generate_trajectories, plot_spoon_paths
from alignpref.errors import InvalidInputError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def both_arms(urdf_arms):
    return [generate_trajectories(arm, 8, 0, kinematics=urdf_arms[arm]) for arm in ARMS]


def test_writes_a_png(tmp_path, both_arms):
    written = plot_spoon_paths(both_arms, tmp_path / "figures" / "spoon_paths.png", max_paths=5, dpi=60)
    assert written == tmp_path / "figures" / "spoon_paths.png"
    data = written.read_bytes()
    assert data.startswith(PNG_SIGNATURE)
    assert len(data) > 5_000


def test_rejects_bad_arguments(tmp_path, both_arms):
    with pytest.raises(InvalidInputError, match="trajectories"):
        plot_spoon_paths([], tmp_path / "empty.png")
    with pytest.raises(InvalidInputError, match="path"):
        plot_spoon_paths(both_arms, tmp_path / "paths.pdf")
    with pytest.raises(InvalidInputError, match="max_paths"):
        plot_spoon_paths(both_arms, tmp_path / "paths.png", max_paths=0)
    assert not list(tmp_path.iterdir())
