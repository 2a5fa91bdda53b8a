"""The feeding scene: where the mouth, the arms and the spoon are.

All positions are metres in one world frame, the world frame of Assistive
Gym's feeding environments (z up, the person sits near the origin facing -y),
so that a goal ``w`` means the same point for both arms. The numbers were
measured from Assistive Gym's ``FeedingSawyer-v1`` and ``FeedingJaco-v1``
(the project's ``SCENE.md``); quaternions are ``(w, x, y, z)`` as in MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from alignpref._validation import RandomState, as_float_array, as_generator, positive_int
from alignpref.errors import InvalidInputError


def _frozen(values: object, shape: tuple[int, ...]) -> NDArray[np.float64]:
    array = np.array(values, dtype=np.float64).reshape(shape)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Box:
    """An axis-aligned box ``[low, high]`` in the world frame (shape ``(3,)`` each)."""

    low: NDArray[np.float64]
    high: NDArray[np.float64]

    def __post_init__(self) -> None:
        low = as_float_array(self.low, "low", ndim=1)
        high = as_float_array(self.high, "high", ndim=1)
        if low.shape != (3,) or high.shape != (3,):
            raise InvalidInputError("low", f"a box needs 3-D corners, got shapes {low.shape} and {high.shape}")
        if not (low < high).all():
            raise InvalidInputError("high", f"every entry must exceed low, got low={low} high={high}")
        object.__setattr__(self, "low", _frozen(low, (3,)))
        object.__setattr__(self, "high", _frozen(high, (3,)))

    @classmethod
    def around(cls, center: NDArray[np.float64] | tuple[float, float, float], half_width: float) -> Box:
        """The cube ``center +- half_width``."""
        center_array = as_float_array(center, "center", ndim=1)
        return cls(center_array - half_width, center_array + half_width)

    @property
    def center(self) -> NDArray[np.float64]:
        """Centre of the box, shape ``(3,)``."""
        return (self.low + self.high) / 2

    def sample(self, n: int, random_state: RandomState = None) -> NDArray[np.float64]:
        """``n`` points drawn uniformly in the box, shape ``(n, 3)``."""
        n = positive_int(n, "n")
        return as_generator(random_state).uniform(self.low, self.high, size=(n, 3))

    def contains(self, points: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether each point of ``points`` (shape ``(..., 3)``) lies in the box; shape ``(...)``."""
        array = as_float_array(points, "points")
        if array.ndim == 0 or array.shape[-1] != 3:
            raise InvalidInputError("points", f"expected shape (..., 3), got {array.shape}")
        return cast(NDArray[np.bool_], ((array >= self.low) & (array <= self.high)).all(axis=-1))


@dataclass(frozen=True, eq=False)
class BasePose:
    """Pose of an arm's root link frame in the world: ``position`` (3,), ``quaternion`` (w, x, y, z)."""

    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]

    def __post_init__(self) -> None:
        position = as_float_array(self.position, "position", ndim=1)
        quaternion = as_float_array(self.quaternion, "quaternion", ndim=1)
        if position.shape != (3,):
            raise InvalidInputError("position", f"expected shape (3,), got {position.shape}")
        if quaternion.shape != (4,) or not np.isclose(np.linalg.norm(quaternion), 1.0, atol=1e-3):
            raise InvalidInputError("quaternion", f"expected a unit quaternion (w, x, y, z), got {quaternion}")
        object.__setattr__(self, "position", _frozen(position, (3,)))
        object.__setattr__(self, "quaternion", _frozen(quaternion / np.linalg.norm(quaternion), (4,)))

    @classmethod
    def from_yaw(cls, position: tuple[float, float, float], yaw: float) -> BasePose:
        """A base at ``position`` turned by ``yaw`` radians about the world z axis."""
        return cls(np.asarray(position, dtype=np.float64), np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]))

    @classmethod
    def from_pybullet_inertial(
        cls,
        position: NDArray[np.float64] | list[float],
        orientation_xyzw: NDArray[np.float64] | list[float],
        inertial_origin: NDArray[np.float64] | tuple[float, float, float],
    ) -> BasePose:
        """Root link pose from pybullet's base pose, which is the root link's *inertial* frame.

        ``inertial_origin`` is the ``<inertial><origin xyz>`` of the root link in the URDF
        (its ``rpy`` is zero for both arms here).
        """
        rotation = Rotation.from_quat(as_float_array(orientation_xyzw, "orientation_xyzw", ndim=1))
        offset = rotation.as_matrix() @ as_float_array(inertial_origin, "inertial_origin", ndim=1)
        root = as_float_array(position, "position", ndim=1) - offset
        x, y, z, w = rotation.as_quat()
        return cls(root, np.array([w, x, y, z]))

    @property
    def rotation(self) -> Rotation:
        """The base orientation as a scipy ``Rotation``."""
        w, x, y, z = self.quaternion
        return Rotation.from_quat([x, y, z, w])


@dataclass(frozen=True, eq=False)
class ArmSpec:
    """What the scene needs to know about one arm.

    Attributes:
        name: ``"sawyer"`` or ``"jaco"``.
        joint_names: the 7 arm joints, base to wrist (same names in the URDF and robosuite's MJCF).
        last_link: the last arm link; the spoon is rigidly attached to it.
        spoon_offset: the spoon point (origin of Assistive Gym's spoon body) in ``last_link``'s frame, (3,).
        tool_quaternion: orientation (w, x, y, z) of Assistive Gym's tool link relative to ``last_link``;
            inverse kinematics aims this frame at :data:`TOOL_ORIENTATION`.
        base: pose of the arm's root link frame in the world.
        pybullet_inertial_origin: root link inertial origin (turns pybullet base poses into ``base``).
        start_center: mean spoon position at the start of an episode, (3,).
        ik_seed: joint angles (7,) near a typical start configuration, the inverse kinematics seed.
    """

    name: str
    joint_names: tuple[str, ...]
    last_link: str
    spoon_offset: NDArray[np.float64]
    tool_quaternion: NDArray[np.float64]
    base: BasePose
    pybullet_inertial_origin: NDArray[np.float64]
    start_center: NDArray[np.float64]
    ik_seed: NDArray[np.float64]


MOUTH = _frozen((-0.007, -0.059, 1.178), (3,))
"""Mean mouth position (Assistive Gym's ``target_pos``); per-episode std (0.036, 0.012, 0.055)."""

GOAL_HALF_WIDTH = 0.15
"""Half width (m) of the box around the mouth in which true goals are drawn."""

PRIOR_HALF_WIDTH = 0.3
"""Half width (m) of the box around the mouth that is the prior over goals."""

GOAL_BOX = Box.around(MOUTH, GOAL_HALF_WIDTH)
"""Where true goals ``w`` are drawn: ``MOUTH +- 0.15`` m."""

PRIOR_BOX = Box.around(MOUTH, PRIOR_HALF_WIDTH)
"""Support of the uniform prior over goals: ``MOUTH +- 0.3`` m."""

TOOL_ORIENTATION = _frozen((0.5, 0.5, 0.5, 0.5), (4,))
"""Target world orientation (w, x, y, z) of the tool link at the start of an episode.

Assistive Gym's ``toc_ee_orient_rpy['feeding'] = (pi/2, 0, pi/2)`` for both arms; the
quaternion is the same in (x, y, z, w) order.
"""

_QUARTER_TURN_Z = (np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4))
_HALF_TURN_X = (0.0, 1.0, 0.0, 0.0)

SAWYER = ArmSpec(
    name="sawyer",
    joint_names=tuple(f"right_j{i}" for i in range(7)),
    last_link="right_l6",
    # (0.10, -0.02, 0.12) in right_gripper_base, which sits 0.0245 + 0.025 m along z of
    # right_l6, turned a quarter turn about z (sawyer.urdf's right_hand and right_gripper_base joints).
    spoon_offset=_frozen((0.02, 0.10, 0.1695), (3,)),
    tool_quaternion=_frozen(_QUARTER_TURN_Z, (4,)),
    # Mean of the right_arm_base_link (= root link) position over Assistive Gym's
    # randomized base placement; yaw from the mean offset (0.096, 0.003) of that link
    # from the pybullet base frame, whose origin is (-0.1, 0, 0.07) in the link.
    base=BasePose.from_yaw((-0.886, -0.107, 0.905), float(np.arctan2(0.003, 0.096))),
    pybullet_inertial_origin=_frozen((-0.1, 0.0, 0.07), (3,)),
    start_center=_frozen((-0.156, -0.562, 1.125), (3,)),
    ik_seed=_frozen((-0.83, -0.37, -0.58, 1.01, -0.79, -1.3, -1.91), (7,)),
)

JACO = ArmSpec(
    name="jaco",
    joint_names=tuple(f"j2s7s300_joint_{i}" for i in range(1, 8)),
    last_link="j2s7s300_link_7",
    # (0.10, -0.0225, 0.03) in j2s7s300_end_effector, 0.16 m down z of link_7 and turned
    # half a turn about x (j2s7s300_gym.urdf's joint_end_effector).
    spoon_offset=_frozen((0.10, 0.0225, -0.19), (3,)),
    tool_quaternion=_frozen(_HALF_TURN_X, (4,)),
    # Mounted on the wheelchair, turned -pi/2 about z; the root link's inertial origin is 0.
    base=BasePose.from_yaw((-0.35, -0.30, 0.36), -np.pi / 2),
    pybullet_inertial_origin=_frozen((0.0, 0.0, 0.0), (3,)),
    start_center=_frozen((-0.114, -0.560, 1.124), (3,)),
    ik_seed=_frozen((0.6, 2.3, 0.8, 2.2, -2.8, 1.9, 2.1), (7,)),
)

ARMS: dict[str, ArmSpec] = {SAWYER.name: SAWYER, JACO.name: JACO}
"""The two arms by name."""

ARM_NAMES: tuple[str, ...] = tuple(ARMS)
"""``("sawyer", "jaco")``: the source arm (preferences) and the target arm (deployment)."""

SOURCE_ARM = "sawyer"
TARGET_ARM = "jaco"


def arm_spec(arm: str | ArmSpec, name: str = "arm") -> ArmSpec:
    """Look an arm up by name (case-insensitive); an :class:`ArmSpec` is returned as is."""
    if isinstance(arm, ArmSpec):
        return arm
    if not isinstance(arm, str) or arm.lower() not in ARMS:
        raise InvalidInputError(name, f"unknown arm {arm!r}; expected one of {', '.join(ARM_NAMES)}")
    return ARMS[arm.lower()]
