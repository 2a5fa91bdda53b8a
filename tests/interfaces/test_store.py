"""The labeling database on SQLite and PostgreSQL: constraints, locking, undo as an event, exports."""

from __future__ import annotations

import dataclasses
import multiprocessing
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from alembic import command
from labeling_helpers import given_query
from sqlalchemy import func, select, text, update
from sqlalchemy.engine import make_url
from sqlalchemy.exc import IntegrityError

from alignpref.errors import InvalidInputError, StateError
from alignpref.interfaces import migrations
from alignpref.interfaces.store import (
    SCHEMA_VERSION,
    StaleQueryError,
    StaleUndoError,
    Store,
    answers,
    database_url,
    operator_sessions,
    queries,
    sessions,
    store_info,
    undos,
)


def store_now() -> datetime:
    return datetime.now(UTC)


def new_session(store: Store, name: str = "s", pool_size: int = 1) -> int:
    record = store.sessions.create(
        name=name,
        domain="tiny",
        policy="random",
        budget=5,
        problem_seed=0,
        learner_seed=1,
        n_samples=10,
        learner_fingerprint="f" * 64,
        pool_size=pool_size,
    )
    return record.id


def test_database_url_takes_paths_and_urls(tmp_path: Path) -> None:
    assert database_url(tmp_path / "a.sqlite") == f"sqlite:///{tmp_path / 'a.sqlite'}"
    assert database_url("postgresql+psycopg://u:p@127.0.0.1/db") == "postgresql+psycopg://u:p@127.0.0.1/db"
    with pytest.raises(InvalidInputError, match="database"):
        database_url("not a url://x")
    with pytest.raises(InvalidInputError, match="in-memory"):
        Store("sqlite://")


def test_sqlite_uses_wal_foreign_keys_and_full_sync(sqlite_database: str) -> None:
    store = Store(sqlite_database)
    with store.engine.connect() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert conn.execute(text("PRAGMA synchronous")).scalar() == 2
    with pytest.raises(IntegrityError), store.engine.begin() as conn:
        conn.execute(answers.insert().values(query_id=999, annotator_id=999, choice=0, answered_at=store_now()))


def test_password_is_hidden_from_messages(store: Store) -> None:
    password = make_url(store.url).password
    assert password is None or f":{password}@" not in store.display_url


def test_schema_version_is_checked(sqlite_database: str) -> None:
    store = Store(sqlite_database)
    with store.engine.begin() as conn:
        conn.execute(update(store_info).where(store_info.c.key == "schema_version").values(value="999"))
    with pytest.raises(StateError, match="schema version 999"):
        Store(sqlite_database)


def test_a_version_1_database_is_upgraded_in_place_and_keeps_its_data(database: str) -> None:
    store = Store(database)
    with store.engine.begin() as conn:  # what alignpref with schema version 1 made, before Alembic
        command.downgrade(migrations.config(conn), "2")
        conn.execute(
            text(
                "INSERT INTO sessions (name, domain, policy, budget, problem_seed, learner_seed, n_samples, "
                "learner_fingerprint, revision, created_at) VALUES ('old', 'tiny', 'random', 5, 0, 1, 10, :f, 0, "
                "CURRENT_TIMESTAMP)"
            ),
            {"f": "f" * 64},
        )
    operator_sessions.drop(store.engine)
    with store.engine.begin() as conn:
        conn.execute(text("DROP TABLE alembic_version"))
        conn.execute(update(store_info).where(store_info.c.key == "schema_version").values(value="1"))
    store.close()

    upgraded = Store(database)
    assert upgraded.logins.get_setting("schema_version") == SCHEMA_VERSION
    old = upgraded.sessions.by_name("old")
    assert old is not None
    assert (old.budget, old.pool_size, old.redundancy) == (5, 1, 1)
    upgraded.logins.add_operator_session("b" * 64, timedelta(hours=1))
    assert upgraded.logins.operator_session("b" * 64) is not None
    assert Store(database).logins.get_setting("schema_version") == SCHEMA_VERSION  # and opens again as it is


def test_session_names_are_unique(store: Store) -> None:
    new_session(store, "same")
    with pytest.raises(InvalidInputError, match="'same' already exists"):
        new_session(store, "same")


def test_an_answer_must_be_an_option_of_the_annotators_query_and_is_taken_once(store: Store) -> None:
    session_id = new_session(store)
    alice = store.sessions.add_annotator(session_id, "alice", "a" * 64)
    bob = store.sessions.add_annotator(session_id, "bob", None)
    query = given_query(store, session_id, alice.id, [3, 7])
    with pytest.raises(InvalidInputError, match=r"answer: item 5 is not in the query \[3, 7\]"):
        store.log.record_answer(session_id, alice.id, query.id, 5)
    with pytest.raises(StaleQueryError, match="not yours to answer"):
        store.log.record_answer(session_id, bob.id, query.id, 7)
    recorded = store.log.record_answer(session_id, alice.id, query.id, 7)
    assert recorded.next.status == "wait"  # the pool has nothing else for alice
    with pytest.raises(StaleQueryError, match="answered that query already"):
        store.log.record_answer(session_id, alice.id, query.id, 3)
    state = store.log.state(session_id)
    assert [(a.query.items, a.choice) for a in state.answers] == [((3, 7), 7)]
    assert state.pool(store_now()) == []  # its one label is in


def test_database_itself_refuses_a_second_answer_or_undo(store: Store) -> None:
    session_id = new_session(store)
    alice = store.sessions.add_annotator(session_id, "alice", None)
    query = given_query(store, session_id, alice.id, [0, 1])
    answer = store.log.record_answer(session_id, alice.id, query.id, 0).answer
    with pytest.raises(IntegrityError), store.engine.begin() as conn:  # bypassing the store's checks
        conn.execute(
            answers.insert().values(query_id=query.id, annotator_id=alice.id, choice=1, answered_at=store_now())
        )
    store.log.record_undo(session_id, alice.id, answer.id)
    with pytest.raises(IntegrityError), store.engine.begin() as conn:
        conn.execute(undos.insert().values(answer_id=answer.id, annotator_id=alice.id, undone_at=store_now()))
    with pytest.raises(IntegrityError), store.engine.begin() as conn:
        conn.execute(
            queries.insert().values(session_id=session_id, position=0, step=0, shown_items=[0, 1], shown_at=store_now())
        )


def test_a_top_up_is_stored_only_given_the_log_it_was_chosen_from(store: Store) -> None:
    session_id = new_session(store, pool_size=2)
    alice = store.sessions.add_annotator(session_id, "alice", None)
    start = store.log.learner_log(session_id)
    first = store.log.add_top_ups(start, [[0, 1]])
    assert first is not None
    assert first[0].given_revision == start.revision
    assert first[0].step == 0
    assert store.log.add_top_ups(start, [[0, 2]]) is None  # a top-up came since: choose again
    query = store.log.assign(session_id, alice.id).query
    assert query is not None
    before_answer = store.log.learner_log(session_id)
    answered = store.log.record_answer(session_id, alice.id, query.id, 1).answer
    second = store.log.add_top_ups(before_answer, [[2, 3]])  # an answer since is fine: it comes after
    assert second is not None
    assert (second[0].given_revision, second[0].step) == (before_answer.revision, 0)  # chosen before the answer
    after = store.log.learner_log(session_id)
    store.log.record_undo(session_id, alice.id, answered.id)
    assert store.log.add_top_ups(after, [[4, 5]]) is None  # an undo since: the log it read is not in force
    now_log = store.log.learner_log(session_id)
    assert store.log.add_top_ups(dataclasses.replace(now_log, revision=now_log.revision + 5), [[4, 5]]) is None  # none


def test_the_learner_log_read_since_the_last_reading_is_the_whole_log(store: Store) -> None:
    """Read as what came since the reading before, until an undo: then whole (the undone answer and the top-ups
    chosen given it leave the log)."""
    session_id = new_session(store, pool_size=2)
    alice = store.sessions.add_annotator(session_id, "alice", None)

    def assert_as_whole() -> None:
        fresh = Store(store.url)  # its first reading of the session: whole
        try:
            whole = fresh.log.learner_log(session_id)
        finally:
            fresh.close()
        read = store.log.learner_log(session_id)
        assert read.event_keys == whole.event_keys == store.log.state(session_id).learner_log.event_keys
        assert (read.answer_pool_queries, read.revision) == (whole.answer_pool_queries, whole.revision)

    assert_as_whole()
    first = given_query(store, session_id, alice.id, [0, 1])
    assert_as_whole()
    answered = store.log.record_answer(session_id, alice.id, first.id, 1).answer
    assert_as_whole()
    assert store.log.add_top_ups(store.log.learner_log(session_id), [[2, 3]]) is not None  # given the answer
    assert_as_whole()
    assert len(store.log.learner_log(session_id).events) == 3
    store.log.record_undo(session_id, alice.id, answered.id)  # withdraws the answer and the top-up given it
    assert_as_whole()
    assert [event.id for event in store.log.learner_log(session_id).events] == [
        store.log.state(session_id).pool_queries[0].id
    ]


def test_undo_is_an_event_and_gives_the_query_again(store: Store) -> None:
    session_id = new_session(store)
    alice = store.sessions.add_annotator(session_id, "alice", None)
    bob = store.sessions.add_annotator(session_id, "bob", None)
    with pytest.raises(StaleUndoError, match="yours is no longer the latest"):
        store.log.record_undo(session_id, alice.id, 1)
    first = given_query(store, session_id, alice.id, [0, 1])
    given = store.log.record_answer(session_id, alice.id, first.id, 1).answer
    added = store.log.add_top_ups(store.log.learner_log(session_id), [[2, 3]])  # chosen given the answer
    assert added is not None
    with pytest.raises(StaleUndoError, match="yours is no longer the latest"):
        store.log.record_undo(session_id, bob.id, given.id)
    again = store.log.record_undo(session_id, alice.id, given.id).query
    with pytest.raises(StaleUndoError, match="withdrawn already"):
        store.log.record_undo(session_id, alice.id, given.id)
    assert again is not None
    assert again.items == first.items
    assert again.step == 0
    state = store.log.state(session_id)
    assert state.answers == ()
    assert [q.items for q in state.pool_queries] == [(0, 1)]  # the top-up given the answer is withdrawn
    assert state.held_by(alice.id, store_now()) == again
    store.log.record_answer(session_id, alice.id, again.id, 0)
    log = store.log.answer_log(session_id)
    assert [(row.choice, row.annotator, row.undone_at is not None) for row in log] == [
        (1, "alice", True),
        (0, "alice", False),
    ]
    assert log[0].as_json()["undone"] is True
    assert log[0].as_json()["items"] == [0, 1]
    assert log[0].pool_query_id == log[1].pool_query_id  # both label the one pool query
    with store.engine.connect() as conn:  # nothing was deleted
        assert conn.scalar(select(func.count()).select_from(answers)) == 2
    summary = store.sessions.summaries()[0]
    assert (summary.n_answers, summary.n_annotators) == (1, 2)


def test_settings_round_trip(store: Store) -> None:
    assert store.logins.get_setting("operator_token_sha256") is None
    store.logins.set_setting("operator_token_sha256", "x")
    store.logins.set_setting("operator_token_sha256", "y")
    assert store.logins.get_setting("operator_token_sha256") == "y"


def test_snapshots_newest_first_and_the_first_stored_is_kept(store: Store) -> None:
    session_id = new_session(store)
    alice = store.sessions.add_annotator(session_id, "alice", None)
    ids = []
    for step in range(3):
        query = given_query(store, session_id, alice.id, [step, step + 1])
        ids.append(store.log.record_answer(session_id, alice.id, query.id, step).answer.id)
    store.snapshots.save([(ids[0], b"zero"), (ids[1], b"one")])
    store.snapshots.save([(ids[1], b"kept: first one wins"), (ids[2], b"two")])
    assert list(store.snapshots.newest_first(ids)) == [(2, b"two"), (1, b"one"), (0, b"zero")]
    store.snapshots.delete(ids[2])
    assert next(store.snapshots.newest_first(ids)) == (1, b"one")
    assert list(store.snapshots.newest_first([])) == []


# ------------------------------------------------------------ across processes
def _race_answer(url: str, session_id: int, annotator_id: int, query_id: int, choice: int, barrier, results) -> None:
    store = Store(url)
    barrier.wait()
    try:
        store.log.record_answer(session_id, annotator_id, query_id, choice)
        results.put("answered")
    except StaleQueryError:
        results.put("refused")


def _race_undo(url: str, session_id: int, annotator_id: int, answer_id: int, barrier, results) -> None:
    store = Store(url)
    barrier.wait()
    try:
        store.log.record_undo(session_id, annotator_id, answer_id)
        results.put("undone")
    except StateError:
        results.put("refused")


def _race_assign(url: str, session_id: int, annotator_id: int, barrier, results) -> None:
    store = Store(url)
    barrier.wait()
    query = store.log.assign(session_id, annotator_id).query
    results.put(None if query is None else query.items)


@pytest.mark.parametrize("redundancy", [1, 2])
def test_processes_racing_for_a_query_never_share_it_beyond_its_redundancy(
    store: Store, database: str, redundancy: int
) -> None:
    session_id = store.sessions.create(
        name="race",
        domain="tiny",
        policy="random",
        budget=8,
        problem_seed=0,
        learner_seed=1,
        n_samples=10,
        learner_fingerprint="f" * 64,
        pool_size=2,
        redundancy=redundancy,
    ).id
    people = [store.sessions.add_annotator(session_id, f"p{i}", None) for i in range(6)]
    for items in ([0, 1], [2, 3]):
        assert store.log.add_top_ups(store.log.learner_log(session_id), [items]) is not None
    context = multiprocessing.get_context("fork")
    barrier, results = context.Barrier(len(people)), context.Queue()
    workers = [
        context.Process(target=_race_assign, args=(database, session_id, p.id, barrier, results)) for p in people
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(60)
    given = [results.get(timeout=5) for _ in workers]
    assert sorted(map(str, given)) == sorted(map(str, [(0, 1), (2, 3)] * redundancy + [None] * (6 - 2 * redundancy)))


def test_processes_racing_to_answer_one_query_give_one_answer(store: Store, database: str) -> None:
    session_id = new_session(store)
    alice = store.sessions.add_annotator(session_id, "alice", None)
    query = given_query(store, session_id, alice.id, [0, 1])
    context = multiprocessing.get_context("fork")
    barrier, results = context.Barrier(4), context.Queue()
    workers = [
        context.Process(target=_race_answer, args=(database, session_id, alice.id, query.id, i % 2, barrier, results))
        for i in range(4)
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(60)
    outcomes = sorted(results.get(timeout=5) for _ in workers)
    assert outcomes == ["answered", "refused", "refused", "refused"]
    assert len(store.log.state(session_id).answers) == 1


def test_processes_racing_to_undo_one_answer_withdraw_it_once(store: Store, database: str) -> None:
    session_id = new_session(store)
    alice = store.sessions.add_annotator(session_id, "alice", None)
    given = []
    for step in range(3):
        query = given_query(store, session_id, alice.id, [step, step + 1])
        given.append(store.log.record_answer(session_id, alice.id, query.id, step).answer)
    context = multiprocessing.get_context("fork")
    barrier, results = context.Barrier(4), context.Queue()
    workers = [
        context.Process(target=_race_undo, args=(database, session_id, alice.id, given[-1].id, barrier, results))
        for _ in range(4)
    ]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(60)
    assert sorted(results.get(timeout=5) for _ in workers) == ["refused", "refused", "refused", "undone"]
    assert [answer.id for answer in store.log.state(session_id).answers] == [given[0].id, given[1].id]


def test_revision_counts_every_write(store: Store) -> None:
    session_id = new_session(store)
    alice = store.sessions.add_annotator(session_id, "alice", None)
    query = given_query(store, session_id, alice.id, [0, 1])  # a top-up and an assignment: two writes
    given = store.log.record_answer(session_id, alice.id, query.id, 0).answer
    store.log.record_undo(session_id, alice.id, given.id)
    with store.engine.connect() as conn:
        assert conn.scalar(select(sessions.c.revision).where(sessions.c.id == session_id)) == 4
    assert store.log.state(session_id).revision == 4


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (b"hello", "it is not an SQLite database"),
        (bytes(range(256)) * 16, "it is not an SQLite database"),
        (None, "damaged"),  # a real database cut in half
    ],
)
def test_a_bad_database_file_is_one_line_naming_it_and_what_is_wrong(
    tmp_path: Path, content: bytes | None, problem: str
) -> None:
    """Issue 22.7: corrupt, truncated or non-SQLite files ended their error with SQLAlchemy's background link."""
    from click.testing import CliRunner

    from alignpref.cli import main

    path = tmp_path / "labels.sqlite"
    if content is None:
        store = Store(path)
        store.sessions.create(
            name="s",
            domain="d",
            policy="random",
            budget=1,
            problem_seed=0,
            learner_seed=0,
            n_samples=2,
            learner_fingerprint="f" * 64,
        )
        store.close()
        data = path.read_bytes()
        path.write_bytes(data[:4096] + bytes(len(data) - 4096))
        content = path.read_bytes()
    path.write_bytes(content)
    with pytest.raises(StateError, match=problem) as raised:
        Store(path)
    assert str(path) in str(raised.value)
    assert "sqlalche.me" not in str(raised.value)
    assert "\n" not in str(raised.value)
    for arguments in (["label", "synthetic"], ["serve", "--port", "0"]):
        result = CliRunner().invoke(main, [*arguments, "--db", str(path)], input="q")
        assert result.exit_code == 1, result.output
        assert result.output.count("\n") == 1, result.output
        assert problem in result.output
        assert "sqlalche.me" not in result.output
        assert "Traceback" not in result.output


def test_a_read_only_database_is_refused_when_opened(tmp_path: Path) -> None:
    """Issue 22.7: a read-only file opened fine and failed with a traceback at the first answer."""
    path = tmp_path / "labels.sqlite"
    Store(path).close()
    with pytest.raises(StateError, match=r"labels\.sqlite.*it is read-only"):
        Store(f"sqlite:///file:{path}?mode=ro&uri=true")


def test_memory_databases_and_missing_folders_are_refused_and_nothing_is_created(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 22.7: --db :memory: created a file named ':memory:', and a typo in a folder created the folders."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InvalidInputError, match=r"^database: an in-memory database would lose every answer"):
        Store(":memory:")
    missing = tmp_path / "nonexistent" / "dir"
    with pytest.raises(InvalidInputError, match=rf"^database: the folder '{missing}' does not exist"):
        Store(missing / "x.sqlite")
    assert list(tmp_path.iterdir()) == []
