from __future__ import annotations

from xml.etree import ElementTree

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from alignpref.domains.feeding import ARMS, TOOL_ORIENTATION, BasePose, ModelUnavailableError, load_arm
from alignpref.domains.feeding.models import compile_arm_model
from alignpref.errors import InvalidInputError

FIXTURE_TOLERANCE_M = 0.5e-3


def tool_angle_to_target(rotations: np.ndarray) -> np.ndarray:
    w, x, y, z = TOOL_ORIENTATION
    target = Rotation.from_quat([x, y, z, w])
    return (target.inv() * Rotation.from_matrix(rotations)).magnitude()


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_reproduces_assistive_gym_spoon_positions(arm, urdf_arms, reset_fixtures):
    spec = ARMS[arm]
    assert tuple(reset_fixtures[f"{arm}_joint_names"]) == spec.joint_names
    errors = []
    for record in reset_fixtures[arm]:
        base = BasePose.from_pybullet_inertial(record["base_pos"], record["base_orn"], spec.pybullet_inertial_origin)
        spoon = urdf_arms[arm].with_base(base).spoon_positions(np.array(record["q0"]))
        errors.append(np.linalg.norm(spoon - np.array(record["spoon"])))
    assert len(errors) == 8
    assert max(errors) < FIXTURE_TOLERANCE_M, f"max error {max(errors) * 1e3:.3f} mm"


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_tool_frame_has_the_target_orientation_at_assistive_gym_resets(arm, urdf_arms, reset_fixtures):
    spec = ARMS[arm]
    for record in reset_fixtures[arm]:
        base = BasePose.from_pybullet_inertial(record["base_pos"], record["base_orn"], spec.pybullet_inertial_origin)
        _, rotation = urdf_arms[arm].with_base(base).spoon_poses(np.array(record["q0"]))
        assert tool_angle_to_target(rotation) < 0.02


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_pybullet_inertial_origin_is_the_urdf_root_inertial(arm, urdf_paths):
    root = ElementTree.parse(urdf_paths[arm]).getroot()
    child_links = {joint.find("child").get("link") for joint in root.iter("joint")}
    (root_link,) = [link for link in root.iter("link") if link.get("name") not in child_links]
    origin = root_link.find("inertial/origin")
    np.testing.assert_allclose([float(v) for v in origin.get("xyz").split()], ARMS[arm].pybullet_inertial_origin)
    assert [float(v) for v in (origin.get("rpy") or "0 0 0").split()] == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_ik_reaches_reachable_poses(arm, urdf_arms):
    kinematics = urdf_arms[arm]
    rng = np.random.default_rng(3)
    targets = kinematics.arm.start_center + rng.normal(0, 0.03, (20, 3))
    solution = kinematics.solve_ik(targets, kinematics.arm.ik_seed + rng.normal(0, 0.05, (20, 7)))
    assert solution.converged.all()
    reached, rotations = kinematics.spoon_poses(solution.joint_angles)
    assert np.linalg.norm(reached - targets, axis=1).max() < 1e-4
    assert tool_angle_to_target(rotations).max() < 1.5e-3
    np.testing.assert_allclose(solution.position_error, np.linalg.norm(reached - targets, axis=1), atol=1e-12)


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_ik_keeps_unreachable_targets_within_joint_limits(arm, urdf_arms):
    kinematics = urdf_arms[arm]
    solution = kinematics.solve_ik(np.array([[2.0, 2.0, 3.0]]), kinematics.arm.ik_seed, max_iterations=30)
    assert not solution.converged[0]
    assert solution.position_error[0] > 1.0
    assert np.all(solution.joint_angles >= kinematics.joint_lower)
    assert np.all(solution.joint_angles <= kinematics.joint_upper)


def test_spoon_positions_keep_leading_shape(urdf_arms):
    kinematics = urdf_arms["sawyer"]
    angles = np.broadcast_to(kinematics.arm.ik_seed, (2, 3, 7))
    positions = kinematics.spoon_positions(angles)
    assert positions.shape == (2, 3, 3)
    np.testing.assert_allclose(positions[1, 2], kinematics.spoon_positions(kinematics.arm.ik_seed))


def test_bad_inputs_name_the_argument(urdf_arms):
    kinematics = urdf_arms["jaco"]
    with pytest.raises(InvalidInputError, match="joint_angles"):
        kinematics.spoon_positions(np.zeros((4, 6)))
    with pytest.raises(InvalidInputError, match="spoon_positions"):
        kinematics.solve_ik(np.zeros((4, 2)), kinematics.arm.ik_seed)
    with pytest.raises(InvalidInputError, match="seeds"):
        kinematics.solve_ik(np.zeros((4, 3)), np.zeros((3, 7)))
    with pytest.raises(InvalidInputError, match="tool_orientation"):
        kinematics.solve_ik(np.zeros((4, 3)), kinematics.arm.ik_seed, tool_orientation=(1.0, 1.0, 0.0, 0.0))
    with pytest.raises(InvalidInputError, match="arm"):
        load_arm("ur5")
    with pytest.raises(InvalidInputError, match="model_file"):
        load_arm("jaco", model_file="/nonexistent/jaco.urdf")
    with pytest.raises(InvalidInputError, match="base"):
        kinematics.with_base((0, 0, 0))


def test_a_model_of_the_wrong_arm_is_refused(assistive_dir):
    with pytest.raises(ModelUnavailableError, match="right_l6"):
        compile_arm_model(ARMS["sawyer"], assistive_dir / "jaco_kin.urdf")
