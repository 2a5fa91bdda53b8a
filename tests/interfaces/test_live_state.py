"""The narrowed reads of a session (:meth:`LogRepository.live`, :meth:`LogRepository.learner_log`) decide as the
whole log did.

Assigning and answering used to read a session's whole log (every assignment, answer and pool query)
per request; they now read its live pool and its answers in force (:class:`LiveState`). The reference
here is the former computation, kept verbatim over the whole log (:class:`LogState`): on random
histories of top-ups, visits, answers (lapsed ones too), undos and a clock that moves, both agree on
every decision, for every annotator, at every step. The learner's log, read as what came since the
reading before, is the whole reading's at every step too, and a top-up stored late (chosen given an
older log) never takes the pool beyond its size or the budget.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta

import hypothesis
import pytest
from hypothesis import settings
from hypothesis import strategies as st
from labeling_helpers import fresh_postgres, postgres_url

from alignpref.interfaces.store import (
    AnswerRecord,
    AssignmentRecord,
    LearnerLog,
    LiveState,
    LogState,
    PoolEntry,
    QueryRecord,
    StaleQueryError,
    StaleUndoError,
    Store,
)

PEOPLE = 3
TIMEOUT = 60
_names = itertools.count()


# ------------------------------------------------- the former whole-log computation, verbatim
def _labels(state: LogState) -> dict[int, list[AnswerRecord]]:
    labels: dict[int, list[AnswerRecord]] = {query.id: [] for query in state.pool_queries}
    pool_of = {assignment.query_id: assignment.pool_query_id for assignment, _, _ in state.assignments}
    for answer in state.answers:
        labels.setdefault(pool_of[answer.query.id], []).append(answer)
    return labels


def whole_pool(state: LogState, now: datetime) -> list[PoolEntry]:
    labels = _labels(state)
    holders: dict[int, list[AssignmentRecord]] = {query.id: [] for query in state.pool_queries}
    for assignment, _, given in state.assignments:
        if given is None and assignment.expires_at > now and assignment.pool_query_id in holders:
            holders[assignment.pool_query_id].append(assignment)
    return [
        PoolEntry(query, tuple(labels[query.id]), tuple(holders[query.id]))
        for query in state.pool_queries
        if len(labels[query.id]) < state.session.redundancy
    ]


def whole_complete(state: LogState) -> bool:
    session = state.session
    if len(state.answers) >= session.budget:
        return True
    wanting = any(len(labels) < session.redundancy for labels in _labels(state).values())
    return not wanting and len(state.answers) + session.redundancy > session.budget


def whole_has_room(state: LogState, now: datetime) -> bool:
    pool = whole_pool(state, now)
    outstanding = sum(state.session.redundancy - len(entry.labels) for entry in pool)
    wanted = len(state.answers) + outstanding + state.session.redundancy
    return len(pool) < state.session.pool_size and wanted <= state.session.budget


def whole_held_by(state: LogState, annotator_id: int, now: datetime) -> QueryRecord | None:
    pool = {entry.query.id: entry for entry in whole_pool(state, now)}
    for assignment, query, given in reversed(state.assignments):
        entry = pool.get(assignment.pool_query_id)
        if (
            given is None
            and assignment.annotator_id == annotator_id
            and entry is not None
            and assignment in entry.holders
            and not entry.labelled_by(annotator_id)
        ):
            return query
    return None


def whole_free_entry(state: LogState, annotator_id: int, now: datetime) -> PoolEntry | None:
    for entry in whole_pool(state, now):
        if not entry.labelled_by(annotator_id) and len(entry.labels) + len(entry.holders) < state.session.redundancy:
            return entry
    return None


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def store(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Store]:
    """One database for every example (each makes its own session)."""
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path_factory.mktemp('live') / 'labels.sqlite'}"
    else:
        url = fresh_postgres(postgres_url())
    opened = Store(url)
    yield opened
    opened.close()


# ---------------------------------------------------------------------------------- the comparison
def _entries(pool: list[PoolEntry]) -> list[tuple[int, list[int], list[int]]]:
    return [(e.query.id, [a.id for a in e.labels], [h.query_id for h in e.holders]) for e in pool]


def _id(record: QueryRecord | PoolEntry | AnswerRecord | None) -> int | None:
    if record is None:
        return None
    return record.query.id if isinstance(record, PoolEntry) else record.id


def assert_same_decisions(live: LiveState, whole: LogState, people: list[int], now: datetime) -> None:
    assert live.revision == whole.revision
    assert live.n_answers == len(whole.answers)
    assert _id(live.last_answer) == _id(whole.answers[-1] if whole.answers else None)
    assert _entries(live.pool(now)) == _entries(whole_pool(whole, now))
    assert live.complete == whole_complete(whole)
    assert live.has_room() == whole_has_room(whole, now)
    for person in people:
        assert _id(live.held_by(person, now)) == _id(whole_held_by(whole, person, now))
        assert _id(live.free_entry(person, now)) == _id(whole_free_entry(whole, person, now))
    # The whole log's own methods now go through LiveState: the same answers.
    assert _entries(whole.pool(now)) == _entries(whole_pool(whole, now))
    assert whole.complete == whole_complete(whole)


def assert_same_learner_log(read: LearnerLog, whole: LogState) -> None:
    reference = whole.learner_log
    assert read.revision == reference.revision == whole.revision
    assert [q.id for q in read.pool_queries] == [q.id for q in reference.pool_queries]
    assert [a.id for a in read.answers] == [a.id for a in reference.answers]
    assert read.answer_pool_queries == reference.answer_pool_queries
    assert read.event_keys == reference.event_keys
    assert (read.complete, read.room()) == (whole.live().complete, whole.live().room())


def assert_within_pool_and_budget(live: LiveState) -> None:
    session = live.session
    outstanding = sum(session.redundancy - len(live.labels[query.id]) for query in live.wanting)
    assert len(live.wanting) <= session.pool_size
    assert live.n_answers + outstanding <= session.budget


steps = st.lists(
    st.tuples(
        st.sampled_from(["top-up", "late top-up", "visit", "answer", "answer lapsed", "undo", "wait"]),
        st.integers(0, PEOPLE - 1),
        st.integers(0, 9),
    ),
    min_size=1,
    max_size=30,
)


@settings(max_examples=15, deadline=None)
@hypothesis.given(
    pool_size=st.integers(1, 4),
    redundancy=st.integers(1, 3),
    budget=st.integers(1, 8),
    history=steps,
)
def test_the_narrowed_read_decides_as_the_whole_log(
    store: Store, pool_size: int, redundancy: int, budget: int, history: list[tuple[str, int, int]]
) -> None:
    session = store.sessions.create(
        name=f"s{next(_names)}",
        domain="tiny",
        policy="random",
        budget=budget,
        problem_seed=0,
        learner_seed=1,
        n_samples=10,
        learner_fingerprint="f" * 64,
        pool_size=pool_size,
        redundancy=redundancy,
        assignment_timeout=TIMEOUT,
    )
    people = [store.sessions.add_annotator(session.id, f"p{n}", None).id for n in range(PEOPLE)]
    log = store.log
    now = datetime(2026, 12, 22, 9, 0, tzinfo=UTC)
    earlier = log.learner_log(session.id)  # the log a slow learner chose given
    last_change = 0  # the revision of the last top-up or undo
    for action, who, value in history:
        person = people[who]
        whole = log.state(session.id)
        batch = [(value, (value + 1 + who) % 10), ((value + 2) % 10, (value + 5) % 10)][: 1 + value % 2]
        if action in ("top-up", "late top-up"):
            basis = whole.learner_log if action == "top-up" else earlier
            stored = log.add_top_ups(basis, batch, now)
            expected = basis.room() >= len(batch) and last_change <= basis.revision
            assert (stored is not None) == expected  # all or none
            if action == "top-up":
                assert expected == (whole.room() >= len(batch))
            if stored is not None:
                last_change = stored[0].revision
                assert {q.given_revision for q in stored} == {basis.revision}
                assert {q.step for q in stored} == {len(basis.answers)}
        elif action == "visit":
            log.assign(session.id, person, now)
        elif action in ("answer", "answer lapsed"):
            mine = [(a, q) for a, q, given in whole.assignments if a.annotator_id == person and given is None]
            if mine:
                _, query = mine[-1] if action == "answer" else mine[0]
                with contextlib.suppress(StaleQueryError):  # lapsed and labelled by others meanwhile
                    log.record_answer(session.id, person, query.id, query.items[value % 2], now)
        elif action == "undo":
            if whole.answers:
                last = whole.answers[-1]
                undoer = last.annotator_id if value % 2 else person  # its own annotator, or anyone
                with contextlib.suppress(StaleUndoError):  # not this person's answer
                    log.record_undo(session.id, undoer, last.id, now)
                    last_change = log.live(session.id).revision
        else:
            now += timedelta(seconds=10 * value)  # up to 90 s: assignments of 60 s lapse
            earlier = log.learner_log(session.id)
        whole = log.state(session.id)
        assert_same_decisions(log.live(session.id), whole, people, now)
        assert_same_learner_log(log.learner_log(session.id), whole)
        assert_within_pool_and_budget(log.live(session.id))


def test_a_server_reads_again_once_another_wrote(store: Store) -> None:
    """Each server keeps the live state it last read, named by the session's revision: another server's write
    moves the revision, so the first reads again (and decides its next write on the state read under the lock)."""
    session = store.sessions.create(
        name=f"s{next(_names)}",
        domain="tiny",
        policy="random",
        budget=4,
        problem_seed=0,
        learner_seed=1,
        n_samples=10,
        learner_fingerprint="f" * 64,
        pool_size=1,
    )
    ann, ben = (store.sessions.add_annotator(session.id, name, None).id for name in ("ann", "ben"))
    other = Store(store.url)  # a second server on the same database
    try:
        store.log.add_top_ups(store.log.learner_log(session.id), [(0, 1)])
        held = store.log.assign(session.id, ann).query
        assert held is not None
        assert other.log.assign(session.id, ben).status == "wait"  # the one query is ann's
        before = store.log.live(session.id)
        other.log.record_answer(session.id, ann, held.id, 1)  # ann's answer reaches the other server
        after = store.log.live(session.id)
        assert (before.n_answers, after.n_answers) == (0, 1)
        assert after.revision > before.revision
        assert store.log.assign(session.id, ben).status == "wait"  # no query wants a label: the learner's turn
        other.log.add_top_ups(other.log.learner_log(session.id), [(2, 3)])
        given = store.log.assign(session.id, ben)  # decided on the state with the other server's top-up
        assert given.query is not None
        assert given.query.items == (2, 3)
    finally:
        other.close()
