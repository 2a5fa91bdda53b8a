from __future__ import annotations

import numpy as np
import pytest

from alignpref.domains.feeding import GOAL_BOX, JACO, MOUTH, PRIOR_BOX, SAWYER, BasePose, Box
from alignpref.domains.feeding.scene import arm_spec
from alignpref.errors import InvalidInputError


def test_goal_and_prior_boxes_surround_the_mouth():
    np.testing.assert_allclose(GOAL_BOX.low, MOUTH - 0.15)
    np.testing.assert_allclose(GOAL_BOX.high, MOUTH + 0.15)
    np.testing.assert_allclose(PRIOR_BOX.low, MOUTH - 0.3)
    np.testing.assert_allclose(PRIOR_BOX.center, MOUTH)


def test_box_sampling_is_uniform_inside_and_seeded():
    points = GOAL_BOX.sample(2000, 5)
    assert points.shape == (2000, 3)
    assert GOAL_BOX.contains(points).all()
    np.testing.assert_allclose(points.mean(axis=0), MOUTH, atol=0.01)
    np.testing.assert_array_equal(points, GOAL_BOX.sample(2000, np.random.default_rng(5)))
    assert not GOAL_BOX.contains(MOUTH + 0.2)
    assert GOAL_BOX.contains(np.stack([MOUTH, MOUTH + 0.2])).tolist() == [True, False]


def test_box_rejects_bad_corners_and_points():
    with pytest.raises(InvalidInputError, match="high"):
        Box(np.zeros(3), np.array([1.0, 0.0, 1.0]))
    with pytest.raises(InvalidInputError, match="low"):
        Box(np.zeros(2), np.ones(2))
    with pytest.raises(InvalidInputError, match="points"):
        GOAL_BOX.contains(np.zeros((4, 2)))
    with pytest.raises(InvalidInputError, match="n"):
        GOAL_BOX.sample(0)


def test_pybullet_inertial_pose_converts_to_the_root_link():
    # Sawyer turned a quarter turn: the inertial origin (-0.1, 0, 0.07) turns into (0, -0.1, 0.07).
    quarter = [0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    base = BasePose.from_pybullet_inertial([1.0, 2.0, 3.0], quarter, SAWYER.pybullet_inertial_origin)
    np.testing.assert_allclose(base.position, [1.0, 2.1, 2.93])
    np.testing.assert_allclose(base.quaternion, [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])


def test_scene_bases_match_the_measured_scene():
    np.testing.assert_allclose(JACO.base.position, [-0.35, -0.30, 0.36])
    np.testing.assert_allclose(JACO.base.rotation.as_euler("xyz"), [0.0, 0.0, -np.pi / 2], atol=1e-12)
    # The mean Sawyer pybullet base (-0.982, -0.11, 0.975) is 0.1 m behind and 0.07 m above the root link.
    np.testing.assert_allclose(SAWYER.base.position + np.array([-0.1, 0.0, 0.07]), [-0.982, -0.11, 0.975], atol=0.005)


def test_arm_lookup():
    assert arm_spec("Sawyer") is SAWYER
    assert arm_spec(JACO) is JACO
    with pytest.raises(InvalidInputError, match="unknown arm"):
        arm_spec("baxter")
    with pytest.raises(InvalidInputError, match="quaternion"):
        BasePose(np.zeros(3), np.zeros(4))
