"""alignpref: active preference-based reward learning that targets the alignment you care about.

The modules follow the paper (Ellis et al., "A Generalized Acquisition
Function for Preference-based Reward Learning"):

- :mod:`alignpref.response`: the Boltzmann human response model, simulated humans, beta calibration;
- :mod:`alignpref.rewards`: reward families ``R_w``;
- :mod:`alignpref.priors` and :mod:`alignpref.posterior`: ``p(w)`` and the SMC posterior ``p(w | D)``;
- :mod:`alignpref.queries`: candidate queries;
- :mod:`alignpref.acquisition`: pi^MI, the generalized pi^f and the baselines;
- :mod:`alignpref.metrics`: alignment metrics f and the target domain;
- :mod:`alignpref.learner`: the ask/tell loop.
"""

from alignpref.errors import AlignprefError, InvalidInputError, StateError
from alignpref.learner import Learner
from alignpref.metrics.target import TargetDomain
from alignpref.posterior import Belief, PreferenceLikelihood, SMCPosterior
from alignpref.priors import BoxPrior, CustomPrior, Prior, UnitSpherePrior
from alignpref.queries import all_queries, candidate_queries, grouped_queries, subsample_queries
from alignpref.response import (
    SimulatedHuman,
    agreement,
    calibrate_beta,
    choice_log_probabilities,
    choice_probabilities,
)
from alignpref.rewards import FunctionReward, GoalDistanceReward, LinearReward, RewardFamily

__version__ = "0.1.0"

__all__ = [
    "AlignprefError",
    "Belief",
    "BoxPrior",
    "CustomPrior",
    "FunctionReward",
    "GoalDistanceReward",
    "InvalidInputError",
    "Learner",
    "LinearReward",
    "PreferenceLikelihood",
    "Prior",
    "RewardFamily",
    "SMCPosterior",
    "SimulatedHuman",
    "StateError",
    "TargetDomain",
    "UnitSpherePrior",
    "agreement",
    "all_queries",
    "calibrate_beta",
    "candidate_queries",
    "choice_log_probabilities",
    "choice_probabilities",
    "grouped_queries",
    "subsample_queries",
]
