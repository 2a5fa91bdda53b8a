"""Forward and inverse kinematics of the spoon held by the Sawyer or the Jaco, with MuJoCo.

:func:`load_arm` compiles an arm's model once per process (see
:mod:`alignpref.domains.feeding.models`) and wraps it in an :class:`ArmKinematics`,
which places the arm's root link at its :class:`~alignpref.domains.feeding.scene.BasePose`
and reports everything in the world frame.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, overload

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from alignpref._validation import as_float_array, positive_int, positive_scalar
from alignpref.domains.feeding.models import SPOON_SITE, ModelUnavailableError, compile_arm_model
from alignpref.domains.feeding.scene import TOOL_ORIENTATION, ArmSpec, BasePose, arm_spec
from alignpref.errors import InvalidInputError

N_JOINTS = 7


@dataclass(frozen=True)
class IKSolution:
    """Result of :meth:`ArmKinematics.solve_ik` for ``n`` targets.

    Attributes:
        joint_angles: (n, 7) best joint angles found, within the joint limits.
        position_error: (n,) distance (m) from the spoon to its target.
        orientation_error: (n,) angle (rad) between the tool frame and its target orientation.
        converged: (n,) whether both errors fell below the tolerances.
    """

    joint_angles: NDArray[np.float64]
    position_error: NDArray[np.float64]
    orientation_error: NDArray[np.float64]
    converged: NDArray[np.bool_]


class ArmKinematics:
    """Spoon kinematics of one arm placed in the world.

    Holds one compiled ``MjModel`` (which may be shared) and its own ``MjData``: an
    instance is not safe to use from several threads at once.

    Attributes:
        arm: the arm's scene constants.
        model: the compiled kinematic model, root link at its world origin.
        base: where the root link sits in the world.
        joint_lower, joint_upper: (7,) joint limits (rad). Joints the model leaves unlimited
            (the Jaco's continuous joints when read from URDF) are kept within one turn either
            way, +-2 pi, the range robosuite's model and the URDF's ``<limit>`` give them.
    """

    def __init__(self, arm: ArmSpec, model: mujoco.MjModel, base: BasePose | None = None) -> None:
        self.arm = arm
        self.model = model
        self.base = arm.base if base is None else base
        self._data = mujoco.MjData(model)
        try:
            joints = [model.joint(name) for name in arm.joint_names]
            self._site = model.site(SPOON_SITE).id
        except KeyError as exc:
            raise ModelUnavailableError(f"the {arm.name} model lacks {exc}") from exc
        if any(model.jnt_type[joint.id] != mujoco.mjtJoint.mjJNT_HINGE for joint in joints):
            raise ModelUnavailableError(f"the {arm.name} arm joints must all be hinges")
        self._qpos = np.array([joint.qposadr[0] for joint in joints])
        self._dofs = np.array([joint.dofadr[0] for joint in joints])
        ids = np.array([joint.id for joint in joints])
        limited = model.jnt_limited[ids].astype(bool)
        self.joint_lower = np.where(limited, model.jnt_range[ids, 0], -2 * np.pi)
        self.joint_upper = np.where(limited, model.jnt_range[ids, 1], 2 * np.pi)
        self._base_rotation = self.base.rotation.as_matrix()
        self._base_position = self.base.position
        self._jacobian_position = np.zeros((3, model.nv))
        self._jacobian_rotation = np.zeros((3, model.nv))

    def with_base(self, base: BasePose) -> ArmKinematics:
        """The same arm (sharing the compiled model) with its root link at ``base``."""
        if not isinstance(base, BasePose):
            raise InvalidInputError("base", f"expected a BasePose, got {type(base).__name__}")
        return ArmKinematics(self.arm, self.model, base)

    def _joint_batch(self, joint_angles: object, name: str) -> tuple[NDArray[np.float64], tuple[int, ...]]:
        array = as_float_array(joint_angles, name)
        if array.ndim == 0 or array.shape[-1] != N_JOINTS:
            raise InvalidInputError(name, f"expected shape (..., {N_JOINTS}), got {array.shape}")
        return array.reshape(-1, N_JOINTS), array.shape[:-1]

    @overload
    def _forward(
        self, joint_angles: NDArray[np.float64], jacobian: Literal[False] = False
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], None]: ...

    @overload
    def _forward(
        self, joint_angles: NDArray[np.float64], jacobian: Literal[True]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...

    def _forward(
        self, joint_angles: NDArray[np.float64], jacobian: bool = False
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
        """Spoon site pose in the root frame for (m, 7) joint angles: (m, 3), (m, 3, 3), (m, 6, 7) Jacobians."""
        model, data = self.model, self._data
        count = joint_angles.shape[0]
        positions = np.empty((count, 3))
        rotations = np.empty((count, 3, 3))
        jacobians = np.empty((count, 6, N_JOINTS)) if jacobian else None
        for index in range(count):
            data.qpos[self._qpos] = joint_angles[index]
            mujoco.mj_kinematics(model, data)
            positions[index] = data.site_xpos[self._site]
            rotations[index] = data.site_xmat[self._site].reshape(3, 3)
            if jacobians is not None:
                mujoco.mj_comPos(model, data)
                mujoco.mj_jacSite(model, data, self._jacobian_position, self._jacobian_rotation, self._site)
                jacobians[index, :3] = self._jacobian_position[:, self._dofs]
                jacobians[index, 3:] = self._jacobian_rotation[:, self._dofs]
        return positions, rotations, jacobians

    def spoon_poses(self, joint_angles: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World spoon positions (..., 3) and tool-frame rotation matrices (..., 3, 3) for joint angles (..., 7)."""
        batch, leading = self._joint_batch(joint_angles, "joint_angles")
        positions, rotations, _ = self._forward(batch)
        world_positions = positions @ self._base_rotation.T + self._base_position
        world_rotations = self._base_rotation @ rotations
        return world_positions.reshape(*leading, 3), world_rotations.reshape(*leading, 3, 3)

    def spoon_positions(self, joint_angles: NDArray[np.float64]) -> NDArray[np.float64]:
        """World spoon positions (..., 3) for joint angles (..., 7)."""
        return self.spoon_poses(joint_angles)[0]

    def clip_to_limits(self, joint_angles: NDArray[np.float64]) -> NDArray[np.float64]:
        """``joint_angles`` (..., 7) clipped into the joint limits."""
        return np.clip(joint_angles, self.joint_lower, self.joint_upper)

    def solve_ik(
        self,
        spoon_positions: NDArray[np.float64],
        seeds: NDArray[np.float64],
        *,
        tool_orientation: NDArray[np.float64] = TOOL_ORIENTATION,
        max_iterations: int = 100,
        damping: float = 0.05,
        max_step: float = 0.2,
        seed_pull: float = 0.1,
        position_tolerance: float = 1e-4,
        orientation_tolerance: float = 1e-3,
    ) -> IKSolution:
        """Joint angles that put the spoon at ``spoon_positions`` with the tool frame at ``tool_orientation``.

        Damped least squares on the 6-D pose error of the spoon site (which is rigidly
        attached to the last arm link), using MuJoCo's site Jacobian, all targets at once.
        The seventh (redundant) degree of freedom is pulled back toward the seed through the
        null space of the pose task, so solutions stay close to their seeds; each step is
        capped and clipped into the joint limits. Unreachable targets get the best pose found.

        Args:
            spoon_positions: (n, 3) world targets for the spoon.
            seeds: (n, 7) or (7,) starting joint angles.
            tool_orientation: (4,) world orientation (w, x, y, z) wanted for the tool frame.
            max_iterations: iteration cap.
            damping: damping (lambda) of the least-squares steps.
            max_step: largest change of any joint in one iteration (rad).
            seed_pull: gain of the null-space pull toward the seed per iteration.
            position_tolerance: convergence threshold on the position error (m).
            orientation_tolerance: convergence threshold on the orientation error (rad).
        """
        targets = as_float_array(spoon_positions, "spoon_positions", ndim=2)
        if targets.shape[1] != 3:
            raise InvalidInputError("spoon_positions", f"expected shape (n, 3), got {targets.shape}")
        seed_array = as_float_array(seeds, "seeds", ndim=(1, 2))
        if seed_array.shape[-1] != N_JOINTS or (seed_array.ndim == 2 and seed_array.shape[0] != targets.shape[0]):
            raise InvalidInputError(
                "seeds", f"expected shape ({N_JOINTS},) or ({targets.shape[0]}, {N_JOINTS}), got {seed_array.shape}"
            )
        orientation = as_float_array(tool_orientation, "tool_orientation", ndim=1)
        if orientation.shape != (4,) or not np.isclose(np.linalg.norm(orientation), 1.0, atol=1e-3):
            raise InvalidInputError("tool_orientation", f"expected a unit quaternion (w, x, y, z), got {orientation}")
        max_iterations = positive_int(max_iterations, "max_iterations")
        damping = positive_scalar(damping, "damping")
        max_step = positive_scalar(max_step, "max_step")
        seed_pull = positive_scalar(seed_pull, "seed_pull")
        position_tolerance = positive_scalar(position_tolerance, "position_tolerance")
        orientation_tolerance = positive_scalar(orientation_tolerance, "orientation_tolerance")

        # Targets in the root frame, where MuJoCo works.
        target_positions = (targets - self._base_position) @ self._base_rotation
        w, x, y, z = orientation
        target_rotation = self._base_rotation.T @ Rotation.from_quat([x, y, z, w]).as_matrix()

        seed_angles = self.clip_to_limits(np.broadcast_to(seed_array, (targets.shape[0], N_JOINTS)))
        joint_angles = seed_angles.copy()
        position_error = np.empty(targets.shape[0])
        orientation_error = np.empty(targets.shape[0])
        active = np.arange(targets.shape[0])
        for iteration in range(max_iterations + 1):
            positions, rotations, jacobians = self._forward(joint_angles[active], jacobian=True)
            errors = np.concatenate(
                [
                    target_positions[active] - positions,
                    Rotation.from_matrix(target_rotation @ rotations.transpose(0, 2, 1)).as_rotvec(),
                ],
                axis=1,
            )
            position_error[active] = np.linalg.norm(errors[:, :3], axis=1)
            orientation_error[active] = np.linalg.norm(errors[:, 3:], axis=1)
            still = (position_error[active] > position_tolerance) | (orientation_error[active] > orientation_tolerance)
            if iteration == max_iterations or not still.any():
                break
            active, errors, jacobians = active[still], errors[still], jacobians[still]
            transposed = jacobians.transpose(0, 2, 1)
            normal = jacobians @ transposed + damping**2 * np.eye(6)
            steps = (transposed @ np.linalg.solve(normal, errors[:, :, None]))[:, :, 0]
            # The last right-singular vector of the 6 x 7 Jacobian spans its null space.
            null_direction = np.linalg.svd(jacobians)[2][:, -1]
            pull = seed_pull * (seed_angles[active] - joint_angles[active])
            steps += null_direction * np.sum(null_direction * pull, axis=1, keepdims=True)
            steps *= max_step / np.maximum(np.abs(steps).max(axis=1, keepdims=True), max_step)
            joint_angles[active] = self.clip_to_limits(joint_angles[active] + steps)
        converged = (position_error <= position_tolerance) & (orientation_error <= orientation_tolerance)
        return IKSolution(joint_angles, position_error, orientation_error, converged)


@functools.cache
def _cached_model(arm: ArmSpec, source: Path | None) -> mujoco.MjModel:
    return compile_arm_model(arm, source)


def load_arm(
    arm: str | ArmSpec, *, model_file: str | Path | None = None, base: BasePose | None = None
) -> ArmKinematics:
    """Kinematics of ``arm`` (``"sawyer"`` or ``"jaco"``), compiled once per process and source.

    Args:
        arm: arm name or spec.
        model_file: ``None`` for the robosuite MJCF (downloaded and cached on first use), or
            a URDF/MJCF file of the same arm (e.g. Assistive Gym's URDF, used by the tests).
        base: root link pose; defaults to the arm's place in the feeding scene.
    """
    spec = arm_spec(arm)
    source = None if model_file is None else Path(model_file).resolve()
    if source is not None and not source.is_file():
        raise InvalidInputError("model_file", f"no file at {source}")
    if base is not None and not isinstance(base, BasePose):
        raise InvalidInputError("base", f"expected a BasePose, got {type(base).__name__}")
    return ArmKinematics(spec, _cached_model(spec, source), base)
