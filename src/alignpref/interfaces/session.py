"""Running labeling sessions, one way for all: a pool of queries the learner keeps full, each given to annotators.

A session of one query at a time is the smallest pool: 1 query, 1 label each (as Argilla's task
distribution treats one annotator as an overlap of 1). Every session:

- gives an annotator who opens the page their live assignment, else an assignment of the oldest pool
  query that still wants labels, that they have not labelled and that fewer people hold than the labels
  it still wants (so with ``redundancy`` 1 no query is with two people at once); else they wait (the page
  asks again) while the learner chooses the next query;
- takes an answer in one short transaction (the label, and the annotator's next assignment from the
  pool, decided under the session's write lock); an assignment lapses after ``assignment_timeout``
  seconds, and an answer to a lapsed assignment is still taken while its query wants a label the
  annotator has not given;
- keeps the learner off the requests: after each write, the session's learner is brought up to date
  and the pool topped up (:meth:`Labeling.catch_up`), in the request's thread for a library user and the
  terminal, in a background worker for ``alignpref serve`` (a child process of the server,
  :class:`~alignpref.interfaces.worker.LearnerProcess`, so the requests never wait on its GIL),
  one at a time per session across threads and processes (:meth:`Store.learner_lock`). A top-up fills
  the pool's free places at once (at most :data:`MAX_TOP_UP_BATCH`): the last ``m`` of
  ``Learner.ask(P + m)``, chosen together given the ``P`` pending ones and the log it read, stored in one
  write; it records that log's revision, so replay asks the same batch at the same place whatever
  answers arrived meanwhile.

A session's learner is never stored as the source of truth: it is rebuilt from the stored settings
(domain, seeds, policy, number of samples, response model) by replay of the session's log, its top-ups
and answers in force in log order (:func:`~alignpref.interfaces.store.replay_steps`): a batch of top-ups
is asked again and checked against the stored queries, an answer is told as stored. So a restarted server, even
with every snapshot deleted, reaches the same posterior and the same pending pool. A snapshot of the
learner after each answer is the speed-up; an unreadable or inconsistent one is skipped (and removed),
the learner replayed from the answers, and the operator's page says so (:meth:`Labeling.notices`).

Undo withdraws the annotator's own last answer while it is the session's last answer in force; the
top-ups chosen given it go with it, and the annotator gets its query again.

A session's response model (``feedback``: :class:`~alignpref.response.Choice`, the default,
:class:`~alignpref.response.WeakComparison` or :class:`~alignpref.response.Ranking`) is one of its
settings; answers are stored and told in its encoding, and the learner is built in one place,
:func:`session_learner`.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import hmac
import logging
import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from alignpref._validation import positive_int
from alignpref.acquisition import canonical_policy_name
from alignpref.domains.answers import query_score_answers
from alignpref.domains.base import Problem
from alignpref.domains.registry import load_problem
from alignpref.errors import AlignprefError, InvalidInputError, StateError
from alignpref.interfaces.limits import (
    MAX_ASSIGNMENT_TIMEOUT,
    MAX_BUDGET,
    MAX_NAME_LENGTH,
    MAX_POOL_SIZE,
    MAX_REDUNDANCY,
    MAX_SAMPLES,
    MAX_SEED,
    MIN_ASSIGNMENT_TIMEOUT,
)
from alignpref.interfaces.parsing import shown_number, shown_value
from alignpref.interfaces.render import parameter_names
from alignpref.interfaces.store import (
    DEFAULT_ASSIGNMENT_TIMEOUT,
    AnnotatorRecord,
    AnswerLogRow,
    AnswerRecord,
    Assignment,
    LearnerLog,
    LogState,
    PoolQueryRecord,
    QueryRecord,
    SessionRecord,
    SessionSummary,
    Store,
    replay_steps,
)
from alignpref.interfaces.tokens import (
    is_operator_session,
    is_operator_token,
    new_token,
    start_operator_session,
    token_hash,
)
from alignpref.io.export import EXPORT_FORMATS
from alignpref.learner import Learner
from alignpref.posterior import DEFAULT_N_SAMPLES
from alignpref.posterior.registry import posterior_spec
from alignpref.problems import learner_for
from alignpref.response import Answer, FeedbackSpec, ResponseModel, response_model

if TYPE_CHECKING:
    from alignpref.interfaces.worker import LearnerProcess, LearnerWorker

_MAX_POLICY_LENGTH = 64
_MAX_TOP_UPS_PER_CATCH_UP = 1000
MAX_TOP_UP_BATCH = 8
"""Most queries one top-up adds (one write; the first of them show once all are chosen)."""
_logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Progress:
    """Where a session stands for one annotator.

    Attributes:
        session: its settings.
        query: the annotator's assignment (``None`` once the budget is used up, or while they wait).
        n_answers: answers in force.
        last_answer: the session's last answer in force, the one an undo could withdraw.
        waiting: no query is free for the annotator now (the learner is choosing one, or every pooled
            query is held by others or labelled by them); the page asks again shortly.
        complete: the budget is used up.
        annotator_id: whose progress it is.
    """

    session: SessionRecord
    query: QueryRecord | None
    n_answers: int
    last_answer: AnswerRecord | None
    waiting: bool = False
    complete: bool = False
    annotator_id: int | None = None

    @property
    def can_undo(self) -> bool:
        """Whether the annotator may undo: the session's last answer in force is theirs."""
        return self.last_answer is not None and self.last_answer.annotator_id == self.annotator_id


@dataclass(frozen=True)
class Estimate:
    """The posterior over the reward parameters after the answers in force."""

    names: tuple[str, ...]
    mean: NDArray[np.float64]
    std: NDArray[np.float64]
    n_answers: int


def session_learner(
    problem: Problem, policy: str, feedback: ResponseModel, n_samples: int, learner_seed: int, posterior: str = "smc"
) -> Learner:
    """The learner of a session: the one place where the session's response model meets the learner.

    It is :func:`~alignpref.problems.learner_for` on ``problem`` with its response model replaced by
    ``feedback`` (whatever model the domain built the problem with), so its posterior, its acquisition
    and its ``tell`` follow ``feedback``; answers are told as stored, in ``feedback``'s encoding
    (:meth:`Labeling.answer`). Its beta is ``problem.beta`` unchanged, calibrated for the problem's own
    model: the built-in domains' labeling problems are of choices between pairs, so their weak and
    ranking sessions use the beta calibrated for choices (nothing is recalibrated for ``feedback``).
    ``posterior`` is a name of :data:`~alignpref.posterior.registry.POSTERIORS`, with the prior it takes
    for the problem's (:func:`~alignpref.problems.learner_for`). A problem's :attr:`~Problem.warm_start`
    labels are told first, as labels answer (:func:`~alignpref.domains.answers.query_score_answers` under
    ``feedback``): every learner of the session starts from them, so a replay is exact.

    Raises:
        InvalidInputError: ``feedback`` does not answer the problem's candidate queries or its target
            queries (weak comparisons of threes, rankings of more than four items), naming ``feedback``;
            ``posterior`` is no posterior's name, or the posterior cannot learn the problem's reward or
            prior, naming ``posterior``.
    """
    check_feedback(problem, feedback)
    try:
        learner = learner_for(
            dataclasses.replace(problem, feedback=feedback),
            policy,
            n_samples=n_samples,
            random_state=learner_seed,
            posterior=posterior,
        )
        learner.reset()  # the posterior checks the reward family and the prior here
    except InvalidInputError as error:
        if error.argument not in ("reward", "prior"):
            raise
        message = f"{posterior!r} cannot learn domain {problem.domain!r} ({error})"
        raise InvalidInputError("posterior", message) from None
    if problem.warm_start is not None:
        queries, scores = problem.warm_start
        for query, index in zip(queries, query_score_answers(scores, feedback), strict=True):
            learner.tell_index(query, int(index))
    return learner


def check_feedback(problem: Problem, feedback: ResponseModel) -> None:
    """Refuse, naming ``feedback``, a response model that cannot answer the queries of ``problem``.

    The queries are the candidates ``(N, k)`` a person is asked and the target's ``(n_queries, k)``
    query set of f^LL (when it has one), which the pi^f policies answer under the same model.
    """
    query_sets = [("asks queries", problem.candidates)]
    if problem.target.queries is not None:
        query_sets.append(("measures f^LL on target queries", problem.target.queries))
    for what, queries in query_sets:
        k = int(np.shape(queries)[1])
        try:
            feedback.check_k(k, "feedback")
        except InvalidInputError as error:
            reason = str(error).removeprefix("feedback: ")
            raise InvalidInputError("feedback", f"domain {problem.domain!r} {what} of {k} items: {reason}") from None


def top_up_queries(learner: Learner, n: int) -> list[tuple[int, ...]]:
    """The ``n`` queries a top-up adds to ``learner``'s ``P`` pending ones: the last ``n`` of ``ask(P + n)``,
    chosen together (greedily, one after the other) given the ``P``."""
    return [tuple(int(i) for i in query) for query in learner.ask(len(learner.pending_) + n)[-n:]]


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


@dataclass
class _Learned:
    """A session's learner as of a log: the events it was told or asked, in log order."""

    event_keys: tuple[tuple[str, int], ...]
    learner: Learner


def _utc_now() -> datetime:
    return datetime.now(UTC)


NewQueryHook = Callable[[SessionRecord, tuple[int, ...]], None]
"""Called with a session and the items of each query the learner adds to its pool (to draw it ahead, say)."""


class Labeling:
    """Labeling sessions kept in a :class:`~alignpref.interfaces.store.Store`: the one door of both front ends.

    Every check of who may see or change what is made here: the routes and the terminal only call it.
    Safe to use from several threads; several processes may share one database.

    Args:
        store: the database.
        allowed_domains: the domains new sessions may use (``None``: any, including ``MODULE:FUNCTION``).
        clock: the time now (timezone-aware), for the assignments (tests pass their own).
        background: update the learners in a background worker instead of in the caller's thread after
            each write (``False``, the default: a library user, the tests, the terminal): ``True`` or
            ``"process"`` in a child process (``alignpref serve``:
            :class:`~alignpref.interfaces.worker.LearnerProcess`), ``"thread"`` in a thread of this process
            (:class:`~alignpref.interfaces.worker.LearnerWorker`).
        on_new_query: called with each query the learner adds to a pool.
    """

    def __init__(
        self,
        store: Store,
        allowed_domains: tuple[str, ...] | None = None,
        clock: Callable[[], datetime] | None = None,
        *,
        background: bool | Literal["thread", "process"] = False,
        on_new_query: NewQueryHook | None = None,
    ) -> None:
        self.store = store
        self.allowed_domains = allowed_domains
        self.clock = clock or _utc_now
        self.on_new_query = on_new_query
        self._problems: dict[tuple[str, int], Problem] = {}
        self._learned: dict[int, _Learned] = {}
        self._notices: dict[int, list[str]] = {}
        self._locks: dict[int, threading.Lock] = {}
        self._guard = threading.Lock()
        from alignpref.interfaces.worker import LearnerProcess, LearnerWorker  # it imports this module

        self.worker: LearnerWorker | LearnerProcess | None = None
        if background == "thread":
            self.worker = LearnerWorker(self)
        elif background:
            self.worker = LearnerProcess(store.url, self._tell_new_query_of)
        if self.worker is not None:
            self.worker.start()

    def close(self) -> None:
        """Stop the background worker, if any (its current step ends first)."""
        if self.worker is not None:
            self.worker.stop()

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
        n_samples: int = DEFAULT_N_SAMPLES,
        feedback: FeedbackSpec = "choice",
        pool_size: int = 1,
        redundancy: int = 1,
        assignment_timeout: int = DEFAULT_ASSIGNMENT_TIMEOUT,
        posterior: str = "smc",
    ) -> SessionRecord:
        """Check the settings by building the problem and the learner, then store a new session.

        ``feedback``: the response model of its answers (a model, its name or its config). ``pool_size``:
        most pending queries out at once (at most the problem's candidate queries); ``redundancy``: labels
        wanted per query from distinct annotators; ``assignment_timeout``: seconds before an unanswered
        assignment lapses. Both at 1 (the defaults): one query at a time, as before crowd sessions.
        ``posterior``: the learner's posterior, a name of :data:`~alignpref.posterior.registry.POSTERIORS`
        (stored with the session, so that its log always replays under the same posterior).
        """
        name = check_name(name)
        budget = bounded_int(budget, "budget", 1, MAX_BUDGET)
        pool_size = bounded_int(pool_size, "pool_size", 1, MAX_POOL_SIZE)
        redundancy = bounded_int(redundancy, "redundancy", 1, MAX_REDUNDANCY)
        assignment_timeout = bounded_int(
            assignment_timeout, "assignment_timeout", MIN_ASSIGNMENT_TIMEOUT, MAX_ASSIGNMENT_TIMEOUT
        )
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
        if self.store.sessions.by_name(name) is not None:
            raise InvalidInputError("name", f"a session named {name!r} already exists")
        problem = self._problem(domain, seed)
        posterior = self._posterior_name(posterior)
        learner = session_learner(problem, policy, model, n_samples, learner_seed, posterior)
        n_candidates = int(np.shape(problem.candidates)[0])
        if pool_size > n_candidates:
            raise InvalidInputError(
                "pool_size", f"must be at most the {n_candidates} candidate queries of the domain, got {pool_size}"
            )
        return self.store.sessions.create(
            name=name,
            domain=domain,
            policy=policy,
            budget=budget,
            problem_seed=seed,
            learner_seed=learner_seed,
            n_samples=n_samples,
            learner_fingerprint=learner.fingerprint(session_context(problem, model)),
            feedback=model,
            pool_size=pool_size,
            redundancy=redundancy,
            assignment_timeout=assignment_timeout,
            posterior=posterior,
        )

    @staticmethod
    def _posterior_name(posterior: str) -> str:
        """The canonical name of ``posterior`` (a name or alias of the registry); else an error naming ``posterior``."""
        if not isinstance(posterior, str) or len(posterior) > _MAX_POLICY_LENGTH:
            raise InvalidInputError("posterior", f"unknown posterior {shown_value(str(posterior))}")
        return posterior_spec(posterior).name

    def session(self, session_id: int) -> SessionRecord | None:
        """The session with this id, if any."""
        return self.store.sessions.get(session_id)

    def session_by_name(self, name: str) -> SessionRecord | None:
        """The session with this name, if any."""
        return self.store.sessions.by_name(name)

    def _session(self, session_id: int) -> SessionRecord:
        found = self.store.sessions.get(session_id)
        if found is None:
            raise InvalidInputError("session", f"no session with id {session_id}")
        return found

    def summaries(self) -> list[SessionSummary]:
        """Every session with its progress, newest first (the operator's list)."""
        return self.store.sessions.summaries()

    def state(self, session_id: int) -> LogState:
        """The session's log, pool and assignments, read in one snapshot (the operator's page)."""
        return self.store.log.state(session_id)

    def export(self, session_id: int, format: str) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        """``(rows, tie rows)`` of the session's answers in force, in ``format`` (one of
        :data:`alignpref.io.export.EXPORT_FORMATS`), with their provenance (:mod:`alignpref.interfaces.exports`)."""
        from alignpref.interfaces.exports import session_export

        if format not in EXPORT_FORMATS:
            raise InvalidInputError("format", f"must be one of {', '.join(EXPORT_FORMATS)}, got {shown_value(format)}")
        return session_export(self, self._session(session_id), format)

    def answer_log(self, session_id: int) -> list[AnswerLogRow]:
        """Every answer of the session, undone ones included (the operator's table and the exports)."""
        return self.store.log.answer_log(session_id)

    # -------------------------------------------------------------- annotators
    def add_annotator(self, session_id: int, name: str, *, link: bool = True) -> tuple[AnnotatorRecord, str | None]:
        """Add a person to a session: their record and the token of their link (``None`` without one: the terminal).

        The token is stored only as its hash, so it can be shown once.
        """
        name = check_name(name, "annotator")
        token = new_token() if link else None
        record = self.store.sessions.add_annotator(
            self._session(session_id).id, name, None if token is None else token_hash(token)
        )
        return record, token

    def annotator(self, session_id: int, name: str) -> AnnotatorRecord:
        """The session's annotator of this name (a terminal annotator, without a link), added if new."""
        name = check_name(name, "annotator")
        found = self.store.sessions.annotator_by_name(session_id, name)
        return found if found is not None else self.add_annotator(session_id, name, link=False)[0]

    def annotators(self, session_id: int) -> list[AnnotatorRecord]:
        """The session's annotators, in the order added."""
        return self.store.sessions.annotators_of(session_id)

    def annotator_for_token(self, token: str) -> tuple[AnnotatorRecord, SessionRecord] | None:
        """The annotator whose link carries ``token``, with their session; ``None`` for any other token."""
        digest = token_hash(token)
        found = self.store.sessions.annotator_by_token_hash(digest)
        if found is None or found[0].token_hash is None or not hmac.compare_digest(found[0].token_hash, digest):
            return None
        return found

    def shown_query(self, annotator: AnnotatorRecord, query_id: int) -> QueryRecord | None:
        """The shown query ``query_id`` if it belongs to the annotator's session, else ``None`` (never another's)."""
        query = self.store.log.shown_query(query_id)
        return query if query is not None and query.session_id == annotator.session_id else None

    # ---------------------------------------------------------------- operator
    def operator_login(self, token: str, lifetime: timedelta) -> str | None:
        """A new operator login's id for the operator token ``token`` (``None``: not the token)."""
        return start_operator_session(self.store, lifetime) if is_operator_token(self.store, token) else None

    def is_operator(self, login_id: str) -> bool:
        """Whether ``login_id`` (the cookie's) is an operator login that has not expired or been revoked."""
        return is_operator_session(self.store, login_id)

    def operator_logout(self, login_id: str) -> None:
        """End the operator login ``login_id``."""
        if login_id:
            self.store.logins.revoke_operator_session(token_hash(login_id))

    # ----------------------------------------------------------------- queries
    def progress_for(self, session_id: int, annotator_id: int) -> Progress:
        """The session as ``annotator_id`` sees it: their assignment (given now if need be), or why there is none."""
        outcome = self.store.log.assign(session_id, annotator_id, self.clock())
        if outcome.status == "wait" and self._caught_up(session_id):
            outcome = self.store.log.assign(session_id, annotator_id, self.clock())
        return self._progress(outcome, annotator_id)

    def answer(self, session_id: int, annotator_id: int, query_id: int, answer: Answer) -> Progress:
        """Record an answer to the annotator's assignment ``query_id``; their next query, decided in the same write.

        ``answer`` is in the encoding of the session's response model: the chosen item (choices), the
        preferred item or ``ABOUT_EQUAL`` (weak comparisons), the items best first (rankings).

        Raises:
            StaleQueryError: the answer is not taken (see :meth:`LogRepository.record_answer`).
            InvalidInputError: the answer is not one of the session's model to the query.
        """
        recorded = self.store.log.record_answer(session_id, annotator_id, query_id, answer, self.clock())
        outcome = recorded.next
        if self._caught_up(session_id) and outcome.status == "wait":
            outcome = self.store.log.assign(session_id, annotator_id, self.clock())
        return self._progress(outcome, annotator_id)

    def undo(self, session_id: int, annotator_id: int, answer_id: int) -> Progress:
        """Withdraw answer ``answer_id`` if it is the session's last and the annotator's; its query is given again."""
        outcome = self.store.log.record_undo(session_id, annotator_id, answer_id, self.clock())
        self._caught_up(session_id)
        return self._progress(outcome, annotator_id)

    def _progress(self, outcome: Assignment, annotator_id: int) -> Progress:
        state = outcome.state
        return Progress(
            state.session,
            outcome.query,
            state.n_answers,
            state.last_answer,
            waiting=outcome.status == "wait",
            complete=outcome.status == "complete" or state.complete,
            annotator_id=annotator_id,
        )

    def _caught_up(self, session_id: int) -> bool:
        """After a write: update the learner here (without a worker), or tell the worker; whether it was done here."""
        if self.worker is not None:
            self.worker.notify(session_id)
            return False
        return self.catch_up(session_id)

    # ----------------------------------------------------------------- learner
    def catch_up(self, session_id: int, *, block: bool = True, keep_lock: bool = False) -> bool:
        """Bring the session's learner up to date with its log and top its pool up; whether this call did it.

        One caller at a time per session: another thread of this process waits (or, with ``block`` false,
        returns ``False`` at once), another process holding it makes this return ``False``. Each top-up is
        chosen given the log just read and stored with that log's revision; if the log changed in a way
        that forbids it (another top-up, an undo), the learner is rebuilt and asked again. With
        ``keep_lock`` the learner lock stays with this process afterwards (:meth:`Store.learner_lock`).
        """
        lock = self._session_lock(session_id)
        if not lock.acquire(blocking=block):
            return False
        try:
            with self.store.learner_lock(session_id, keep=keep_lock) as held:
                if not held:
                    return False
                for _ in range(_MAX_TOP_UPS_PER_CATCH_UP):
                    log = self.store.log.learner_log(session_id)
                    learner = self._learner_as_of(log, save_snapshots=True)  # the answers told: the posterior
                    places = 0 if log.complete else min(log.room(), MAX_TOP_UP_BATCH)
                    if not places:
                        return True
                    batch = top_up_queries(learner, places)  # one posterior, one context: every free place
                    stored = self.store.log.add_top_ups(log, batch, self.clock())
                    if stored is None:  # the log changed under it: ask again from the new one
                        self._learned.pop(session_id, None)
                        continue
                    added = tuple(("top-up", record.id) for record in stored)
                    self._learned[session_id] = _Learned((*log.event_keys, *added), learner)
                    if self.on_new_query is not None:
                        for record in stored:
                            self._tell_new_query(log.session, record.items)
                raise StateError(f"session {session_id} kept changing while its pool was topped up")
        finally:
            lock.release()

    def release_learner_lock(self, session_id: int, *, block: bool = True) -> bool:
        """Give up the learner lock of ``session_id`` that :meth:`catch_up` kept; whether it was done.

        Taken between this process's uses of the session's learner (with ``block`` false, ``False`` at once
        while a thread uses it), so that no block that holds the lock loses it midway.
        """
        lock = self._session_lock(session_id)
        if not lock.acquire(blocking=block):
            return False
        try:
            self.store.release_learner_lock(session_id)
        finally:
            lock.release()
        return True

    def _tell_new_query_of(self, session_id: int, items: tuple[int, ...]) -> None:
        """A query the learner process added to session ``session_id``'s pool: tell :attr:`on_new_query`."""
        session = self.store.sessions.get(session_id) if self.on_new_query is not None else None
        if session is not None:
            self._tell_new_query(session, items)

    def _tell_new_query(self, session: SessionRecord, items: tuple[int, ...]) -> None:
        assert self.on_new_query is not None
        try:
            self.on_new_query(session, items)
        except Exception:
            _logger.exception("the new query hook failed")

    def learner(self, session_id: int) -> Learner:
        """A copy of the session's learner as of its log now: its posterior and its pending pool."""
        return copy.deepcopy(self._learner_now(session_id)[0])

    def estimate(self, session_id: int) -> Estimate:
        """Posterior mean and standard deviation of each reward parameter, after the answers in force."""
        learner, log = self._learner_now(session_id)
        belief = learner.belief()
        std = np.sqrt(np.clip(np.diag(belief.covariance()), 0.0, None))
        return Estimate(parameter_names(self.problem(log.session)), belief.mean(), std, len(log.answers))

    def _learner_now(self, session_id: int) -> tuple[Learner, LearnerLog]:
        """The learner as of the session's log now, and that log; it stores its snapshots if no other process works."""
        with self._session_lock(session_id), self.store.learner_lock(session_id) as held:
            log = self.store.log.learner_log(session_id)
            return self._learner_as_of(log, save_snapshots=held), log

    def notices(self, session_id: int) -> list[str]:
        """What this process noticed about the session's stored state (snapshots it skipped), for the operator."""
        with self._guard:
            return list(self._notices.get(session_id, []))

    def _notice(self, session_id: int, message: str) -> None:
        _logger.warning("session %s: %s", session_id, message)
        with self._guard:
            self._notices.setdefault(session_id, []).append(message)

    def fresh_learner(self, session: SessionRecord) -> Learner:
        """A learner with the session's settings and no answers, checked against the stored fingerprint."""
        learner = session_learner(
            self.problem(session),
            session.policy,
            session.response_model,
            session.n_samples,
            session.learner_seed,
            session.posterior,
        )
        context = session_context(self.problem(session), session.response_model)
        differences = learner.fingerprint_differences(session.learner_fingerprint, context)
        if differences:
            raise StateError(
                f"session {session.name!r} was created from other data of domain {session.domain!r} (its code or data "
                f"changed since: {'; '.join(differences)}); its answers are kept in the database, but the session "
                "cannot continue"
            )
        return learner

    def _learner_as_of(self, log: LearnerLog, *, save_snapshots: bool) -> Learner:
        """The learner told and asked exactly ``log`` (call with the session's lock held).

        It goes on from the cached learner when that one's log is the beginning of this one, else from the
        latest sound snapshot of an answer in force, else from the start. Each top-up is asked again and
        checked against the stored query; each answer is told. With ``save_snapshots`` (the caller holds
        the learner lock) a snapshot is stored after each answer told.
        """
        keys = log.event_keys
        events = log.events
        cached = self._learned.get(log.session.id)
        if cached is not None and keys[: len(cached.event_keys)] == cached.event_keys:
            learner, start = cached.learner, len(cached.event_keys)
        else:
            learner, start = self._from_snapshot(log)
        new_snapshots = []
        for event in replay_steps(events[start:]):
            if isinstance(event, tuple):  # a batch of top-ups: asked again together
                for asked, stored in zip(top_up_queries(learner, len(event)), event, strict=True):
                    if asked != stored.items:
                        raise StateError(
                            f"replay of session {log.session.name!r} diverged at pool query {stored.position + 1}: "
                            f"the learner asks {list(asked)}, the stored query is {list(stored.items)}"
                        )
            else:
                learner.tell(np.array(event.query.items), event.answer)
                new_snapshots.append((event.id, learner.to_bytes()))
        self._learned[log.session.id] = _Learned(keys, learner)
        if save_snapshots:
            self.store.snapshots.save(new_snapshots)
        return learner

    def _from_snapshot(self, log: LearnerLog) -> tuple[Learner, int]:
        """A learner from the latest sound snapshot of an answer in force, and the index of the next event to replay.

        A snapshot that cannot be read, or whose answers and pending queries are not the log's up to its
        answer, is skipped (and removed, so that a sound one replaces it): the learner is replayed from the
        answers, and :meth:`notices` says so.
        """
        events = log.events
        answer_positions = [n for n, event in enumerate(events) if isinstance(event, AnswerRecord)]
        answer_ids = [events[n].id for n in answer_positions]
        for index, blob in self.store.snapshots.newest_first(answer_ids):
            position = answer_positions[index]
            learner = self.fresh_learner(log.session)
            try:
                learner.from_bytes(blob)
                _check_snapshot(learner, events[: position + 1], warm_answers(self.problem(log.session)))
            except AlignprefError as error:
                why = "it cannot be read" if isinstance(error, InvalidInputError) else "it disagrees with the answers"
                self._notice(
                    log.session.id,
                    f"The stored learner state after answer {index + 1} was skipped ({why}); "
                    "the learner was rebuilt from the answers, which are all kept.",
                )
                self.store.snapshots.delete(answer_ids[index])
                continue
            return learner, position + 1
        return self.fresh_learner(log.session), 0


def session_context(problem: Problem, feedback: ResponseModel) -> dict[str, Any]:
    """What every learner of a session on ``problem`` starts from beyond its settings, for its fingerprint: the
    warm start's queries and their answers under ``feedback`` (integers, hashed exactly), or nothing."""
    if problem.warm_start is None:
        return {}
    queries, scores = problem.warm_start
    answers = query_score_answers(scores, feedback)
    exact = np.ascontiguousarray(queries, dtype="<i8").tobytes() + np.ascontiguousarray(answers, dtype="<i8").tobytes()
    return {"warm_start": [len(queries), hashlib.sha256(exact).hexdigest()]}


def warm_answers(problem: Problem) -> int:
    """How many answers every learner of a session on ``problem`` is told before the log's (its warm start)."""
    return 0 if problem.warm_start is None else len(problem.warm_start[0])


def _check_snapshot(learner: Learner, events: list[PoolQueryRecord | AnswerRecord], skip: int = 0) -> None:
    """Refuse (:class:`StateError`) a restored learner whose answers (after its ``skip`` warm-start answers) or
    pending queries are not those of ``events``."""
    answers = [event for event in events if isinstance(event, AnswerRecord)]
    pending: list[tuple[int, ...]] = []
    for event in events:
        if isinstance(event, PoolQueryRecord):
            pending.append(event.items)
            continue
        told = sorted(event.query.items)
        match = next((n for n, query in enumerate(pending) if sorted(query) == told), None)
        if match is not None:
            del pending[match]
    model = learner.feedback_
    expected_answers = [model.answer_index(a.query.items, a.answer, "answer") for a in answers]
    if (
        learner.queries_[skip:].tolist() != [list(a.query.items) for a in answers]
        or learner.answer_indices_[skip:].tolist() != expected_answers
        or learner.pending_.tolist() != [list(query) for query in pending]
    ):
        raise StateError("its answers or pending queries are not the session's")
