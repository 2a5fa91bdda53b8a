"""The assistive feeding domain: a spoon held by a Sawyer (source) or a Jaco (target) arm.

Preferences are asked about Sawyer trajectories and the learned goal ``w`` (where to
put the spoon) is deployed on a wheelchair-mounted Kinova Jaco j2s7s300; the reward is
``R_w(xi) = -sum_t ||spoon_t - w||``. This package provides the robots (real kinematic
models compiled with MuJoCo), the scene constants and random trajectories.
"""

from alignpref.domains.feeding.kinematics import ArmKinematics, IKSolution, load_arm
from alignpref.domains.feeding.models import ModelUnavailableError, robosuite_model_file
from alignpref.domains.feeding.plotting import plot_spoon_paths
from alignpref.domains.feeding.scene import (
    ARM_NAMES,
    ARMS,
    GOAL_BOX,
    JACO,
    MOUTH,
    PRIOR_BOX,
    SAWYER,
    SOURCE_ARM,
    TARGET_ARM,
    TOOL_ORIENTATION,
    ArmSpec,
    BasePose,
    Box,
)
from alignpref.domains.feeding.trajectories import ACTION_DIM, STATE_DIM, FeedingTrajectories, generate_trajectories

__all__ = [
    "ACTION_DIM",
    "ARMS",
    "ARM_NAMES",
    "GOAL_BOX",
    "JACO",
    "MOUTH",
    "PRIOR_BOX",
    "SAWYER",
    "SOURCE_ARM",
    "STATE_DIM",
    "TARGET_ARM",
    "TOOL_ORIENTATION",
    "ArmKinematics",
    "ArmSpec",
    "BasePose",
    "Box",
    "FeedingTrajectories",
    "IKSolution",
    "ModelUnavailableError",
    "generate_trajectories",
    "load_arm",
    "plot_spoon_paths",
    "robosuite_model_file",
]
