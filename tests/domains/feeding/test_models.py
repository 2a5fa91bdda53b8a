from __future__ import annotations

import functools
import hashlib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from alignpref.domains.feeding import ARMS, BasePose, ModelUnavailableError, load_arm, models
from alignpref.domains.feeding.models import ROBOSUITE_MEMBERS, extract_robosuite_models
from alignpref.errors import InvalidInputError


def make_wheel(folder: Path, members: dict[str, str]) -> tuple[Path, str]:
    wheel = folder / "robosuite-fake.whl"
    with zipfile.ZipFile(wheel, "w") as archive:
        for name, text in members.items():
            archive.writestr(name, text)
    return wheel, hashlib.sha256(wheel.read_bytes()).hexdigest()


FAKE_MEMBERS = {
    ROBOSUITE_MEMBERS["sawyer"]: "<mujoco model='sawyer'/>",
    ROBOSUITE_MEMBERS["jaco"]: "<mujoco model='jaco'/>",
    f"robosuite-{models.ROBOSUITE_VERSION}.dist-info/licenses/LICENSE": "MIT License",
    "robosuite/other.py": "ignored",
}


def test_extracts_only_the_robot_files_and_license(tmp_path):
    wheel, digest = make_wheel(tmp_path, FAKE_MEMBERS)
    destination = tmp_path / "cache"
    extract_robosuite_models(wheel, destination, expected_sha256=digest)
    assert (destination / "sawyer" / "robot.xml").read_text() == "<mujoco model='sawyer'/>"
    assert (destination / "jaco" / "robot.xml").read_text() == "<mujoco model='jaco'/>"
    assert (destination / "LICENSE").read_text() == "MIT License"
    assert sorted(p.name for p in destination.rglob("*") if p.is_file()) == ["LICENSE", "robot.xml", "robot.xml"]


def test_asset_files_apply_the_compiler_folders_once_each():
    model = """<mujoco><compiler meshdir="meshes" texturedir="textures/"/>
      <asset><mesh name="a" file="a.stl"/><mesh name="b" file="sub/../a.stl"/><mesh name="c" file="c.obj"/>
      <texture name="t" type="2d" file="wood.png"/><material name="m"/></asset></mujoco>"""
    assert models.asset_files(model) == ["meshes/a.stl", "meshes/c.obj", "textures/wood.png"]
    assert models.asset_files("<mujoco><asset><mesh file='x.stl'/></asset></mujoco>") == ["x.stl"]
    with pytest.raises(ModelUnavailableError, match="outside"):
        models.asset_files("<mujoco><asset><mesh file='../../etc/x.stl'/></asset></mujoco>")
    with pytest.raises(ModelUnavailableError, match="XML"):
        models.asset_files("<mujoco>")


def test_extracts_the_meshes_a_robot_references_beside_it(tmp_path):
    sawyer = "<mujoco model='sawyer'><asset><mesh name='l0' file='obj_meshes/l0/l0_0.obj'/></asset></mujoco>"
    members = FAKE_MEMBERS | {
        ROBOSUITE_MEMBERS["sawyer"]: sawyer,
        "robosuite/models/assets/robots/sawyer/obj_meshes/l0/l0_0.obj": "v 0 0 0",
        "robosuite/models/assets/robots/sawyer/obj_meshes/l0/unused.obj": "v 1 1 1",
    }
    wheel, digest = make_wheel(tmp_path, members)
    destination = tmp_path / "cache"
    extract_robosuite_models(wheel, destination, expected_sha256=digest)
    assert (destination / "sawyer" / "obj_meshes" / "l0" / "l0_0.obj").read_text() == "v 0 0 0"
    assert sorted(p.relative_to(destination).as_posix() for p in destination.rglob("*") if p.is_file()) == [
        "LICENSE",
        "jaco/robot.xml",
        "sawyer/obj_meshes/l0/l0_0.obj",
        "sawyer/robot.xml",
    ]
    del members["robosuite/models/assets/robots/sawyer/obj_meshes/l0/l0_0.obj"]
    wheel.unlink()
    wheel, digest = make_wheel(tmp_path, members)
    with pytest.raises(ModelUnavailableError, match="not a robosuite"):
        extract_robosuite_models(wheel, tmp_path / "other", expected_sha256=digest)


def test_visual_model_file_completes_a_cache_that_lacks_the_meshes(tmp_path, monkeypatch):
    sawyer = "<mujoco model='sawyer'><asset><mesh name='l0' file='meshes/l0.stl'/></asset></mujoco>"
    members = FAKE_MEMBERS | {
        ROBOSUITE_MEMBERS["sawyer"]: sawyer,
        "robosuite/models/assets/robots/sawyer/meshes/l0.stl": "solid",
    }
    wheel, digest = make_wheel(tmp_path, members)
    cache = tmp_path / "cache"
    old = cache / "models" / f"robosuite-{models.ROBOSUITE_VERSION}" / "sawyer"
    old.mkdir(parents=True)
    (old / "robot.xml").write_text(sawyer)  # a cache from before the meshes were kept
    monkeypatch.setenv("ALIGNPREF_CACHE_DIR", str(cache))
    monkeypatch.setenv(models.WHEEL_ENV_VAR, str(wheel))
    monkeypatch.setattr(
        models, "extract_robosuite_models", functools.partial(extract_robosuite_models, expected_sha256=digest)
    )
    assert models.robosuite_model_file("sawyer") == old / "robot.xml"
    assert not (old / "meshes").exists()
    assert models.robosuite_visual_model_file("sawyer") == old / "robot.xml"
    assert (old / "meshes" / "l0.stl").read_text() == "solid"


def test_refuses_a_wheel_with_the_wrong_checksum(tmp_path):
    wheel, _ = make_wheel(tmp_path, FAKE_MEMBERS)
    with pytest.raises(ModelUnavailableError, match="SHA-256"):
        extract_robosuite_models(wheel, tmp_path / "cache")
    assert not (tmp_path / "cache").exists()


def test_refuses_a_wheel_without_the_robots(tmp_path):
    wheel, digest = make_wheel(tmp_path, {"robosuite/__init__.py": ""})
    with pytest.raises(ModelUnavailableError, match="not a robosuite"):
        extract_robosuite_models(wheel, tmp_path / "cache", expected_sha256=digest)


def test_local_wheel_from_the_environment_is_checked_before_caching(tmp_path, monkeypatch):
    wheel, _ = make_wheel(tmp_path, FAKE_MEMBERS)
    monkeypatch.setenv("ALIGNPREF_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv(models.WHEEL_ENV_VAR, str(wheel))
    with pytest.raises(ModelUnavailableError, match="SHA-256"):
        models.robosuite_model_file("jaco")
    assert not list((tmp_path / "cache").rglob("robot.xml"))
    with pytest.raises(InvalidInputError, match="arm"):
        models.robosuite_model_file("panda")


@pytest.fixture(scope="module")
def robosuite_arms() -> dict:
    """Both arms from the robosuite models (fetched from PyPI into the cache on first use, as for a user)."""
    return {arm: load_arm(arm) for arm in ARMS}


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_robosuite_model_agrees_with_the_urdf(arm, robosuite_arms, urdf_arms):
    robosuite = robosuite_arms[arm]
    urdf = urdf_arms[arm]
    rng = np.random.default_rng(0)
    lower = np.maximum(robosuite.joint_lower, urdf.joint_lower)
    upper = np.minimum(robosuite.joint_upper, urdf.joint_upper)
    angles = rng.uniform(lower, upper, size=(300, 7))
    robosuite_positions, robosuite_rotations = robosuite.spoon_poses(angles)
    urdf_positions, urdf_rotations = urdf.spoon_poses(angles)
    assert np.abs(robosuite_positions - urdf_positions).max() < 2e-5
    assert np.abs(robosuite_rotations - urdf_rotations).max() < 1e-4


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_robosuite_model_reproduces_assistive_gym_spoon_positions(arm, robosuite_arms, reset_fixtures):
    spec = ARMS[arm]
    robosuite = robosuite_arms[arm]
    for record in reset_fixtures[arm]:
        base = BasePose.from_pybullet_inertial(record["base_pos"], record["base_orn"], spec.pybullet_inertial_origin)
        spoon = robosuite.with_base(base).spoon_positions(np.array(record["q0"]))
        assert np.linalg.norm(spoon - np.array(record["spoon"])) < 0.5e-3
