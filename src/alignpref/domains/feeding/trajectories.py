"""Random spoon trajectories of the Sawyer (source) and the Jaco (target).

Each trajectory mimics the start of an Assistive Gym feeding episode and then
moves the arm in joint space toward a random point near the mouth:

1. A spoon start point is drawn around the arm's measured start
   (``ArmSpec.start_center + N(0, start_std^2 I)``), and inverse kinematics finds
   the joint angles ``q_0`` that put the spoon there with the tool frame at
   :data:`~alignpref.domains.feeding.scene.TOOL_ORIENTATION`, as Assistive Gym's reset does.
2. A target spoon point is drawn uniformly in ``target_box`` (by default the goal box,
   mouth +- 0.15 m), and inverse kinematics from ``q_0`` gives ``q_goal`` (the closest
   pose it can reach when the target is out of reach).
3. The joint angles follow the straight joint-space line from ``q_0`` to ``q_goal`` in
   ``n_steps`` equal steps plus smooth noise: white Gaussian noise per joint, smoothed
   along time with a Gaussian kernel of ``noise_smoothing`` steps, rescaled to standard
   deviation ``noise_std`` (rad) and shifted to be zero at the start; the result is
   clipped into the joint limits.

The two arms reach the same targets along different spoon paths and from different
start poses, so they visit different distributions of spoon positions: the shift
between the source and target domains.

State = (7 joint angles, 3-D spoon position), action = change of joint angles, so a
trajectory of ``T`` steps gives ``T`` transitions ``(s_t, a_t, s_{t+1})``.
"""

from __future__ import annotations

import functools
import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d

from alignpref._validation import RandomState, as_float_array, as_generator, positive_int
from alignpref.domains.feeding.kinematics import N_JOINTS, ArmKinematics, load_arm
from alignpref.domains.feeding.scene import GOAL_BOX, Box, arm_spec
from alignpref.errors import InvalidInputError

STATE_DIM = N_JOINTS + 3
"""State = 7 joint angles followed by the 3-D spoon position."""

ACTION_DIM = N_JOINTS
"""Action = change of the 7 joint angles."""


def _read_only(array: NDArray[np.float64]) -> NDArray[np.float64]:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class FeedingTrajectories:
    """``n`` trajectories of ``T`` steps of one arm; arrays are read-only.

    Attributes:
        arm: ``"sawyer"`` or ``"jaco"``.
        joint_angles: (n, T+1, 7) joint angles at steps 0..T (rad).
        spoon_path: (n, T+1, 3) world spoon positions at steps 0..T (m).
        targets: (n, 3) the random spoon targets the arm moved toward (m).
    """

    arm: str
    joint_angles: NDArray[np.float64]
    spoon_path: NDArray[np.float64]
    targets: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "arm", arm_spec(self.arm).name)
        joint_angles = as_float_array(self.joint_angles, "joint_angles", ndim=3)
        n, steps_plus_one, joints = joint_angles.shape
        if n < 1 or steps_plus_one < 2 or joints != N_JOINTS:
            raise InvalidInputError(
                "joint_angles", f"expected shape (n >= 1, T+1 >= 2, {N_JOINTS}), got {joint_angles.shape}"
            )
        spoon_path = as_float_array(self.spoon_path, "spoon_path", ndim=3)
        if spoon_path.shape != (n, steps_plus_one, 3):
            raise InvalidInputError("spoon_path", f"expected shape ({n}, {steps_plus_one}, 3), got {spoon_path.shape}")
        targets = as_float_array(self.targets, "targets", ndim=2)
        if targets.shape != (n, 3):
            raise InvalidInputError("targets", f"expected shape ({n}, 3), got {targets.shape}")
        for name, array in (("joint_angles", joint_angles), ("spoon_path", spoon_path), ("targets", targets)):
            object.__setattr__(self, name, _read_only(array.copy()))

    @property
    def n_trajectories(self) -> int:
        """Number of trajectories ``n``."""
        return int(self.joint_angles.shape[0])

    @property
    def n_steps(self) -> int:
        """Steps per trajectory ``T``."""
        return int(self.joint_angles.shape[1]) - 1

    @functools.cached_property
    def spoon_positions(self) -> NDArray[np.float64]:
        """(n, T, 3) spoon position after each step (steps 1..T): what ``R_w = -sum_t ||spoon_t - w||`` sums over."""
        return _read_only(self.spoon_path[:, 1:].copy())

    @functools.cached_property
    def states(self) -> NDArray[np.float64]:
        """(n, T+1, 10) states: joint angles then spoon position."""
        return _read_only(np.concatenate([self.joint_angles, self.spoon_path], axis=2))

    @functools.cached_property
    def actions(self) -> NDArray[np.float64]:
        """(n, T, 7) actions: the joint-angle change of each step."""
        return _read_only(np.diff(self.joint_angles, axis=1))

    def transitions(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """All transitions flattened, row ``i * T + t`` = step ``t`` of trajectory ``i``.

        Returns:
            states (n*T, 10), actions (n*T, 7), next_states (n*T, 10).
        """
        count = self.n_trajectories * self.n_steps
        return (
            self.states[:, :-1].reshape(count, STATE_DIM),
            self.actions.reshape(count, ACTION_DIM),
            self.states[:, 1:].reshape(count, STATE_DIM),
        )


def _nonnegative(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(float(value)) or value < 0:
        raise InvalidInputError(name, f"expected a finite number >= 0, got {value!r}")
    return float(value)


def _smooth_noise(white: NDArray[np.float64], smoothing: float) -> NDArray[np.float64]:
    """White noise (n, T+1, 7) smoothed along time, unit marginal std, zero at step 0."""
    if smoothing > 0:
        impulse = np.zeros(2 * int(np.ceil(4 * smoothing)) + 1)
        impulse[impulse.size // 2] = 1.0
        gain = np.sqrt(np.sum(gaussian_filter1d(impulse, smoothing) ** 2))
        white = gaussian_filter1d(white, smoothing, axis=1, mode="nearest") / gain
    return white - white[:, :1]


def generate_trajectories(
    arm: str,
    n: int,
    random_state: RandomState = None,
    *,
    n_steps: int = 20,
    start_std: float = 0.03,
    target_box: Box = GOAL_BOX,
    noise_std: float = 0.05,
    noise_smoothing: float = 3.0,
    kinematics: ArmKinematics | None = None,
) -> FeedingTrajectories:
    """``n`` random feeding trajectories of ``arm``, deterministic given ``random_state``.

    See the module docstring for the generator.

    Args:
        arm: ``"sawyer"`` (source) or ``"jaco"`` (target).
        n: number of trajectories.
        random_state: seed, ``SeedSequence`` or ``numpy.random.Generator``.
        n_steps: steps ``T`` per trajectory.
        start_std: standard deviation (m, per axis) of the spoon start around the arm's start centre.
        target_box: box in which the spoon targets are drawn uniformly.
        noise_std: standard deviation (rad) of the smooth joint-space noise.
        noise_smoothing: width (steps) of the Gaussian kernel smoothing the noise; 0 for white noise.
        kinematics: the arm's kinematics; default :func:`load_arm` ``(arm)`` (robosuite model).

    Returns:
        :class:`FeedingTrajectories` with joint angles (n, T+1, 7), spoon path (n, T+1, 3),
        spoon positions (n, T, 3), states (n, T+1, 10) and actions (n, T, 7).
    """
    spec = arm_spec(arm)
    n = positive_int(n, "n")
    n_steps = positive_int(n_steps, "n_steps")
    start_std = _nonnegative(start_std, "start_std")
    noise_std = _nonnegative(noise_std, "noise_std")
    noise_smoothing = _nonnegative(noise_smoothing, "noise_smoothing")
    if not isinstance(target_box, Box):
        raise InvalidInputError("target_box", f"expected a Box, got {type(target_box).__name__}")
    if kinematics is None:
        kinematics = load_arm(spec)
    elif not isinstance(kinematics, ArmKinematics) or kinematics.arm is not spec:
        raise InvalidInputError("kinematics", f"expected the ArmKinematics of the {spec.name} arm, got {kinematics!r}")
    rng = as_generator(random_state)

    starts = spec.start_center + start_std * rng.standard_normal((n, 3))
    targets = rng.uniform(target_box.low, target_box.high, size=(n, 3))
    white = rng.standard_normal((n, n_steps + 1, N_JOINTS))

    start_angles = kinematics.solve_ik(starts, spec.ik_seed).joint_angles
    goal_angles = kinematics.solve_ik(targets, start_angles).joint_angles
    progress = np.linspace(0.0, 1.0, n_steps + 1)[None, :, None]
    nominal = start_angles[:, None] + progress * (goal_angles - start_angles)[:, None]
    joint_angles = kinematics.clip_to_limits(nominal + noise_std * _smooth_noise(white, noise_smoothing))
    return FeedingTrajectories(spec.name, joint_angles, kinematics.spoon_positions(joint_angles), targets)
