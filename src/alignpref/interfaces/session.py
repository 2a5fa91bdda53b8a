"""Running labeling sessions: create them, show the next query, record answers and undos.

A session's learner is never stored as the source of truth: it is rebuilt from the
stored settings (domain, seeds, policy, number of samples) by deterministic replay
of the answers in force. Replay asks each query again, checks that it is the query
that was shown, and tells the answer, so the rebuilt learner is the one an
uninterrupted session would have. A snapshot of the learner after each answer is
stored as a speed-up: replay starts from the latest snapshot of an answer in force.

A session's response model (``feedback``: :class:`~alignpref.response.Choice`, the default,
:class:`~alignpref.response.WeakComparison` or :class:`~alignpref.response.Ranking`) is one of its
settings. Answers arrive and are stored in the model's encoding (an item, ``ABOUT_EQUAL``, a
ranking) and replay tells each one back as it was stored. The learner is built in one place,
:func:`session_learner`: today's :class:`~alignpref.learner.Learner` takes choices only, so it
refuses a session of another model (the operator form and ``alignpref label`` show its message).
"""

from __future__ import annotations

import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import positive_int
from alignpref.acquisition import canonical_policy_name
from alignpref.domains.base import Problem
from alignpref.domains.registry import load_problem
from alignpref.errors import InvalidInputError, StateError
from alignpref.interfaces.limits import MAX_BUDGET, MAX_NAME_LENGTH, MAX_SAMPLES, MAX_SEED
from alignpref.interfaces.parsing import shown_number, shown_value
from alignpref.interfaces.render import parameter_names
from alignpref.interfaces.store import AnswerRecord, ConflictError, QueryRecord, SessionRecord, SessionState, Store
from alignpref.learner import Learner
from alignpref.problems import learner_for
from alignpref.response import Answer, Choice, FeedbackSpec, ResponseModel, response_model

_MAX_POLICY_LENGTH = 64
_MAX_ATTEMPTS = 20


@dataclass(frozen=True)
class Progress:
    """Where a session stands.

    Attributes:
        session: its settings.
        query: the query waiting for an answer (``None`` once the budget is used up).
        n_answers: answers in force.
        last_answer: the last answer in force, the one an undo would withdraw.
    """

    session: SessionRecord
    query: QueryRecord | None
    n_answers: int
    last_answer: AnswerRecord | None

    @property
    def complete(self) -> bool:
        """Whether the budget is used up."""
        return self.n_answers >= self.session.budget


@dataclass(frozen=True)
class Estimate:
    """The posterior over the reward parameters after the answers in force."""

    names: tuple[str, ...]
    mean: NDArray[np.float64]
    std: NDArray[np.float64]
    n_answers: int


LearnerFactory = Callable[[Problem, str, ResponseModel, int, int], Learner]
"""Builds a session's learner from ``(problem, policy, feedback, n_samples, learner_seed)``."""


def session_learner(
    problem: Problem, policy: str, feedback: ResponseModel, n_samples: int, learner_seed: int
) -> Learner:
    """The learner of a session: the one place where the session's response model meets the learner.

    Its answers are told as stored, in ``feedback``'s encoding (:meth:`Labeling.answer`). Today's
    :class:`~alignpref.learner.Learner` models choices only, so a session of another model is refused.

    Raises:
        InvalidInputError: ``feedback`` is not :class:`~alignpref.response.Choice` (naming ``feedback``).
    """
    if not isinstance(feedback, Choice):
        raise InvalidInputError(
            "feedback",
            f"{feedback.name!r} answers need a learner that models them, and this alignpref's learner models "
            "choices only; use feedback 'choice'",
        )
    return learner_for(problem, policy, n_samples=n_samples, random_state=learner_seed)


@dataclass
class _CachedLearner:
    answer_ids: tuple[int, ...]
    learner: Learner


def check_name(name: str, argument: str = "name") -> str:
    """A session or annotator name: 1 to 200 printable characters, not only blanks."""
    if not isinstance(name, str):
        raise InvalidInputError(argument, f"expected 1 to {MAX_NAME_LENGTH} printable characters, got {name!r}")
    if not name.strip() or len(name) > MAX_NAME_LENGTH or not name.isprintable():
        raise InvalidInputError(
            argument, f"expected 1 to {MAX_NAME_LENGTH} printable characters, got {shown_value(name)}"
        )
    return name.strip()


def bounded_int(value: int, argument: str, minimum: int, maximum: int) -> int:
    """``value`` as an int in ``[minimum, maximum]``, else an error naming ``argument`` and both bounds."""
    number = positive_int(value, argument, minimum=minimum)
    if number > maximum:
        raise InvalidInputError(argument, f"must be at most {maximum}, got {shown_number(number)}")
    return number


class Labeling:
    """Labeling sessions kept in a :class:`~alignpref.interfaces.store.Store`.

    Safe to use from several threads; several processes may share one database.

    Args:
        store: the database.
        allowed_domains: the domains new sessions may use (``None``: any, including ``MODULE:FUNCTION``).
        learners: builds each session's learner (default :func:`session_learner`).
    """

    def __init__(
        self, store: Store, allowed_domains: tuple[str, ...] | None = None, learners: LearnerFactory = session_learner
    ) -> None:
        self.store = store
        self.allowed_domains = allowed_domains
        self.learners = learners
        self._problems: dict[tuple[str, int], Problem] = {}
        self._learners: dict[int, _CachedLearner] = {}
        self._locks: dict[int, threading.Lock] = {}
        self._guard = threading.Lock()

    # ---------------------------------------------------------------- problems
    def problem(self, session: SessionRecord) -> Problem:
        """The session's problem (built once per process)."""
        return self._problem(session.domain, session.problem_seed)

    def _problem(self, domain: str, seed: int) -> Problem:
        key = (domain, seed)
        with self._guard:
            cached = self._problems.get(key)
        if cached is None:
            cached = load_problem(domain, seed)
            with self._guard:
                self._problems[key] = cached
        return cached

    def _session_lock(self, session_id: int) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(session_id, threading.Lock())

    # ---------------------------------------------------------------- sessions
    def create_session(
        self,
        name: str,
        domain: str,
        policy: str,
        budget: int,
        *,
        seed: int = 0,
        learner_seed: int | None = None,
        n_samples: int = 500,
        feedback: FeedbackSpec = "choice",
    ) -> SessionRecord:
        """Check the settings by building the problem and the learner, then store a new session.

        ``feedback``: the response model of its answers (a model, its name or its config).
        """
        name = check_name(name)
        budget = bounded_int(budget, "budget", 1, MAX_BUDGET)
        seed = bounded_int(seed, "seed", 0, MAX_SEED)
        n_samples = bounded_int(n_samples, "n_samples", 2, MAX_SAMPLES)
        learner_seed = (
            secrets.randbits(32) if learner_seed is None else bounded_int(learner_seed, "learner_seed", 0, MAX_SEED)
        )
        if not isinstance(policy, str) or len(policy) > _MAX_POLICY_LENGTH:
            raise InvalidInputError("policy", f"unknown policy {shown_value(str(policy))}")
        policy = canonical_policy_name(policy)
        if self.allowed_domains is not None and domain not in self.allowed_domains:
            raise InvalidInputError(
                "domain", f"unknown domain {shown_value(str(domain))}; choose one of {', '.join(self.allowed_domains)}"
            )
        model = response_model(feedback)
        if self.store.session_by_name(name) is not None:
            raise InvalidInputError("name", f"a session named {name!r} already exists")
        problem = self._problem(domain, seed)
        model.check_k(int(problem.candidates.shape[1]), "feedback")
        learner = self.learners(problem, policy, model, n_samples, learner_seed)
        return self.store.create_session(
            name=name,
            domain=domain,
            policy=policy,
            budget=budget,
            problem_seed=seed,
            learner_seed=learner_seed,
            n_samples=n_samples,
            learner_fingerprint=learner.state_dict()["fingerprint"],
            feedback=model,
        )

    # ----------------------------------------------------------------- queries
    def progress(self, session_id: int) -> Progress:
        """The session's progress; computes and stores the next query first if none is waiting."""
        for _ in range(_MAX_ATTEMPTS):
            state = self.store.state(session_id)
            if state.pending is not None or state.complete:
                return Progress(
                    state.session, state.pending, len(state.answers), state.answers[-1] if state.answers else None
                )
            with self._session_lock(session_id):
                items = self._learner_for(state).ask()
            try:
                self.store.record_query(session_id, state.revision, step=len(state.answers), items=items.tolist())
            except ConflictError:
                continue  # another thread or process changed the session: read it again
        raise StateError(f"session {session_id} kept changing while its next query was computed")

    def answer(self, session_id: int, annotator_id: int, query_id: int, answer: Answer) -> Progress:
        """Record an answer (committed before the next query is computed) and return the new progress.

        ``answer`` is in the encoding of the session's response model: the chosen item (choices), the
        preferred item or ``ABOUT_EQUAL`` (weak comparisons), the items best first (rankings).
        """
        self.store.record_answer(session_id, annotator_id, query_id, answer)
        return self.progress(session_id)

    def undo(self, session_id: int, annotator_id: int, answer_id: int) -> Progress:
        """Withdraw answer ``answer_id`` if it is the session's last and the annotator's; its query is shown again."""
        self.store.record_undo(session_id, annotator_id, answer_id)
        return self.progress(session_id)

    def estimate(self, session_id: int) -> Estimate:
        """Posterior mean and standard deviation of each reward parameter."""
        state = self.store.state(session_id)
        with self._session_lock(session_id):
            belief = self._learner_for(state).belief()
        std = np.sqrt(np.clip(np.diag(belief.covariance()), 0.0, None))
        return Estimate(parameter_names(self.problem(state.session)), belief.mean(), std, len(state.answers))

    # ------------------------------------------------------------------ replay
    def fresh_learner(self, session: SessionRecord) -> Learner:
        """A learner with the session's settings and no answers, checked against the stored fingerprint."""
        learner = self.learners(
            self.problem(session), session.policy, session.response_model, session.n_samples, session.learner_seed
        )
        if learner.state_dict()["fingerprint"] != session.learner_fingerprint:
            raise StateError(
                f"session {session.name!r} was created from other data of domain {session.domain!r} (its code or data "
                "changed since); its answers are kept in the database, but the session cannot continue"
            )
        return learner

    def _learner_for(self, state: SessionState) -> Learner:
        """A learner told exactly the answers in force of ``state`` (call with the session's lock held)."""
        answer_ids = tuple(answer.id for answer in state.answers)
        cached = self._learners.get(state.session.id)
        if cached is not None and answer_ids[: len(cached.answer_ids)] == cached.answer_ids:
            learner, start = cached.learner, len(cached.answer_ids)
        else:
            learner, start = self.fresh_learner(state.session), 0
            snapshot = self.store.latest_snapshot(answer_ids)
            if snapshot is not None:
                index, blob = snapshot
                learner.from_bytes(blob)
                start = index + 1
        new_snapshots = []
        for answer in state.answers[start:]:
            asked = learner.ask()
            if tuple(int(i) for i in asked) != answer.query.items:
                raise StateError(
                    f"replay of session {state.session.name!r} diverged at answer {answer.query.step + 1}: the learner "
                    f"asks {asked.tolist()}, the stored query is {list(answer.query.items)}"
                )
            learner.tell(asked, answer.answer)
            new_snapshots.append((answer.id, learner.to_bytes()))
        self.store.save_snapshots(new_snapshots)
        self._learners[state.session.id] = _CachedLearner(answer_ids, learner)
        return learner
