"""learner_for: a learner on a domain's problem, with the problem's settings and metric options."""

from __future__ import annotations

import numpy as np

from alignpref.domains.synthetic import SyntheticSettings, synthetic_problem
from alignpref.problems import learner_for

SMALL = SyntheticSettings(n_source=10, n_target_items=8, n_target_queries=6)


def test_the_learner_gets_the_problem_and_its_metric_options():
    problem = synthetic_problem(2, SyntheticSettings(n_source=10, n_target_items=8, n_target_queries=6, rho_beta=3.0))
    learner = learner_for(problem, "rho", n_samples=30, random_state=1, n_moves=4).reset()
    assert learner.n_moves == 4
    assert learner.beta_ == problem.beta
    np.testing.assert_array_equal(learner.candidates_, problem.candidates)
    assert learner.acquisition_.metric.beta == 3.0  # the domain's rho_beta, as a metric option
    assert learner.metric("rho") is learner.acquisition_.metric
    assert learner_for(synthetic_problem(2, SMALL), "mi", n_samples=30).metric("rho").beta == 1.0


def test_the_evaluation_reports_every_metric_of_the_problem_in_its_order():
    problem = synthetic_problem(2, SMALL)
    learner = learner_for(problem, "random", n_samples=30, random_state=1)
    values = learner.evaluate(problem.true_params, (*problem.metrics, "mean_distance"))
    assert list(values) == [*problem.metrics, "mean_distance"]
    assert values["mean_distance"] == float(np.linalg.norm(learner.belief().mean() - problem.true_params))
