"""A tiny labeling domain with a robot: four short Sawyer trajectories, shown animated (needs the robosuite models)."""

from __future__ import annotations

import numpy as np

from alignpref.domains.base import Problem, RobotMotion, TrajectoryDisplay
from alignpref.domains.feeding import MOUTH, PRIOR_BOX, load_arm
from alignpref.domains.feeding.trajectories import generate_trajectories
from alignpref.metrics.target import TargetDomain
from alignpref.priors import BoxPrior
from alignpref.queries import all_queries
from alignpref.rewards import GoalDistanceReward

ROBOT = "robot_problems:robot_problem"


def robot_problem(seed: int) -> Problem:
    """Four 3-step Sawyer trajectories toward the goal box; the goal-distance reward of the feeding domain."""
    sawyer = generate_trajectories("sawyer", 4, seed, n_steps=3, kinematics=load_arm("sawyer"))
    spoon = np.asarray(sawyer.spoon_positions)
    return Problem(
        domain="robot",
        seed=seed,
        reward=GoalDistanceReward(),
        prior=BoxPrior(PRIOR_BOX.low, PRIOR_BOX.high),
        source_items=spoon,
        candidates=all_queries(4),
        target=TargetDomain(items=spoon, queries=all_queries(4)),
        beta=10.0,
        true_params=None,
        metrics=("loglikelihood",),
        display=TrajectoryDisplay(
            np.asarray(sawyer.spoon_path),
            {"mouth": np.asarray(MOUTH)},
            motion=RobotMotion("sawyer", np.asarray(sawyer.joint_angles)),
        ),
    )
