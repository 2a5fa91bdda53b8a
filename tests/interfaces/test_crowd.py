"""Crowd sessions: a pool of pending queries, assignments that lapse, k labels per query, exact replay of the log.

The clock is injected (:class:`Clock`): no test sleeps or reads the time. The reference learners are
:class:`~alignpref.learner.Learner` objects told the same events directly (``ask(P + 1)`` for a top-up).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
import tiny_problems
from labeling_helpers import preferred
from sqlalchemy import delete

from alignpref.errors import InvalidInputError
from alignpref.interfaces.session import Labeling, Progress
from alignpref.interfaces.store import StaleQueryError, StaleUndoError, Store, snapshots
from alignpref.learner import Learner
from alignpref.problems import learner_for
from alignpref.response import ABOUT_EQUAL, FeedbackSpec, WeakComparison, response_model

DOMAIN = "tiny_problems:feature_problem"
WEIGHTS = np.array([0.6, 0.5, -0.4, 0.5])
SAMPLES = 100


class Clock:
    """A clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = datetime(2026, 12, 15, 9, 0, tzinfo=UTC)

    def __call__(self) -> datetime:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += timedelta(seconds=seconds)


def crowd(
    store: Store,
    people: int,
    *,
    pool_size: int = 3,
    redundancy: int = 1,
    budget: int = 12,
    feedback: FeedbackSpec = "choice",
    timeout: int = 60,
    policy: str = "mutual_information",
) -> tuple[Labeling, Clock, int, list[int]]:
    clock = Clock()
    labeling = Labeling(store, clock=clock)
    session = labeling.create_session(
        "crowd",
        DOMAIN,
        policy,
        budget,
        learner_seed=7,
        n_samples=SAMPLES,
        feedback=feedback,
        pool_size=pool_size,
        redundancy=redundancy,
        assignment_timeout=timeout,
    )
    annotators = [store.sessions.add_annotator(session.id, f"person-{n}", None).id for n in range(people)]
    return labeling, clock, session.id, annotators


def reference_learner(feedback: FeedbackSpec = "choice", policy: str = "mutual_information") -> Learner:
    problem = dataclasses.replace(tiny_problems.feature_problem(0), feedback=response_model(feedback))
    return learner_for(problem, policy, n_samples=SAMPLES, random_state=7)


def choice(query: tuple[int, ...]) -> int:
    return preferred(tiny_problems.feature_problem(0), np.array(query), WEIGHTS)


def assigned(progress: Progress) -> tuple[int, ...]:
    assert progress.query is not None, progress
    return progress.query.items


def test_two_annotators_get_different_queries_chosen_jointly(database: str) -> None:
    labeling, _, session_id, (ann, ben) = crowd(Store(database), 2)
    first = labeling.progress_for(session_id, ann)
    second = labeling.progress_for(session_id, ben)
    assert assigned(first) != assigned(second)
    assert first.query.id != second.query.id
    # The same annotator keeps their assignment until they answer it.
    assert labeling.progress_for(session_id, ann).query == first.query
    reference = reference_learner()
    assert tuple(reference.ask(1)[-1]) == assigned(first)
    assert tuple(reference.ask(2)[-1]) == assigned(second)  # the second chosen given the first as pending


def test_answers_are_absorbed_as_they_arrive_in_any_order(sqlite_database: str) -> None:
    labeling, _, session_id, people = crowd(Store(sqlite_database), 3)
    shown = {person: assigned(labeling.progress_for(session_id, person)) for person in people}
    assert len(set(shown.values())) == 3
    reference = reference_learner()
    np.testing.assert_array_equal(reference.ask(3), np.array([shown[p] for p in people]))
    for person in (people[2], people[0]):  # the newest pool query first
        query = labeling.progress_for(session_id, person).query
        labeling.store.log.record_answer(session_id, person, query.id, choice(query.items), labeling.clock())
        reference.tell(np.array(query.items), choice(query.items))
    estimate = labeling.estimate(session_id)
    assert estimate.n_answers == 2
    np.testing.assert_allclose(estimate.mean, reference.belief().mean())
    # The pool has room for two more: the next annotator's query is a top-up given the one still pending.
    nxt = labeling.progress_for(session_id, people[0])
    assert assigned(nxt) == tuple(reference.ask(2)[-1])


def test_redundancy_gives_one_query_to_distinct_annotators_never_twice_to_one(database: str) -> None:
    labeling, _, session_id, (ann, ben, cat) = crowd(Store(database), 3, pool_size=1, redundancy=2)
    a, b = labeling.progress_for(session_id, ann), labeling.progress_for(session_id, ben)
    assert assigned(a) == assigned(b)
    assert a.query.id != b.query.id  # two assignments of one pool query
    c = labeling.progress_for(session_id, cat)
    assert c.query is None
    assert c.waiting

    after = labeling.answer(session_id, ann, a.query.id, assigned(a)[0])
    assert after.query is None
    assert after.waiting
    with pytest.raises(StaleQueryError, match="answered that query already"):
        labeling.answer(session_id, ann, a.query.id, assigned(a)[0])

    done = labeling.answer(session_id, ben, b.query.id, assigned(b)[1])
    reference = reference_learner()
    first = reference.ask()
    reference.tell(first, assigned(a)[0])
    reference.tell(first, assigned(b)[1])  # each label one observation
    assert assigned(done) == tuple(reference.ask(1)[-1])
    np.testing.assert_allclose(labeling.estimate(session_id).mean, reference.belief().mean())
    assert labeling.progress_for(session_id, cat).query.items == assigned(done)


def test_an_assignment_lapses_and_its_query_goes_to_someone_else(database: str) -> None:
    labeling, clock, session_id, (ann, cat, ben) = crowd(Store(database), 3, pool_size=2, timeout=60)
    held = labeling.progress_for(session_id, ann).query
    labeling.progress_for(session_id, cat)
    assert labeling.progress_for(session_id, ben).waiting
    clock.advance(59)
    assert labeling.progress_for(session_id, ben).waiting
    labeling.progress_for(session_id, cat)  # cat comes back and keeps their assignment
    clock.advance(1)  # ann's and cat's assignments lapse
    taken = labeling.progress_for(session_id, ben).query
    assert taken.items == held.items
    assert taken.id != held.id
    # ann, back late, answers the lapsed assignment: the query still needs its label, so it is taken...
    labeling.answer(session_id, ann, held.id, held.items[0])
    # ...and ben's answer to it is refused.
    with pytest.raises(StaleQueryError, match="has all the answers it needs"):
        labeling.answer(session_id, ben, taken.id, taken.items[0])
    assert [a.annotator_id for a in labeling.store.log.state(session_id).answers] == [ann]


def test_a_lapsed_answer_is_refused_once_someone_else_answered(sqlite_database: str) -> None:
    labeling, clock, session_id, (ann, cat, ben) = crowd(Store(sqlite_database), 3, pool_size=2, timeout=60)
    held = labeling.progress_for(session_id, ann).query
    labeling.progress_for(session_id, cat)
    clock.advance(61)
    taken = labeling.progress_for(session_id, ben).query
    labeling.answer(session_id, ben, taken.id, taken.items[1])
    with pytest.raises(StaleQueryError, match="has all the answers it needs"):
        labeling.answer(session_id, ann, held.id, held.items[0])
    with pytest.raises(StaleQueryError, match="not yours to answer"):
        labeling.answer(session_id, ann, labeling.progress_for(session_id, ben).query.id, 0)


def test_a_lapsed_answer_is_taken_with_redundancy_while_labels_are_missing(sqlite_database: str) -> None:
    labeling, clock, session_id, (ann, ben, cat) = crowd(
        Store(sqlite_database), 3, pool_size=1, redundancy=2, timeout=60
    )
    a = labeling.progress_for(session_id, ann).query
    labeling.progress_for(session_id, ben)
    clock.advance(120)  # both lapse; cat takes one of the two places
    c = labeling.progress_for(session_id, cat).query
    assert c.items == a.items
    labeling.answer(session_id, ann, a.id, a.items[0])  # lapsed, but a label is still missing
    labeling.answer(session_id, cat, c.id, c.items[1])
    answers = labeling.store.log.state(session_id).answers
    assert [(x.annotator_id, x.query.items) for x in answers] == [(ann, a.items), (cat, a.items)]


def test_one_query_at_a_time_is_the_pool_of_one(sqlite_database: str) -> None:
    """One path (issue 23.1): pool 1 and 1 label per query give the queries of one learner, one person at a time."""
    store = Store(sqlite_database)
    labeling, _, session_id, (ann, ben) = crowd(store, 2, pool_size=1, redundancy=1)
    reference = reference_learner()
    for turn in range(4):
        person, other = (ann, ben) if turn % 2 == 0 else (ben, ann)
        progress = labeling.progress_for(session_id, person)
        assert labeling.progress_for(session_id, other).waiting  # the one query is with ``person``
        asked = reference.ask()
        assert assigned(progress) == tuple(asked)
        labeling.answer(session_id, person, progress.query.id, choice(progress.query.items))
        reference.tell(asked, choice(progress.query.items))
        labeling.clock.advance(61)  # type: ignore[attr-defined]  # ``person`` was given the next query: it lapses
    state = store.log.state(session_id)
    assert [q.items for q in state.pool_queries][:4] == [a.query.items for a in state.answers]
    np.testing.assert_array_equal(labeling.learner(session_id).belief().samples, reference.belief().samples)


def run_campaign(labeling: Labeling, clock: Clock, session_id: int, people: list[int], reference: Learner) -> None:
    """Annotators come and go in a fixed order; the reference learner is told the same events as they happen."""
    seen: set[int] = set()

    def visit(person: int) -> Progress:
        progress = labeling.progress_for(session_id, person)
        pool = labeling.store.log.state(session_id).pool_queries
        for added in pool:
            if added.id not in seen:  # a top-up: the reference asks one more given its pending ones
                seen.add(added.id)
                assert tuple(reference.ask(len(reference.pending_) + 1)[-1]) == added.items
        return progress

    def give(person: int) -> None:
        progress = visit(person)
        query = progress.query
        labeling.answer(session_id, person, query.id, choice(query.items))
        reference.tell(np.array(query.items), choice(query.items))

    a, b, c = people
    visit(a)
    visit(b)
    give(b)
    visit(c)
    clock.advance(120)  # a's assignment lapses
    give(c)
    give(a)
    give(b)
    visit(c)


def test_replay_after_a_restart_gives_the_same_pool_and_posterior(database: str) -> None:
    labeling, clock, session_id, people = crowd(Store(database), 3, pool_size=3, budget=20)
    reference = reference_learner()
    run_campaign(labeling, clock, session_id, people, reference)
    live = labeling.learner(session_id)
    np.testing.assert_array_equal(live.pending_, reference.pending_)
    np.testing.assert_array_equal(live.belief().samples, reference.belief().samples)
    np.testing.assert_array_equal(live.belief().weights, reference.belief().weights)
    for keep_snapshots in (True, False):
        store = Store(database)
        if not keep_snapshots:
            with store.engine.begin() as connection:
                connection.execute(delete(snapshots))
        resumed = Labeling(store, clock=clock).learner(session_id)
        np.testing.assert_array_equal(resumed.pending_, reference.pending_)
        np.testing.assert_array_equal(resumed.belief().samples, reference.belief().samples)
        np.testing.assert_array_equal(resumed.belief().weights, reference.belief().weights)
    # The resumed session goes on with the top-up the uninterrupted learner would add.
    resumed_labeling = Labeling(Store(database), clock=clock)
    state = resumed_labeling.store.log.state(session_id)
    assert state.pool_queries[-1].items == tuple(reference.pending_[-1])


def test_undo_withdraws_the_last_answer_and_the_top_ups_chosen_given_it(database: str) -> None:
    labeling, _, session_id, (ann, ben, cat) = crowd(Store(database), 3, pool_size=3)
    a = labeling.progress_for(session_id, ann).query
    before = [q.items for q in labeling.store.log.state(session_id).pool_queries]  # chosen before any answer
    assert len(before) == 3
    after = labeling.answer(session_id, ann, a.id, a.items[0])  # ann gets the next pooled query at once
    assert after.query.items == before[1]
    added = labeling.store.log.state(session_id).pool_queries[-1]  # the learner's top-up given the answer
    assert added.given_revision >= after.last_answer.revision
    assert labeling.progress_for(session_id, ben).query.items == before[2]
    c = labeling.progress_for(session_id, cat).query
    assert c.items == added.items
    undone = labeling.undo(session_id, ann, after.last_answer.id)
    assert undone.query.items == a.items
    assert undone.n_answers == 0
    state = labeling.store.log.state(session_id)
    assert [q.items for q in state.pool_queries] == before  # the top-up chosen given the answer is withdrawn
    with pytest.raises(StaleQueryError, match="withdrawn by an undo"):
        labeling.answer(session_id, cat, c.id, c.items[0])
    # The learner is the one before the answer: its pool is the three first queries.
    reference = reference_learner()
    reference.ask(3)
    np.testing.assert_array_equal(labeling.learner(session_id).pending_, reference.pending_)


def test_undo_is_refused_once_someone_answered_after(sqlite_database: str) -> None:
    labeling, _, session_id, (ann, ben) = crowd(Store(sqlite_database), 2)
    a = labeling.progress_for(session_id, ann).query
    b = labeling.progress_for(session_id, ben).query
    mine = labeling.answer(session_id, ann, a.id, a.items[0]).last_answer
    labeling.answer(session_id, ben, b.id, b.items[0])
    with pytest.raises(StaleUndoError, match="yours is no longer the latest"):
        labeling.undo(session_id, ann, mine.id)
    # ann trying ben's answer learns nothing about ben (issue 22.13): the same words.
    with pytest.raises(StaleUndoError, match="yours is no longer the latest") as refused:
        labeling.undo(session_id, ann, labeling.store.log.state(session_id).answers[-1].id)
    assert "another" not in str(refused.value)


def test_a_pool_of_weak_comparisons_is_labelled_and_replayed(database: str) -> None:
    labeling, _, session_id, people = crowd(Store(database), 3, feedback={"model": "weak", "delta": 0.2})
    queries = [labeling.progress_for(session_id, person).query for person in people]
    reference = reference_learner({"model": "weak", "delta": 0.2})
    np.testing.assert_array_equal(reference.ask(3), np.array([q.items for q in queries]))
    given = [ABOUT_EQUAL, queries[1].items[1], ABOUT_EQUAL]
    for person, query, answer in zip(people, queries, given, strict=True):
        labeling.answer(session_id, person, query.id, answer)
        reference.tell(np.array(query.items), answer)
    assert isinstance(labeling.store.sessions.get(session_id).response_model, WeakComparison)
    resumed = Labeling(Store(database)).learner(session_id)
    np.testing.assert_array_equal(resumed.belief().samples, reference.belief().samples)
    np.testing.assert_array_equal(resumed.belief().weights, reference.belief().weights)


@pytest.mark.parametrize(("budget", "labels"), [(3, 2), (4, 4), (5, 4)])
def test_no_query_is_left_short_of_its_labels(sqlite_database: str, budget: int, labels: int) -> None:
    """Issue 22.4: budget 3, 2 labels per query and a pool of 2 ended with one query at 1 label of 2."""
    labeling, _, session_id, (ann, ben) = crowd(Store(sqlite_database), 2, pool_size=2, redundancy=2, budget=budget)
    for _ in range(budget):
        for person in (ann, ben):
            progress = labeling.progress_for(session_id, person)
            if progress.query is not None:
                labeling.answer(session_id, person, progress.query.id, progress.query.items[0])
    final = labeling.progress_for(session_id, ann)
    assert final.complete
    assert final.query is None
    assert not final.waiting
    assert final.n_answers == labels  # the budget counts labels; a query that would not get all its labels is not asked
    state = labeling.store.log.state(session_id)
    per_query = {query.id: 0 for query in state.pool_queries}
    pool_of = {assignment.query_id: assignment.pool_query_id for assignment, _, _ in state.assignments}
    for answer in state.answers:
        per_query[pool_of[answer.query.id]] += 1
    assert set(per_query.values()) == {2}  # every query asked got both its labels


@pytest.mark.parametrize(
    ("setting", "value", "message"),
    [
        ("pool_size", 0, "pool_size: must be >= 1, got 0"),
        ("pool_size", 101, "pool_size: must be at most 100"),
        ("pool_size", 67, "pool_size: must be at most the 66 candidate queries"),
        ("redundancy", 0, "redundancy: must be >= 1, got 0"),
        ("redundancy", 21, "redundancy: must be at most 20"),
        ("assignment_timeout", 9, "assignment_timeout: must be >= 10, got 9"),
        ("assignment_timeout", 10**7, "assignment_timeout: must be at most 604800"),
    ],
)
def test_crowd_settings_are_checked(sqlite_database: str, setting: str, value: int, message: str) -> None:
    labeling = Labeling(Store(sqlite_database))
    with pytest.raises(InvalidInputError, match=message):
        labeling.create_session("s", DOMAIN, "random", 5, **{setting: value})


def test_the_label_command_creates_a_crowd_session_and_refuses_other_settings_on_resume(tmp_path) -> None:
    from click.testing import CliRunner

    from alignpref.cli import main

    database = tmp_path / "labels.sqlite"
    common = ["label", DOMAIN, "--session", "c", "--db", str(database), "--samples", "50", "--budget", "4"]
    runner = CliRunner()
    first = runner.invoke(
        main, [*common, "--pool-size", "3", "--redundancy", "2", "--assignment-timeout", "30"], input="1q"
    )
    assert first.exit_code in (0, 130), first.output
    session = Store(database).sessions.by_name("c")
    assert (session.pool_size, session.redundancy, session.assignment_timeout) == (3, 2, 30)
    refused = runner.invoke(main, [*common, "--pool-size", "4"], input="q")
    assert refused.exit_code == 2
    assert "was created with --pool-size 3, not 4" in refused.output
    bad = runner.invoke(main, [*common, "--session", "d", "--redundancy", "0"])
    assert bad.exit_code == 2
    assert "--redundancy" in bad.output


def assert_live_and_resumed_learners_are(
    reference: Learner, labeling: Labeling, database: str, session_id: int, clock: Clock
) -> None:
    """The session's learner, live and resumed in a new process (from its snapshots, then with every snapshot
    deleted), has the reference learner's pending queries and posterior, bit for bit."""
    live = labeling.learner(session_id)
    for keep_snapshots in (True, False):
        if not keep_snapshots:
            with labeling.store.engine.begin() as connection:
                connection.execute(delete(snapshots))
        resumed = Labeling(Store(database), clock=clock).learner(session_id)
        for learner in (live, resumed):
            np.testing.assert_array_equal(learner.pending_, reference.pending_)
            np.testing.assert_array_equal(learner.belief().samples, reference.belief().samples)
            np.testing.assert_array_equal(learner.belief().weights, reference.belief().weights)


def test_a_top_up_chosen_while_an_answer_arrived_replays_at_its_place_in_the_log(
    database: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The learner works in the background: a top-up records the log it was chosen given, answers may come after."""
    store = Store(database)
    labeling, clock, session_id, (ann, ben) = crowd(store, 2, pool_size=2, policy="loglikelihood", budget=6)
    held = labeling.progress_for(session_id, ann).query  # the pool's two first queries are chosen
    assert held is not None
    given = held.items[0]
    add_top_ups = store.log.add_top_ups
    arrived = []

    def answer_meanwhile(log, batch, when=None):
        if not arrived:  # ann answers while the learner chooses the top-up after ben's answer
            arrived.append(store.log.record_answer(session_id, ann, held.id, given, clock()).answer)
        return add_top_ups(log, batch, when)

    b = labeling.progress_for(session_id, ben).query
    monkeypatch.setattr(store.log, "add_top_ups", answer_meanwhile)
    labeling.answer(session_id, ben, b.id, b.items[1])
    monkeypatch.undo()
    top_up = store.log.state(session_id).pool_queries[2]
    assert top_up.given_revision < arrived[0].revision < top_up.revision  # chosen before ann's answer, stored after
    reference = reference_learner(policy="loglikelihood")
    reference.ask(2)
    reference.tell(np.array(b.items), b.items[1])
    assert tuple(reference.ask(2)[-1]) == top_up.items  # given ben's answer only
    reference.tell(np.array(held.items), given)
    after_both = store.log.state(session_id).pool_queries[3]  # the pool had room again: a top-up given both answers
    assert after_both.given_revision > arrived[0].revision
    assert tuple(reference.ask(2)[-1]) == after_both.items
    assert_live_and_resumed_learners_are(reference, labeling, database, session_id, clock)


def test_a_pool_of_rankings_with_two_labels_each_is_replayed(sqlite_database: str) -> None:
    labeling, _, session_id, (ann, ben) = crowd(
        Store(sqlite_database), 2, pool_size=2, redundancy=2, feedback="ranking"
    )
    reference = reference_learner("ranking")
    seen: set[int] = set()

    def mirror_top_ups() -> None:
        for added in labeling.store.log.state(session_id).pool_queries:
            if added.id not in seen:
                seen.add(added.id)
                assert added.items == tuple(reference.ask(len(reference.pending_) + 1)[-1])

    for person, flip in ((ann, False), (ben, True), (ann, False), (ben, False)):
        query = labeling.progress_for(session_id, person).query
        mirror_top_ups()
        ranking = tuple(reversed(query.items)) if flip else query.items
        labeling.answer(session_id, person, query.id, ranking)  # told, then the annotator's next query
        reference.tell(np.array(query.items), ranking)
        mirror_top_ups()
    answers = labeling.store.log.state(session_id).answers
    assert [a.ranking for a in answers][:2] == [answers[0].query.items, tuple(reversed(answers[0].query.items))]
    resumed = Labeling(Store(sqlite_database)).learner(session_id)
    np.testing.assert_array_equal(resumed.pending_, reference.pending_)
    np.testing.assert_array_equal(resumed.belief().weights, reference.belief().weights)


@pytest.mark.parametrize("redundancy", [1, 2])
def test_an_answers_next_assignment_is_decided_on_the_state_a_fresh_read_gives(database: str, redundancy: int) -> None:
    """record_answer decides the next assignment on the state under its lock plus its answer, not on a second read."""
    store = Store(database)
    labeling, clock, session_id, people = crowd(store, 3, pool_size=3, redundancy=redundancy, budget=8)
    for turn in range(6):
        person = people[turn % 3]
        query = labeling.progress_for(session_id, person).query
        if query is None:
            continue
        recorded = store.log.record_answer(session_id, person, query.id, query.items[0], clock())
        before_next = recorded.next.state
        fresh = store.log.live(session_id)
        given = recorded.next.query
        unanswered = [(a.query_id, q.id) for a, q in fresh.unanswered]
        if given is not None and given.id not in [q.id for _, q in before_next.unanswered]:
            unanswered = [row for row in unanswered if row[1] != given.id]  # the assignment this write made
        assert [(a.query_id, q.id) for a, q in before_next.unanswered] == unanswered
        assert before_next.n_answers == fresh.n_answers
        assert before_next.last_answer.id == fresh.last_answer.id
        assert [q.id for q in before_next.wanting] == [q.id for q in fresh.wanting]
        assert {k: [a.id for a in v] for k, v in before_next.labels.items()} == {
            k: [a.id for a in v] for k, v in fresh.labels.items()
        }
        assert before_next.revision == fresh.revision
        assert before_next.complete == fresh.complete
        labeling.catch_up(session_id)
        clock.advance(1)


@pytest.mark.parametrize(
    ("feedback", "redundancy"),
    [("choice", 1), ("choice", 2), ({"model": "weak", "delta": 0.2}, 1), ("ranking", 2)],
    ids=["choice-1", "choice-2", "weak-1", "ranking-2"],
)
def test_a_top_up_of_several_places_replays_exactly(
    sqlite_database: str, feedback: FeedbackSpec, redundancy: int
) -> None:
    """Answers that free several places before the learner looks are topped up in one batch, asked together
    (the last ``m`` of ``ask(P + m)``); replay asks the batch again, also with every snapshot deleted."""
    store = Store(sqlite_database)
    labeling, clock, session_id, people = crowd(
        store, 4, pool_size=3, redundancy=redundancy, budget=16, feedback=feedback
    )
    model = response_model(feedback)

    def answer_of(items: tuple[int, ...]) -> object:
        return items if model.name == "ranking" else items[1]

    for _ in range(4):  # every person answers, then the learner looks once: the freed places in one batch
        for person in people:
            query = labeling.store.log.assign(session_id, person, clock()).query
            if query is not None:
                store.log.record_answer(session_id, person, query.id, answer_of(query.items), clock())
        labeling.catch_up(session_id)
        clock.advance(1)
    state = store.log.state(session_id)
    sizes = Counter(query.revision for query in state.pool_queries)
    assert max(sizes.values()) >= 2
    assert len([size for size in sizes.values() if size >= 2]) >= 2  # batches beyond the first pool
    # The reference: a plain learner asked each stored batch at once and told each answer, in log order.
    reference = reference_learner(feedback)
    events = sorted(
        [*state.pool_queries, *state.answers],
        key=lambda e: e.given_revision + 0.5 if hasattr(e, "given_revision") else float(e.revision),
    )
    n = 0
    while n < len(events):
        event = events[n]
        if hasattr(event, "given_revision"):
            batch = [e for e in events[n:] if getattr(e, "revision", None) == event.revision and hasattr(e, "items")]
            asked = reference.ask(len(reference.pending_) + len(batch))[-len(batch) :]
            assert [tuple(q) for q in asked] == [e.items for e in batch]
            n += len(batch)
        else:
            reference.tell(np.array(event.query.items), event.answer)
            n += 1
    assert_live_and_resumed_learners_are(reference, labeling, sqlite_database, session_id, clock)
