"""The feeding experiment's problem: Sawyer source, Jaco target, goal reward, EPIC on Jaco transitions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import alignpref as ap
from alignpref.domains.feeding import GOAL_BOX, PRIOR_BOX
from alignpref.domains.feeding.problem import FeedingSettings, feeding_problem, spoon_reward, true_goals
from alignpref.errors import InvalidInputError
from alignpref.metrics import EPICAlignment, build_metric
from alignpref.problems import learner_for

SMALL = FeedingSettings(n_source=15, n_target=12, n_target_queries=20, n_epic_samples=30)


@pytest.fixture(scope="module")
def problem():
    return feeding_problem(3, SMALL)


def epic_metric(problem) -> EPICAlignment:
    metric = build_metric("epic", problem.reward, problem.target, problem.beta, problem.metric_options["epic"])
    assert isinstance(metric, EPICAlignment)
    return metric


def test_goals_repeat_every_twenty_seeds_and_lie_in_the_goal_box():
    goals = true_goals(FeedingSettings())
    assert goals.shape == (20, 3)
    assert ((goals >= GOAL_BOX.low) & (goals <= GOAL_BOX.high)).all()
    np.testing.assert_array_equal(feeding_problem(3, SMALL).true_params, feeding_problem(23, SMALL).true_params)
    assert not np.array_equal(feeding_problem(3, SMALL).source_items, feeding_problem(23, SMALL).source_items)


def test_problem_shapes_and_calibration(problem):
    assert problem.source_items.shape == (15, 20, 3)
    assert problem.candidates.shape == (105, 2)
    assert problem.target.items.shape == (12, 20, 3)
    assert problem.target.queries.shape == (20, 2)
    assert len(problem.target.transitions) == 12 * 20
    assert isinstance(problem.prior, ap.BoxPrior)
    np.testing.assert_allclose(problem.prior.low, PRIOR_BOX.low)
    rewards = problem.true_item_rewards()
    assert ap.agreement(rewards, problem.candidates, problem.beta) == pytest.approx(0.95, abs=1e-3)


def test_the_sum_of_transition_rewards_is_the_trajectory_reward(problem):
    epic = epic_metric(problem)
    goals = np.array([problem.true_params, problem.true_params + 0.05])
    per_transition = spoon_reward(goals, epic.coverage.next_states).reshape(2, 12, 20).sum(axis=2)
    np.testing.assert_allclose(per_transition, ap.GoalDistanceReward()(goals, problem.target.items), rtol=1e-10)


def test_epic_on_the_target_ranks_a_near_goal_above_a_far_one(problem):
    truth = problem.true_params
    near, far = truth + np.array([0.01, 0, 0]), truth + np.array([0.25, -0.2, 0.2])
    values = epic_metric(problem).evaluate(np.array([truth, near, far]), truth)
    assert values[0] == pytest.approx(0.0, abs=1e-7)
    assert values[0] > values[1] > values[2]


def test_the_epic_discount_setting_reaches_the_learners_epic_metric():
    problem = feeding_problem(3, dataclasses.replace(SMALL, epic_discount=0.5))
    learner = learner_for(problem, "epic", n_samples=20, random_state=0).reset()
    assert learner.acquisition_.metric.discount == 0.5
    assert learner.metric("epic") is learner.acquisition_.metric  # one EPIC metric for the policy and the reports
    assert learner_for(feeding_problem(3, SMALL), "mi", n_samples=20).metric("epic").discount == SMALL.epic_discount


def test_settings_are_checked():
    with pytest.raises(InvalidInputError, match="n_source"):
        FeedingSettings(n_source=1)
    with pytest.raises(InvalidInputError, match="epic_discount"):
        FeedingSettings(epic_discount=1.5)


@pytest.mark.parametrize(("feedback", "k"), [("weak", 2), ("ranking", 3)])
def test_the_feedback_settings_make_the_problem_of_their_response_model(feedback, k):
    settings = FeedingSettings(n_source=10, n_target=10, n_target_queries=8, feedback=feedback, k=k)
    problem = feeding_problem(4, settings)
    default = feeding_problem(4, FeedingSettings(n_source=10, n_target=10, n_target_queries=8))
    assert problem.feedback == (ap.WeakComparison(1.0) if feedback == "weak" else ap.Ranking())
    assert problem.candidates.shape == (45, k)  # as many k-subsets as there are pairs (45 of 10 paths)
    assert problem.target.queries.shape == (8, k)
    np.testing.assert_array_equal(problem.source_items, default.source_items)  # the same Sawyer paths
    rewards = problem.true_item_rewards()
    assert ap.agreement(rewards, problem.candidates, problem.beta, feedback=problem.feedback) == pytest.approx(
        settings.agreement, abs=1e-3
    )
