from __future__ import annotations

import numpy as np
import pytest

from alignpref.domains.feeding import (
    ACTION_DIM,
    ARMS,
    GOAL_BOX,
    STATE_DIM,
    Box,
    FeedingTrajectories,
    generate_trajectories,
)
from alignpref.errors import InvalidInputError

N = 30
STEPS = 20


@pytest.fixture(scope="module")
def trajectories(urdf_arms) -> dict[str, FeedingTrajectories]:
    return {arm: generate_trajectories(arm, N, 7, kinematics=urdf_arms[arm]) for arm in ARMS}


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_shapes(arm, trajectories):
    result = trajectories[arm]
    assert result.arm == arm
    assert result.n_trajectories == N
    assert result.n_steps == STEPS
    assert result.joint_angles.shape == (N, STEPS + 1, 7)
    assert result.spoon_path.shape == (N, STEPS + 1, 3)
    assert result.spoon_positions.shape == (N, STEPS, 3)
    assert result.states.shape == (N, STEPS + 1, STATE_DIM)
    assert result.actions.shape == (N, STEPS, ACTION_DIM)
    assert result.targets.shape == (N, 3)
    states, actions, next_states = result.transitions()
    assert states.shape == next_states.shape == (N * STEPS, STATE_DIM)
    assert actions.shape == (N * STEPS, ACTION_DIM)


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_deterministic_given_the_seed(arm, urdf_arms, trajectories):
    again = generate_trajectories(arm, N, np.random.default_rng(7), kinematics=urdf_arms[arm])
    np.testing.assert_array_equal(again.joint_angles, trajectories[arm].joint_angles)
    np.testing.assert_array_equal(again.spoon_path, trajectories[arm].spoon_path)
    other = generate_trajectories(arm, N, 8, kinematics=urdf_arms[arm])
    assert not np.allclose(other.spoon_path, trajectories[arm].spoon_path)


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_joint_limits_respected(arm, urdf_arms, trajectories):
    kinematics = urdf_arms[arm]
    angles = trajectories[arm].joint_angles
    assert np.all(angles >= kinematics.joint_lower)
    assert np.all(angles <= kinematics.joint_upper)
    noisy = generate_trajectories(arm, 10, 1, kinematics=kinematics, noise_std=3.0)
    assert np.all(noisy.joint_angles >= kinematics.joint_lower)
    assert np.all(noisy.joint_angles <= kinematics.joint_upper)
    assert (
        np.isclose(noisy.joint_angles, kinematics.joint_lower).any()
        or np.isclose(noisy.joint_angles, kinematics.joint_upper).any()
    )


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_starts_near_the_start_region(arm, trajectories):
    starts = trajectories[arm].spoon_path[:, 0]
    center = ARMS[arm].start_center
    assert np.linalg.norm(starts.mean(axis=0) - center) < 0.025
    assert np.linalg.norm(starts - center, axis=1).max() < 0.2
    assert 0.015 < starts.std(axis=0).mean() < 0.05


@pytest.mark.parametrize("arm", ["sawyer", "jaco"])
def test_transitions_are_consistent(arm, urdf_arms, trajectories):
    result = trajectories[arm]
    np.testing.assert_allclose(result.spoon_path, urdf_arms[arm].spoon_positions(result.joint_angles), atol=1e-12)
    np.testing.assert_array_equal(result.states[:, :, :7], result.joint_angles)
    np.testing.assert_array_equal(result.states[:, :, 7:], result.spoon_path)
    np.testing.assert_array_equal(result.spoon_positions, result.spoon_path[:, 1:])
    states, actions, next_states = result.transitions()
    np.testing.assert_allclose(states[:, :7] + actions, next_states[:, :7], atol=1e-12)
    within = np.arange(N * STEPS) % STEPS != STEPS - 1
    np.testing.assert_array_equal(next_states[within], states[1:][within[:-1]])
    np.testing.assert_array_equal(states[STEPS], result.states[1, 0])


def test_moves_toward_the_targets_without_noise(urdf_arms):
    result = generate_trajectories("sawyer", 20, 2, kinematics=urdf_arms["sawyer"], noise_std=0.0)
    assert GOAL_BOX.contains(result.targets).all()
    final_distance = np.linalg.norm(result.spoon_path[:, -1] - result.targets, axis=1)
    start_distance = np.linalg.norm(result.spoon_path[:, 0] - result.targets, axis=1)
    assert np.median(final_distance) < 0.005
    assert np.all(final_distance < start_distance)


def test_the_arms_visit_different_spoon_positions(trajectories):
    sawyer = trajectories["sawyer"].spoon_positions.reshape(-1, 3)
    jaco = trajectories["jaco"].spoon_positions.reshape(-1, 3)
    standard_error = np.sqrt(sawyer.var(axis=0) / N + jaco.var(axis=0) / N)
    shift = np.abs(sawyer.mean(axis=0) - jaco.mean(axis=0))
    assert np.linalg.norm(sawyer.mean(axis=0) - jaco.mean(axis=0)) > 0.04
    assert (shift > 2 * standard_error).any()


def test_arrays_are_read_only(trajectories):
    result = trajectories["jaco"]
    for array in (result.joint_angles, result.spoon_path, result.states, result.actions, result.spoon_positions):
        with pytest.raises(ValueError, match="read-only"):
            array[0, 0, 0] = 1.0


def test_bad_arguments_name_the_argument(urdf_arms):
    kinematics = urdf_arms["sawyer"]
    cases = [
        ({"arm": "kuka", "n": 3}, "arm"),
        ({"arm": "sawyer", "n": 0}, "n"),
        ({"arm": "sawyer", "n": 2.5}, "n"),
        ({"arm": "sawyer", "n": 3, "n_steps": 0}, "n_steps"),
        ({"arm": "sawyer", "n": 3, "noise_std": -0.1}, "noise_std"),
        ({"arm": "sawyer", "n": 3, "start_std": float("nan")}, "start_std"),
        ({"arm": "sawyer", "n": 3, "noise_smoothing": -1}, "noise_smoothing"),
        ({"arm": "sawyer", "n": 3, "target_box": (0, 1)}, "target_box"),
        ({"arm": "jaco", "n": 3}, "kinematics"),
        ({"arm": "sawyer", "n": 3, "random_state": "seed"}, "random_state"),
    ]
    for arguments, name in cases:
        arguments.setdefault("kinematics", kinematics)
        with pytest.raises(InvalidInputError) as raised:
            generate_trajectories(**arguments)
        assert raised.value.argument == name


def test_trajectory_container_checks_shapes():
    angles = np.zeros((2, 5, 7))
    with pytest.raises(InvalidInputError, match="spoon_path"):
        FeedingTrajectories("jaco", angles, np.zeros((2, 4, 3)), np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match="joint_angles"):
        FeedingTrajectories("jaco", np.zeros((2, 5, 6)), np.zeros((2, 5, 3)), np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match="targets"):
        FeedingTrajectories("jaco", angles, np.zeros((2, 5, 3)), np.zeros((3, 3)))
    with pytest.raises(InvalidInputError, match="arm"):
        FeedingTrajectories("ur5", angles, np.zeros((2, 5, 3)), np.zeros((2, 3)))


def test_white_noise_and_custom_target_box(urdf_arms):
    box = Box.around((0.0, -0.2, 1.1), 0.05)
    result = generate_trajectories(
        "jaco", 5, 0, kinematics=urdf_arms["jaco"], n_steps=4, noise_smoothing=0, target_box=box
    )
    assert result.n_steps == 4
    assert box.contains(result.targets).all()
