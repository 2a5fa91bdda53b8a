"""A stand-in for a learner of weak comparisons and rankings, for the labeling tests only.

Today's :class:`~alignpref.learner.Learner` models choices only, so
:func:`~alignpref.interfaces.session.session_learner` refuses sessions of other feedback. The
labeling side is built against the answer encoding of :mod:`alignpref.response`; its tests run it
with :class:`StandInLearner`, which checks each told answer with the session's response model,
keeps it in ``told_`` (in order), and updates its posterior as a choice of the answer's preferred
item (no update for "about equal"). Its posterior is not the model's: the tests read only what it
was told and which queries it asked.
"""

from __future__ import annotations

from typing import Any

from alignpref.domains.base import Problem
from alignpref.learner import Learner
from alignpref.response import ABOUT_EQUAL, Answer, ResponseModel


class StandInLearner(Learner):
    """A :class:`Learner` whose ``tell`` takes answers of ``feedback`` (see the module docstring)."""

    def __init__(self, *args: Any, feedback: ResponseModel, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.feedback = feedback
        self.told_: list[tuple[tuple[int, ...], Answer]] = []

    def tell(self, query: Any, answer: Any) -> Learner:
        self.feedback.answer_index(query, answer)  # an InvalidInputError for an answer the model does not give
        items = tuple(int(item) for item in query)
        told = tuple(int(item) for item in answer) if isinstance(answer, tuple) else int(answer)
        self.told_.append((items, told))
        preferred = told[0] if isinstance(told, tuple) else told
        if preferred != ABOUT_EQUAL:
            super().tell(query, preferred)
        return self


class StandInLearners:
    """A :data:`~alignpref.interfaces.session.LearnerFactory` of :class:`StandInLearner`; ``built`` keeps each one."""

    def __init__(self) -> None:
        self.built: list[StandInLearner] = []

    def __call__(
        self, problem: Problem, policy: str, feedback: ResponseModel, n_samples: int, learner_seed: int
    ) -> Learner:
        learner = StandInLearner(
            problem.reward,
            problem.source_items,
            prior=problem.prior,
            beta=problem.beta,
            acquisition=policy,
            target=problem.target,
            metric_options=problem.metric_options,
            candidates=problem.candidates,
            n_samples=n_samples,
            random_state=learner_seed,
            feedback=feedback,
        )
        self.built.append(learner)
        return learner
