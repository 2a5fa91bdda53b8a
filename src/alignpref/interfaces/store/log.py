"""A session's log: its pool of top-ups, the assignments of its queries to annotators, its answers and undos.

Every session runs one way: the learner adds queries to the session's pool (top-ups, ``pool_queries``),
each waiting for ``redundancy`` labels from distinct annotators; a shown query (``queries``) is the
assignment of a pool query to one annotator until it lapses (``assignments``); an answer is one label.
A session of one query at a time is the pool of 1 with 1 label per query.

Consistency, across threads and processes:

- every write transaction starts by bumping ``sessions.revision`` of its session, which takes the
  session's write lock (a row lock on PostgreSQL, the database write lock on SQLite), and decides from
  the state read under that lock, so writes to one session are serialized and each write's revision
  orders it in the log;
- a top-up records the revision of the log it was chosen given (``given_revision``); it is stored only
  if no top-up or undo came since, so each one follows exactly one log, however many answers arrived
  while the learner chose it; the queries of one top-up (the pool's free places, chosen together) share
  one write and so one ``revision``, which is how replay knows them for one batch (:func:`replay_steps`);
- requests read a session's :class:`LiveState` (its live pool and answers in force), not its whole
  :class:`LogState`, which only the learner, the exports and the operator read;
- ``UNIQUE(answers.query_id)`` makes a second answer to one shown query impossible, and
  ``UNIQUE(undos.answer_id)`` a second undo of one answer;
- a session's state is read in one transaction, a consistent snapshot (``REPEATABLE READ`` on PostgreSQL;
  one SQLite read transaction is a snapshot already).

The budget counts labels: labels in force plus labels still wanted by the pool never exceed it, so no
query is ever left short of its labels, and a session is complete once no further query fits.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import threading
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from functools import cached_property
from typing import Any

from sqlalchemy import Engine, Select, func, select, update
from sqlalchemy.orm import Session, contains_eager, sessionmaker

from alignpref.errors import InvalidInputError
from alignpref.interfaces.store.records import (
    AnnotatorRecord,
    AnswerRecord,
    AssignmentRecord,
    PoolQueryRecord,
    QueryRecord,
    SessionRecord,
    StaleQueryError,
    StaleUndoError,
    UndoRecord,
    now,
    pool_queries,
    sessions,
)
from alignpref.response import ABOUT_EQUAL, Answer, WeakComparison

LogEvent = PoolQueryRecord | AnswerRecord


def event_key(event: LogEvent) -> float:
    """Where an event sits in the session's log: an answer at its revision, a top-up right after its given revision."""
    if isinstance(event, PoolQueryRecord):
        return event.given_revision + 0.5
    return float(event.revision or 0)


ReplayStep = tuple[PoolQueryRecord, ...] | AnswerRecord
"""One step of replay: a batch of top-ups stored in one write (asked together), or one answer (told)."""


def replay_steps(events: Sequence[LogEvent]) -> list[ReplayStep]:
    """``events`` in log order as replay takes them: consecutive top-ups of one revision (one write) as one batch.

    Top-ups stored before batches (and those of upgraded databases) each made their own revision, so they
    replay one by one, as they were asked.
    """
    steps: list[ReplayStep] = []
    for event in events:
        last = steps[-1] if steps else None
        if isinstance(event, AnswerRecord):
            steps.append(event)
        elif isinstance(last, tuple) and last[-1].revision == event.revision:
            steps[-1] = (*last, event)
        else:
            steps.append((event,))
    return steps


@dataclass(frozen=True)
class PoolEntry:
    """A pool query still wanting labels, with its labels in force and the assignments live for it.

    Attributes:
        query: the pool query.
        labels: its answers in force, oldest first.
        holders: its live assignments (unanswered, not expired), oldest first.
    """

    query: PoolQueryRecord
    labels: tuple[AnswerRecord, ...]
    holders: tuple[AssignmentRecord, ...]

    def labelled_by(self, annotator_id: int) -> bool:
        """Whether ``annotator_id`` has a label in force of this query."""
        return any(label.annotator_id == annotator_id for label in self.labels)


@dataclass(frozen=True)
class LogState:
    """One consistent reading of a session: its log of top-ups and answers in force, and its assignments.

    Attributes:
        session: the settings.
        revision: the session's revision at the time of reading.
        pool_queries: its top-ups in force (not withdrawn by an undo), oldest first.
        answers: its answers in force, in the order given.
        assignments: every assignment with its shown query and its answer (``None``: unanswered), oldest first.
    """

    session: SessionRecord
    revision: int
    pool_queries: tuple[PoolQueryRecord, ...]
    answers: tuple[AnswerRecord, ...]
    assignments: tuple[tuple[AssignmentRecord, QueryRecord, AnswerRecord | None], ...]

    @cached_property
    def learner_log(self) -> LearnerLog:
        """The part of this log the learner follows (:class:`LearnerLog`)."""
        pool_of = {assignment.query_id: assignment.pool_query_id for assignment, _, _ in self.assignments}
        return LearnerLog(
            self.session,
            self.revision,
            self.pool_queries,
            self.answers,
            tuple(pool_of[answer.query.id] for answer in self.answers),
        )

    @property
    def events(self) -> list[LogEvent]:
        """The log replay follows (:attr:`LearnerLog.events`)."""
        return self.learner_log.events

    def live(self) -> LiveState:
        """What assigning and answering decide on, computed from this whole log (:meth:`LogRepository.live`
        reads the same from the database without the rest of the log); computed once per state."""
        return self._live

    @cached_property
    def _live(self) -> LiveState:
        labels: dict[int, list[AnswerRecord]] = {query.id: [] for query in self.pool_queries}
        for answer, pool_query_id in zip(self.answers, self.learner_log.answer_pool_queries, strict=True):
            labels.setdefault(pool_query_id, []).append(answer)
        wanting = tuple(query for query in self.pool_queries if len(labels[query.id]) < self.session.redundancy)
        wanted = {query.id for query in wanting}
        return LiveState(
            self.session,
            self.revision,
            len(self.answers),
            self.answers[-1] if self.answers else None,
            wanting,
            {query.id: tuple(labels[query.id]) for query in wanting},
            tuple(
                (assignment, query)
                for assignment, query, given in self.assignments
                if given is None and assignment.pool_query_id in wanted
            ),
        )

    @property
    def complete(self) -> bool:
        """Whether the budget is used up (:attr:`LiveState.complete`)."""
        return self.live().complete

    def pool(self, now: datetime) -> list[PoolEntry]:
        """The top-ups in force that still want labels, oldest first, with their labels and live holders."""
        return self.live().pool(now)

    def has_room(self) -> bool:
        """Whether a top-up may join the pool (:meth:`LiveState.has_room`)."""
        return self.live().has_room()

    def room(self) -> int:
        """How many top-ups may join the pool (:meth:`LiveState.room`)."""
        return self.live().room()

    def held_by(self, annotator_id: int, now: datetime) -> QueryRecord | None:
        """The annotator's live assignment (:meth:`LiveState.held_by`)."""
        return self.live().held_by(annotator_id, now)


@dataclass(frozen=True)
class LearnerLog:
    """What the learner follows of a session: its top-ups and answers in force, each answer with its pool query.

    Read whole, or as what came since the reading before (:meth:`LogRepository.learner_log`): either way
    equal to the :attr:`LogState.learner_log` of a whole reading at the same revision.

    Attributes:
        session: the settings.
        revision: the session's revision at the time of reading.
        pool_queries: its top-ups in force, oldest first.
        answers: its answers in force, in the order given.
        answer_pool_queries: the pool query id of each answer, aligned with ``answers``.
    """

    session: SessionRecord
    revision: int
    pool_queries: tuple[PoolQueryRecord, ...]
    answers: tuple[AnswerRecord, ...]
    answer_pool_queries: tuple[int, ...]

    @cached_property
    def events(self) -> list[LogEvent]:
        """The log replay follows: top-ups and answers in force, in log order (:func:`event_key`)."""
        merged: list[LogEvent] = [*self.pool_queries, *self.answers]
        return sorted(merged, key=event_key)

    @cached_property
    def event_keys(self) -> tuple[tuple[str, int], ...]:
        """The log as ``("top-up", id)`` and ``("answer", id)`` pairs: equal keys, equal learners."""
        return tuple(("top-up" if isinstance(event, PoolQueryRecord) else "answer", event.id) for event in self.events)

    @cached_property
    def _wanting_labels(self) -> list[int]:
        """The labels in force of each top-up in force that still wants labels."""
        labels = dict.fromkeys((query.id for query in self.pool_queries), 0)
        for pool_query_id in self.answer_pool_queries:
            if pool_query_id in labels:
                labels[pool_query_id] += 1
        return [n for n in labels.values() if n < self.session.redundancy]

    @property
    def complete(self) -> bool:
        """Whether the budget is used up (:func:`budget_used_up`)."""
        return budget_used_up(self.session, len(self.answers), len(self._wanting_labels))

    def room(self) -> int:
        """How many top-ups may join the pool (:func:`pool_room`; the assignments do not count)."""
        return pool_room(self.session, len(self.answers), self._wanting_labels)


def budget_used_up(session: SessionRecord, n_answers: int, n_wanting: int) -> bool:
    """Whether a session with ``n_answers`` labels in force and ``n_wanting`` pool queries still wanting labels is
    complete: every label its budget allows is in, or no further query fits and none waits."""
    if n_answers >= session.budget:
        return True
    return not n_wanting and n_answers + session.redundancy > session.budget


def pool_room(session: SessionRecord, n_answers: int, wanting_labels: Sequence[int]) -> int:
    """How many top-ups may join a session's pool, given its labels in force and the labels in force of each pool
    query still wanting some: the pool stays within ``pool_size`` such queries, and labels in force, plus those
    the pool still wants, plus ``redundancy`` per new query, within the budget.

    Neither an answer nor an assignment ever lowers it (an answer moves one label from wanted to in force,
    and may complete a query); only a top-up does, and an undo can.
    """
    outstanding = sum(session.redundancy - labels for labels in wanting_labels)
    labels_left = session.budget - n_answers - outstanding
    return max(0, min(session.pool_size - len(wanting_labels), labels_left // session.redundancy))


@dataclass(frozen=True)
class LiveState:
    """What a session's assignments and answers are decided on: its live pool and its answers in force, counted.

    Read in one transaction without the rest of the log (:meth:`LogRepository.live`), or computed from a
    whole :class:`LogState` (:meth:`LogState.live`): both give equal states.

    Attributes:
        session: the settings.
        revision: the session's revision at the time of reading.
        n_answers: its answers in force.
        last_answer: its last answer in force, the one an undo could withdraw (``None``: no answer).
        wanting: its top-ups in force that still want labels, oldest first.
        labels: the answers in force of each of those, oldest first, by pool query id.
        unanswered: the unanswered assignments of those (lapsed ones included), with their shown
            queries, in the order shown.
    """

    session: SessionRecord
    revision: int
    n_answers: int
    last_answer: AnswerRecord | None
    wanting: tuple[PoolQueryRecord, ...]
    labels: Mapping[int, tuple[AnswerRecord, ...]]
    unanswered: tuple[tuple[AssignmentRecord, QueryRecord], ...]

    def pool(self, now: datetime) -> list[PoolEntry]:
        """The top-ups in force that still want labels, oldest first, with their labels and live holders."""
        holders: dict[int, list[AssignmentRecord]] = {query.id: [] for query in self.wanting}
        for assignment, _ in self.unanswered:
            if assignment.expires_at > now:
                holders[assignment.pool_query_id].append(assignment)
        return [PoolEntry(query, self.labels[query.id], tuple(holders[query.id])) for query in self.wanting]

    @property
    def complete(self) -> bool:
        """Whether the budget is used up (:func:`budget_used_up`)."""
        return budget_used_up(self.session, self.n_answers, len(self.wanting))

    def has_room(self) -> bool:
        """Whether a top-up may join the pool (:meth:`room` is at least 1)."""
        return self.room() >= 1

    def room(self) -> int:
        """How many top-ups may join the pool (:func:`pool_room`)."""
        return pool_room(self.session, self.n_answers, [len(self.labels[query.id]) for query in self.wanting])

    def held_by(self, annotator_id: int, now: datetime) -> QueryRecord | None:
        """The annotator's live assignment: unanswered, not expired, of a pool query still wanting their label."""
        pool = {entry.query.id: entry for entry in self.pool(now)}
        for assignment, query in reversed(self.unanswered):
            entry = pool[assignment.pool_query_id]
            if (
                assignment.annotator_id == annotator_id
                and assignment in entry.holders
                and not entry.labelled_by(annotator_id)
            ):
                return query
        return None

    def free_entry(self, annotator_id: int, now: datetime) -> PoolEntry | None:
        """The oldest pool query the annotator may be given now (see :meth:`LogRepository.assign`)."""
        for entry in self.pool(now):
            if not entry.labelled_by(annotator_id) and len(entry.labels) + len(entry.holders) < self.session.redundancy:
                return entry
        return None

    def with_answer(self, answer: AnswerRecord, pool_query_id: int) -> LiveState:
        """This state (read under the write lock) with ``answer`` to pool query ``pool_query_id``, just stored
        in the same transaction: no second read."""
        labels = {**self.labels, pool_query_id: (*self.labels[pool_query_id], answer)}
        wanting = tuple(
            query
            for query in self.wanting
            if query.id != pool_query_id or len(labels[pool_query_id]) < self.session.redundancy
        )
        kept = {query.id for query in wanting}
        return dataclasses.replace(
            self,
            n_answers=self.n_answers + 1,
            last_answer=answer,  # the newest revision: the last in force
            wanting=wanting,
            labels={query_id: labels[query_id] for query_id in kept},
            unanswered=tuple(
                (assignment, query)
                for assignment, query in self.unanswered
                if query.id != answer.query_id and assignment.pool_query_id in kept
            ),
        )


@dataclass(frozen=True)
class Assignment:
    """What a session gives an annotator who asks for a query.

    Attributes:
        state: the session's live pool and answers in force as read under its write lock, before the assignment.
        query: the shown query assigned (new or the annotator's live one); ``None`` otherwise.
        status: ``"assigned"``, ``"complete"`` (the budget is used up) or ``"wait"`` (no pooled query is
            free for this annotator now: the learner is choosing one, or every one is held or labelled by them).
    """

    state: LiveState
    query: QueryRecord | None
    status: str


@dataclass(frozen=True)
class Recorded:
    """What an answer's write did: the answer stored and the annotator's next query, decided in the same transaction."""

    answer: AnswerRecord
    next: Assignment


@dataclass(frozen=True)
class AnswerLogRow:
    """One answer, undone or not, for the operator's table and the exports."""

    answer_id: int
    session: str
    query_id: int
    position: int
    step: int
    items: tuple[int, ...]
    answer_type: str
    answer: Answer
    annotator: str
    shown_at: datetime
    answered_at: datetime
    undone_at: datetime | None
    pool_query_id: int | None = None

    @property
    def choice(self) -> int | None:
        """The preferred item: the chosen one, the one ranked first; ``None`` for "about equal"."""
        if isinstance(self.answer, tuple):
            return self.answer[0]
        return None if self.answer_type == WeakComparison.name and self.answer == ABOUT_EQUAL else self.answer

    @property
    def answer_text(self) -> str:
        """The answer for people: the item, ``about equal``, or the ranking as ``3 > 1 > 2``."""
        if isinstance(self.answer, tuple):
            return " > ".join(map(str, self.answer))
        return "about equal" if self.choice is None else str(self.answer)

    def as_json(self) -> dict[str, Any]:
        """A JSON-ready dict (timestamps in ISO 8601, UTC); ``answer`` in the response model's encoding."""
        return {
            "answer_id": self.answer_id,
            "session": self.session,
            "query_id": self.query_id,
            "position": self.position,
            "step": self.step,
            "items": list(self.items),
            "answer_type": self.answer_type,
            "answer": list(self.answer) if isinstance(self.answer, tuple) else self.answer,
            "choice": self.choice,
            "annotator": self.annotator,
            "shown_at": self.shown_at.isoformat(),
            "answered_at": self.answered_at.isoformat(),
            "undone": self.undone_at is not None,
            "undone_at": None if self.undone_at is None else self.undone_at.isoformat(),
            "pool_query_id": self.pool_query_id,
        }


class LogRepository:
    """The sessions' logs: reading a session's state, assigning, top-ups, answers, undos, the answer log."""

    def __init__(self, engine: Engine, sessions_factory: sessionmaker[Session]) -> None:
        self._engine = engine
        self._sessions = sessions_factory
        self._read: dict[int, LiveState] = {}  # session id -> its LiveState last read in a committed snapshot
        self._learner_logs: dict[int, LearnerLog] = {}  # session id -> its LearnerLog last read
        self._read_guard = threading.Lock()

    # ------------------------------------------------------------------ reads
    def state(self, session_id: int) -> LogState:
        """The session's whole log and assignments, read in one snapshot (``REPEATABLE READ`` on PostgreSQL)."""
        with self._snapshot() as session:
            return _read(session, session_id)

    def learner_log(self, session_id: int) -> LearnerLog:
        """The session's :class:`LearnerLog`, read in one snapshot: what came since this repository's last reading.

        The log in force only grows until an undo: while none came since the last reading, only the top-ups
        and answers with a later revision are read and appended (a few rows however long the log, where a
        whole reading takes every answer); after an undo, or at the first reading, the log is read whole.
        """
        with self._read_guard:
            previous = self._learner_logs.get(session_id)
        with self._snapshot() as session:
            revision = session.scalar(select(sessions.c.revision).where(sessions.c.id == session_id))
            if revision is None:
                raise InvalidInputError("session", f"no session with id {session_id}")
            if previous is not None and previous.revision == revision:
                return previous
            grows = (
                previous is not None
                and previous.revision < revision
                and _last_undo(session, session_id) <= previous.revision
            )
            log = _read_learner_log(session, session_id, previous if grows else None)
        with self._read_guard:
            self._learner_logs[session_id] = log
        return log

    def live(self, session_id: int) -> LiveState:
        """The session's live pool and answers in force (:class:`LiveState`), read in one snapshot.

        It reads the pool queries still wanting labels, their labels and unanswered assignments, and the
        answers in force counted: a few rows however long the log, where :meth:`state` reads it all. A
        session's revision names its live state (every write that changes it bumps the revision first), so
        while the revision is the one last read here (pages that ask again while nobody answered), only the
        revision is read.
        """
        with self._snapshot() as session:
            revision = session.scalar(select(sessions.c.revision).where(sessions.c.id == session_id))
            if revision is None:
                raise InvalidInputError("session", f"no session with id {session_id}")
            known = self._known(session_id, int(revision))
            if known is not None:
                return known
            state = _read_live(session, session_id)
        with self._read_guard:
            self._read[session_id] = state  # committed: only what a snapshot read may name a revision
        return state

    def _known(self, session_id: int, revision: int) -> LiveState | None:
        """The live state last read in a committed snapshot if it is that of ``revision``, else ``None``."""
        with self._read_guard:
            known = self._read.get(session_id)
        return known if known is not None and known.revision == revision else None

    def _lock(self, session: Session, session_id: int) -> tuple[int, LiveState]:
        """Take the session's write lock (:func:`_bump`); the state under it.

        The state is the one last read in a committed snapshot when that was the revision just before
        (nothing was written since: it is the state under the lock), else it is read under the lock.
        """
        revision = _bump(session, session_id)
        known = self._known(session_id, int(revision) - 1)
        if known is not None:
            return int(revision), dataclasses.replace(known, revision=int(revision))
        state = _read_live(session, session_id)
        return state.revision, state

    @contextlib.contextmanager
    def _snapshot(self) -> Iterator[Session]:
        """A read-only ORM session in one consistent snapshot (``REPEATABLE READ`` on PostgreSQL)."""
        with self._engine.connect() as connection:
            if self._engine.dialect.name != "sqlite":
                connection = connection.execution_options(isolation_level="REPEATABLE READ")
            with Session(connection, expire_on_commit=False) as session, session.begin():
                yield session

    def shown_query(self, query_id: int) -> QueryRecord | None:
        """A shown query by id, if any."""
        with self._sessions() as session:
            return session.get(QueryRecord, query_id)

    def revisions(self) -> dict[int, int]:
        """Every session's revision, by id: what a worker compares to find the sessions that changed."""
        with self._sessions() as session:
            return {int(i): int(r) for i, r in session.execute(select(sessions.c.id, sessions.c.revision)).all()}

    def answer_log(self, session_id: int) -> list[AnswerLogRow]:
        """Every answer of the session, undone ones included, in the order given, each naming its pool query."""
        statement = (
            select(AnswerRecord, SessionRecord.name, AnnotatorRecord.name, AssignmentRecord.pool_query_id)
            .join(QueryRecord, AnswerRecord.query_id == QueryRecord.id)
            .join(SessionRecord, SessionRecord.id == QueryRecord.session_id)
            .join(AnnotatorRecord, AnnotatorRecord.id == AnswerRecord.annotator_id)
            .outerjoin(AssignmentRecord, AssignmentRecord.query_id == QueryRecord.id)
            .options(contains_eager(AnswerRecord.query))
            .where(QueryRecord.session_id == session_id)
            .order_by(AnswerRecord.revision, QueryRecord.position)
        )
        with self._sessions() as session:
            rows = session.execute(statement).all()
        return [
            AnswerLogRow(
                answer_id=answer.id,
                session=session_name,
                query_id=answer.query.id,
                position=answer.query.position,
                step=answer.query.step,
                items=answer.query.items,
                answer_type=answer.answer_type,
                answer=answer.answer,
                annotator=annotator,
                shown_at=answer.query.shown_at,
                answered_at=answer.answered_at,
                undone_at=answer.undone_at,
                pool_query_id=pool_query_id,
            )
            for answer, session_name, annotator, pool_query_id in rows
        ]

    # ----------------------------------------------------------------- writes
    def assign(self, session_id: int, annotator_id: int, when: datetime | None = None) -> Assignment:
        """The query the session gives ``annotator_id`` now, decided under the session's write lock.

        The annotator's live assignment; else a new assignment of the oldest pool query that still wants
        labels, that the annotator has not labelled, and that fewer annotators hold live than the labels
        it still wants (so with ``redundancy`` 1 no query is with two people at once); else ``"wait"``
        or ``"complete"``. Nothing is written when the annotator keeps their assignment or must wait.
        """
        when = when or now()
        state = self.live(session_id)  # most visits find their live assignment: no write lock for them
        held = state.held_by(annotator_id, when)
        if held is not None:
            return Assignment(state, held, "assigned")
        if state.complete:
            return Assignment(state, None, "complete")
        if not state.free_entry(annotator_id, when):
            return Assignment(state, None, "wait")
        with self._sessions.begin() as session:
            _, state = self._lock(session, session_id)
            return _assign(session, state, annotator_id, when)

    def add_top_ups(
        self, log: LearnerLog, batch: Sequence[Sequence[int]], when: datetime | None = None
    ) -> list[PoolQueryRecord] | None:
        """Store the learner's queries ``batch``, chosen together given ``log``, in one write.

        They share one ``revision``, which is how replay knows them for one batch (asked together, the
        last ``len(batch)`` of ``ask(P + len(batch))``). All or none: ``None`` (nothing stored) when the pool
        of ``log`` has no room for all of them (:meth:`LearnerLog.room`), or when a top-up or an undo came
        after it (the learner chose given another log: it must ask again). Answers and assignments since
        ``log`` never take room (:func:`pool_room`), so its room holds under the lock, which is then held
        for the revision and three small reads only.
        """
        when = when or now()
        if not batch:
            raise InvalidInputError("batch", "expected at least one query")
        if log.room() < len(batch):
            return None
        session_id = log.session.id
        with self._sessions.begin() as session:
            revision = _bump(session, session_id)
            if log.revision >= revision or _last_change(session, session_id) > log.revision:
                session.rollback()
                return None
            position = int(
                session.scalar(select(func.count(PoolQueryRecord.id)).where(PoolQueryRecord.session_id == session_id))
                or 0
            )
            records = [
                PoolQueryRecord(
                    session_id=session_id,
                    position=position + n,
                    revision=revision,
                    given_revision=log.revision,
                    step=len(log.answers),  # the answers in force up to the log's revision: no undo came since
                    items=tuple(int(i) for i in items),
                    added_at=when,
                )
                for n, items in enumerate(batch)
            ]
            session.add_all(records)
        return records

    def record_answer(
        self, session_id: int, annotator_id: int, query_id: int, answer: Answer, when: datetime | None = None
    ) -> Recorded:
        """Store an annotator's answer to their assignment ``query_id``, and give them their next query, in one write.

        Taken while the assignment is live, and after it lapsed too if its pool query still wants labels
        and the annotator has not labelled it.

        Raises:
            StaleQueryError: the query is not the annotator's, was answered already, was withdrawn by an
                undo, has all the labels it needs, or the session has all its answers; its message speaks to
                the annotator (no ids).
            InvalidInputError: ``answer`` is not an answer of the session's model to the query.
        """
        when = when or now()
        with self._sessions.begin() as session:
            revision, state = self._lock(session, session_id)
            found = _assignment_of(session, session_id, query_id)
            if found is None or found[0].annotator_id != annotator_id:
                raise StaleQueryError("that query is not yours to answer")
            assignment, query, given = found
            if given is not None:
                raise StaleQueryError("you answered that query already")
            if state.complete:
                raise StaleQueryError("the session has all its answers")
            entry = next((e for e in state.pool(when) if e.query.id == assignment.pool_query_id), None)
            if entry is None:
                pool_query = session.get(PoolQueryRecord, assignment.pool_query_id)
                withdrawn = pool_query is None or pool_query.withdrawn_at is not None
                raise StaleQueryError(
                    "that query was withdrawn by an undo" if withdrawn else "that query has all the answers it needs"
                )
            if entry.labelled_by(annotator_id):
                raise StaleQueryError("you answered that query already")
            record = AnswerRecord(
                query=query,
                annotator_id=annotator_id,
                revision=revision,
                answered_at=when,
                **answer_columns(state.session, query, answer),
            )
            session.add(record)
            session.flush()
            after = state.with_answer(record, assignment.pool_query_id)
            return Recorded(record, _assign(session, after, annotator_id, when))

    def record_undo(
        self, session_id: int, annotator_id: int, answer_id: int, when: datetime | None = None
    ) -> Assignment:
        """Withdraw answer ``answer_id``, the session's last answer in force and this annotator's; give its query again.

        The top-ups chosen given it are withdrawn with it, so the log in force is the log before the answer,
        and the annotator is given the answer's query again (a new assignment of its pool query).

        Raises:
            StaleUndoError: ``answer_id`` is not the session's last answer in force, or not this annotator's
                (the message says only that it is no longer their latest answer: nothing about anyone else).
        """
        when = when or now()
        with self._sessions.begin() as session:
            revision, state = self._lock(session, session_id)
            last = state.last_answer
            if last is None or last.id != answer_id or last.annotator_id != annotator_id:
                withdrawn = session.scalar(select(UndoRecord.id).where(UndoRecord.answer_id == answer_id)) is not None
                raise StaleUndoError(
                    "that answer was withdrawn already"
                    if withdrawn
                    else "only the session's latest answer can be undone, and yours is no longer the latest"
                )
            session.add(UndoRecord(answer_id=last.id, annotator_id=annotator_id, undone_at=when, revision=revision))
            session.execute(
                update(pool_queries)
                .where(
                    pool_queries.c.session_id == session_id,
                    pool_queries.c.withdrawn_at.is_(None),
                    pool_queries.c.given_revision >= (last.revision or 0),
                )
                .values(withdrawn_at=when)
            )
            found = _assignment_of(session, session_id, last.query.id)
            assert found is not None  # every answer is the answer of an assignment
            again = _new_assignment(
                session, state, found[0].pool_query_id, last.query.items, annotator_id, when, step=last.query.step
            )
            session.flush()
            return Assignment(_read_live(session, session_id), again, "assigned")


def _read(session: Session, session_id: int) -> LogState:
    """A session's state, read in ``session`` (under the write lock, or in one snapshot)."""
    record = session.get(SessionRecord, session_id, populate_existing=True)
    if record is None:
        raise InvalidInputError("session", f"no session with id {session_id}")
    pool = session.scalars(
        select(PoolQueryRecord)
        .where(PoolQueryRecord.session_id == session_id, PoolQueryRecord.withdrawn_at.is_(None))
        .order_by(PoolQueryRecord.position)
        .execution_options(populate_existing=True)
    ).all()
    rows = session.execute(
        select(AssignmentRecord, QueryRecord, AnswerRecord)
        .join(QueryRecord, QueryRecord.id == AssignmentRecord.query_id)
        .outerjoin(AnswerRecord, AnswerRecord.query_id == QueryRecord.id)
        .options(contains_eager(AnswerRecord.query))
        .where(QueryRecord.session_id == session_id)
        .order_by(QueryRecord.position)
        .execution_options(populate_existing=True)  # read again under the lock: an undo of this transaction shows
    ).all()
    in_force = sorted(
        (answer for _, _, answer in rows if answer is not None and answer.undo is None),
        key=lambda answer: answer.revision or 0,
    )
    return LogState(
        record,
        record.revision,
        tuple(pool),
        tuple(in_force),
        tuple((assignment, query, answer) for assignment, query, answer in rows),
    )


def _in_force(session_id: int) -> Select[AnswerRecord, int]:
    """A select of the session's answers in force (not undone), with their assignments' pool query ids."""
    return (
        select(AnswerRecord, AssignmentRecord.pool_query_id)
        .join(QueryRecord, QueryRecord.id == AnswerRecord.query_id)
        .join(AssignmentRecord, AssignmentRecord.query_id == QueryRecord.id)
        .outerjoin(UndoRecord, UndoRecord.answer_id == AnswerRecord.id)
        .where(QueryRecord.session_id == session_id, UndoRecord.id.is_(None))
    )


def _read_live(session: Session, session_id: int) -> LiveState:
    """The session's :class:`LiveState`, read in ``session`` (under the write lock, or in one snapshot).

    Four small reads: the settings; the answers in force counted, and the last one; the pool queries in
    force with fewer labels in force than ``redundancy``; their labels and unanswered assignments.
    """
    record = session.get(SessionRecord, session_id, populate_existing=True)
    if record is None:
        raise InvalidInputError("session", f"no session with id {session_id}")
    fresh = {"populate_existing": True}  # read again under the lock: an undo of this transaction shows
    in_force = _in_force(session_id).subquery()
    n_answers = int(session.scalar(select(func.count()).select_from(in_force)) or 0)
    last = session.execute(
        _in_force(session_id)
        .options(contains_eager(AnswerRecord.query))
        .order_by(func.coalesce(AnswerRecord.revision, 0).desc(), QueryRecord.position.desc())
        .limit(1)
        .execution_options(**fresh)
    ).first()
    counts = (
        select(in_force.c.pool_query_id, func.count().label("labels")).group_by(in_force.c.pool_query_id).subquery()
    )
    wanting = session.scalars(
        select(PoolQueryRecord)
        .outerjoin(counts, counts.c.pool_query_id == PoolQueryRecord.id)
        .where(
            PoolQueryRecord.session_id == session_id,
            PoolQueryRecord.withdrawn_at.is_(None),
            func.coalesce(counts.c.labels, 0) < record.redundancy,
        )
        .order_by(PoolQueryRecord.position)
        .execution_options(**fresh)
    ).all()
    ids = [query.id for query in wanting]
    labels: dict[int, list[AnswerRecord]] = {query_id: [] for query_id in ids}
    unanswered: list[tuple[AssignmentRecord, QueryRecord]] = []
    if ids:
        rows = session.execute(
            select(AssignmentRecord, QueryRecord, AnswerRecord)
            .join(QueryRecord, QueryRecord.id == AssignmentRecord.query_id)
            .outerjoin(AnswerRecord, AnswerRecord.query_id == QueryRecord.id)
            .options(contains_eager(AnswerRecord.query))
            .where(AssignmentRecord.pool_query_id.in_(ids))
            .order_by(QueryRecord.position)
            .execution_options(**fresh)
        ).all()
        answered = []
        for assignment, query, answer in rows:
            if answer is None:
                unanswered.append((assignment, query))
            elif answer.undo is None:
                answered.append((answer, assignment.pool_query_id))
        for answer, pool_query_id in sorted(answered, key=lambda found: found[0].revision or 0):  # as given
            labels[pool_query_id].append(answer)
    return LiveState(
        record,
        record.revision,
        n_answers,
        None if last is None else last[0],
        tuple(wanting),
        {query_id: tuple(found) for query_id, found in labels.items()},
        tuple(unanswered),
    )


def _bump(session: Session, session_id: int) -> int:
    """Take the session's write lock by bumping its revision (first statement of every write); the new revision."""
    statement = (
        update(sessions)
        .where(sessions.c.id == session_id)
        .values(revision=sessions.c.revision + 1)
        .returning(sessions.c.revision)
    )
    revision = session.connection().execute(statement).scalar()
    if revision is None:
        raise InvalidInputError("session", f"no session with id {session_id}")
    return int(revision)


def _read_learner_log(session: Session, session_id: int, previous: LearnerLog | None) -> LearnerLog:
    """The session's :class:`LearnerLog`, read in ``session`` (one snapshot): whole, or ``previous`` and what came
    after its revision (when no undo came since: then the log in force only grew)."""
    record = session.get(SessionRecord, session_id, populate_existing=True)
    if record is None:
        raise InvalidInputError("session", f"no session with id {session_id}")
    pool = select(PoolQueryRecord).where(
        PoolQueryRecord.session_id == session_id, PoolQueryRecord.withdrawn_at.is_(None)
    )
    answers = _in_force(session_id).options(contains_eager(AnswerRecord.query))
    if previous is not None:
        pool = pool.where(PoolQueryRecord.revision > previous.revision)
        answers = answers.where(AnswerRecord.revision > previous.revision)
    fresh = {"populate_existing": True}
    new_pool = session.scalars(pool.order_by(PoolQueryRecord.position).execution_options(**fresh)).all()
    new_answers = session.execute(
        answers.order_by(func.coalesce(AnswerRecord.revision, 0), QueryRecord.position).execution_options(**fresh)
    ).all()
    before = previous or LearnerLog(record, 0, (), (), ())
    return LearnerLog(
        record,
        record.revision,
        (*before.pool_queries, *new_pool),
        (*before.answers, *(answer for answer, _ in new_answers)),
        (*before.answer_pool_queries, *(int(pool_query_id) for _, pool_query_id in new_answers)),
    )


def _last_undo(session: Session, session_id: int) -> int:
    """The revision of the session's last undo (0: none)."""
    last = session.scalar(
        select(func.max(UndoRecord.revision))
        .join(AnswerRecord, AnswerRecord.id == UndoRecord.answer_id)
        .join(QueryRecord, QueryRecord.id == AnswerRecord.query_id)
        .where(QueryRecord.session_id == session_id)
    )
    return int(last or 0)


def _last_change(session: Session, session_id: int) -> int:
    """The revision of the session's last top-up or undo (0: none)."""
    last_top_up = session.scalar(
        select(func.max(PoolQueryRecord.revision)).where(PoolQueryRecord.session_id == session_id)
    )
    return max(int(last_top_up or 0), _last_undo(session, session_id))


def _assignment_of(
    session: Session, session_id: int, query_id: int
) -> tuple[AssignmentRecord, QueryRecord, AnswerRecord | None] | None:
    """The assignment of the session whose shown query is ``query_id``, with that query and its answer, if any."""
    found = session.execute(
        select(AssignmentRecord, QueryRecord, AnswerRecord)
        .join(QueryRecord, QueryRecord.id == AssignmentRecord.query_id)
        .outerjoin(AnswerRecord, AnswerRecord.query_id == QueryRecord.id)
        .options(contains_eager(AnswerRecord.query))
        .where(QueryRecord.id == query_id, QueryRecord.session_id == session_id)
        .execution_options(populate_existing=True)
    ).first()
    return None if found is None else (found[0], found[1], found[2])


def _assign(session: Session, state: LiveState, annotator_id: int, when: datetime) -> Assignment:
    """Give ``annotator_id`` a query of ``state`` (call with the write lock held): see :meth:`LogRepository.assign`."""
    held = state.held_by(annotator_id, when)
    if held is not None:
        return Assignment(state, held, "assigned")
    if state.complete:
        return Assignment(state, None, "complete")
    entry = state.free_entry(annotator_id, when)
    if entry is None:
        return Assignment(state, None, "wait")
    shown = _new_assignment(session, state, entry.query.id, entry.query.items, annotator_id, when)
    return Assignment(state, shown, "assigned")


def _new_assignment(
    session: Session,
    state: LiveState,
    pool_query_id: int,
    items: tuple[int, ...],
    annotator_id: int,
    when: datetime,
    step: int | None = None,
) -> QueryRecord:
    """A new shown query of ``items`` given to ``annotator_id``; ``step``: answers in force (default: ``state``'s)."""
    last = session.scalar(select(func.max(QueryRecord.position)).where(QueryRecord.session_id == state.session.id))
    shown = QueryRecord(
        session_id=state.session.id,
        position=0 if last is None else int(last) + 1,
        step=state.n_answers if step is None else step,
        items=items,
        shown_at=when,
    )
    session.add(shown)
    session.flush()
    session.add(
        AssignmentRecord(
            query_id=shown.id,
            pool_query_id=pool_query_id,
            annotator_id=annotator_id,
            expires_at=when + timedelta(seconds=state.session.assignment_timeout),
        )
    )
    return shown


def answer_columns(session: SessionRecord, query: QueryRecord, answer: Answer) -> dict[str, Any]:
    """The ``answer_type``, ``choice`` and ``ranking`` columns of ``answer`` to ``query``, checked by its model.

    Raises:
        InvalidInputError: ``answer`` is not an answer of the session's response model to ``query``.
    """
    model = session.response_model
    index = model.answer_index(query.items, answer, "answer")  # the model's one check of its answers
    encoded = model.answer(query.items, index)
    if isinstance(encoded, tuple):
        return {"answer_type": model.name, "choice": encoded[0], "ranking": encoded}
    return {"answer_type": model.name, "choice": encoded, "ranking": None}


def items_json(items: Sequence[int]) -> str:
    """Item indices as compact JSON, as the CSV export writes them."""
    return json.dumps([int(i) for i in items])
