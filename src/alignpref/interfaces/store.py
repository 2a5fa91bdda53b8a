"""The labeling database: sessions, annotators, shown queries, answers, undos and learner snapshots.

Any SQLAlchemy database URL works; a plain path means an SQLite file (WAL mode,
foreign keys on, ``synchronous=FULL``). The history is append-only: an undo is a
row of its own that withdraws an answer, and the query shown again after it is a
new shown-query row, so nothing a person did is ever deleted.

Consistency, across threads and processes:

- every write transaction starts by bumping ``sessions.revision`` of its session,
  which takes the session's write lock (a row lock on PostgreSQL, the database
  write lock on SQLite), so writes to one session are serialized;
- a query computed from a state is stored only if the session's revision is
  still the one it was computed from (:class:`ConflictError` otherwise);
- ``UNIQUE(answers.query_id)`` makes a second answer to one shown query
  impossible, and ``UNIQUE(undos.answer_id)`` a second undo of one answer;
- a session's state is read with a single SELECT, a consistent snapshot.

Schema versions: 1, the labeling tables; 2 adds ``operator_sessions`` (the operator's
logins). A version-1 database is upgraded in place when opened: the new table is created
and the stored version set to 2; nothing else changes, so its data stays as it was.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    CheckConstraint,
    Column,
    DateTime,
    Engine,
    ForeignKey,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Table,
    Text,
    UniqueConstraint,
    create_engine,
    delete,
    event,
    func,
    select,
    update,
)
from sqlalchemy.engine import Connection, make_url
from sqlalchemy.exc import ArgumentError, IntegrityError

from alignpref.errors import InvalidInputError, StateError

SCHEMA_VERSION = "2"
_UPGRADABLE_VERSIONS = ("1",)
# Seconds an SQLite connection waits for another one's lock before it gives up.
_SQLITE_BUSY_TIMEOUT = 30
# A transaction on a connection with this execution option takes the write lock at its start (SQLite).
_WRITE_LOCK_OPTION = "alignpref_write_lock"
# Key of the PostgreSQL advisory lock held while the schema is created (the bytes "alignpre", as a bigint).
_SCHEMA_LOCK_KEY = int.from_bytes(b"alignpre", "big") >> 1

metadata = MetaData()

store_info = Table(
    "store_info",
    metadata,
    Column("key", String(64), primary_key=True),
    Column("value", Text, nullable=False),
)

sessions = Table(
    "sessions",
    metadata,
    Column("id", Integer, primary_key=True),
    Column("name", String(200), nullable=False, unique=True),
    Column("domain", String(200), nullable=False),
    Column("policy", String(64), nullable=False),
    Column("budget", Integer, nullable=False),
    Column("problem_seed", BigInteger, nullable=False),
    Column("learner_seed", BigInteger, nullable=False),
    Column("n_samples", Integer, nullable=False),
    Column("learner_fingerprint", String(64), nullable=False),
    Column("revision", Integer, nullable=False, default=0),
    Column("created_at", DateTime(timezone=True), nullable=False),
    CheckConstraint("budget >= 1", name="budget_positive"),
    CheckConstraint("n_samples >= 2", name="n_samples_at_least_two"),
)

annotators = Table(
    "annotators",
    metadata,
    Column("id", Integer, primary_key=True),
    Column("session_id", ForeignKey("sessions.id"), nullable=False),
    Column("name", String(200), nullable=False),
    # SHA-256 of the annotator's link token; NULL for a terminal annotator, who has no link.
    Column("token_hash", String(64), unique=True),
    Column("created_at", DateTime(timezone=True), nullable=False),
    UniqueConstraint("session_id", "name", name="annotator_name_per_session"),
)

queries = Table(
    "queries",
    metadata,
    Column("id", Integer, primary_key=True),
    Column("session_id", ForeignKey("sessions.id"), nullable=False),
    # Order in which the session's queries were shown: 0, 1, 2, ... without gaps.
    Column("position", Integer, nullable=False),
    # Number of answers the learner had been told when it asked this query.
    Column("step", Integer, nullable=False),
    Column("shown_items", JSON, nullable=False),
    Column("shown_at", DateTime(timezone=True), nullable=False),
    UniqueConstraint("session_id", "position", name="one_query_per_position"),
)

answers = Table(
    "answers",
    metadata,
    Column("id", Integer, primary_key=True),
    Column("query_id", ForeignKey("queries.id"), nullable=False, unique=True),
    Column("annotator_id", ForeignKey("annotators.id"), nullable=False),
    Column("choice", Integer, nullable=False),
    Column("answered_at", DateTime(timezone=True), nullable=False),
)

undos = Table(
    "undos",
    metadata,
    Column("id", Integer, primary_key=True),
    Column("answer_id", ForeignKey("answers.id"), nullable=False, unique=True),
    Column("annotator_id", ForeignKey("annotators.id"), nullable=False),
    Column("undone_at", DateTime(timezone=True), nullable=False),
)

snapshots = Table(
    "snapshots",
    metadata,
    # The learner's state right after it was told this answer (and every effective answer before it).
    Column("answer_id", ForeignKey("answers.id"), primary_key=True),
    Column("state", LargeBinary, nullable=False),
)


operator_sessions = Table(
    "operator_sessions",
    metadata,
    # SHA-256 of the random session id in the operator's cookie; the id itself is never stored.
    Column("id_hash", String(64), primary_key=True),
    Column("created_at", DateTime(timezone=True), nullable=False),
    Column("expires_at", DateTime(timezone=True), nullable=False),
)


class ConflictError(StateError):
    """The session changed since its state was read; read it again."""


class StaleQueryError(StateError):
    """The query is no longer the one waiting for an answer (answered, or withdrawn by an undo)."""


class StaleUndoError(StateError):
    """The answer to withdraw is no longer the last answer in force (withdrawn already, or answered after)."""


@dataclass(frozen=True)
class SessionRecord:
    """A labeling session's settings."""

    id: int
    name: str
    domain: str
    policy: str
    budget: int
    problem_seed: int
    learner_seed: int
    n_samples: int
    learner_fingerprint: str
    created_at: datetime


@dataclass(frozen=True)
class AnnotatorRecord:
    """A person who answers a session's queries."""

    id: int
    session_id: int
    name: str
    created_at: datetime


@dataclass(frozen=True)
class QueryRecord:
    """A query as shown: ``items`` are item indices into the problem's source items."""

    id: int
    session_id: int
    position: int
    step: int
    items: tuple[int, ...]
    shown_at: datetime


@dataclass(frozen=True)
class AnswerRecord:
    """An answer to a shown query: ``choice`` is the chosen item index."""

    id: int
    query: QueryRecord
    annotator_id: int
    choice: int
    answered_at: datetime
    undone_at: datetime | None


@dataclass(frozen=True)
class SessionState:
    """One consistent reading of a session.

    Attributes:
        session: the settings.
        revision: the session's revision at the time of reading.
        answers: the answers in force (not undone), in the order given: what the learner is told.
        latest_query: the last query shown, if any.
        latest_answer: its answer, if it has one.
    """

    session: SessionRecord
    revision: int
    answers: tuple[AnswerRecord, ...]
    latest_query: QueryRecord | None
    latest_answer: AnswerRecord | None

    @property
    def pending(self) -> QueryRecord | None:
        """The query waiting for an answer, or ``None`` when the next one is still to be computed."""
        return self.latest_query if self.latest_query is not None and self.latest_answer is None else None

    @property
    def complete(self) -> bool:
        """Whether the budget is used up."""
        return len(self.answers) >= self.session.budget


@dataclass(frozen=True)
class SessionSummary:
    """A session with its progress, for the operator's list."""

    session: SessionRecord
    n_answers: int
    n_annotators: int
    last_answer_at: datetime | None


@dataclass(frozen=True)
class AnswerLogRow:
    """One answer, undone or not, for the operator's table and the exports."""

    answer_id: int
    session: str
    query_id: int
    position: int
    step: int
    items: tuple[int, ...]
    choice: int
    annotator: str
    shown_at: datetime
    answered_at: datetime
    undone_at: datetime | None

    def as_json(self) -> dict[str, Any]:
        """A JSON-ready dict (timestamps in ISO 8601, UTC)."""
        return {
            "answer_id": self.answer_id,
            "session": self.session,
            "query_id": self.query_id,
            "position": self.position,
            "step": self.step,
            "items": list(self.items),
            "choice": self.choice,
            "annotator": self.annotator,
            "shown_at": self.shown_at.isoformat(),
            "answered_at": self.answered_at.isoformat(),
            "undone": self.undone_at is not None,
            "undone_at": None if self.undone_at is None else self.undone_at.isoformat(),
        }


def database_url(database: str | Path) -> str:
    """A SQLAlchemy URL for ``database``: a URL as it is, a path as an SQLite file URL."""
    text = str(database)
    if "://" in text:
        try:
            make_url(text)
        except ArgumentError as exc:
            raise InvalidInputError("database", f"not a valid database URL: {text!r}") from exc
        return text
    return f"sqlite:///{Path(text).expanduser().resolve()}"


def _now() -> datetime:
    return datetime.now(UTC)


def _utc(value: datetime) -> datetime:
    """SQLite returns naive datetimes; every stored time is UTC."""
    return value if value.tzinfo is not None else value.replace(tzinfo=UTC)


def _check_schema_version(conn: Connection) -> None:
    """Record the schema version of a new database, upgrade an older one, refuse any other."""
    found = conn.scalar(select(store_info.c.value).where(store_info.c.key == "schema_version"))
    if found is None:
        conn.execute(store_info.insert().values(key="schema_version", value=SCHEMA_VERSION))
    elif found in _UPGRADABLE_VERSIONS:
        _upgrade_schema(conn, found)
    elif found != SCHEMA_VERSION:
        raise StateError(f"the database has schema version {found}, this alignpref needs {SCHEMA_VERSION}")


def _enable_wal(cursor: sqlite3.Cursor) -> None:
    """Put the SQLite file in WAL mode (a lasting setting of the file; a no-op once done).

    Switching a new file needs its exclusive lock, and SQLite answers "database is locked" at
    once, without waiting the busy timeout, when another process is switching it too; so try
    again for as long as the busy timeout would have waited.
    """
    deadline = time.monotonic() + _SQLITE_BUSY_TIMEOUT
    while True:
        try:
            cursor.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as error:
            if "locked" not in str(error) or time.monotonic() > deadline:
                raise
            time.sleep(0.01)


def _configure_sqlite(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # SQLAlchemy, not the sqlite3 module, emits BEGIN, so every transaction is a real one.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        _enable_wal(cursor)
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA synchronous=FULL")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Connection) -> None:
        immediate = connection.get_execution_options().get(_WRITE_LOCK_OPTION, False)
        connection.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


class Store:
    """The labeling database behind a SQLAlchemy engine.

    Args:
        database: a SQLAlchemy URL, or a path of an SQLite file (created with its folder).
    """

    def __init__(self, database: str | Path) -> None:
        self.url = database_url(database)
        url = make_url(self.url)
        self.is_sqlite = url.get_backend_name() == "sqlite"
        if self.is_sqlite:
            if url.database in (None, "", ":memory:"):
                raise InvalidInputError("database", "an in-memory SQLite database would lose every answer; give a file")
            Path(url.database).parent.mkdir(parents=True, exist_ok=True)
            self.engine = create_engine(self.url, connect_args={"timeout": _SQLITE_BUSY_TIMEOUT})
            _configure_sqlite(self.engine)
        else:
            self.engine = create_engine(self.url, pool_pre_ping=True)
        self._create_schema()

    @property
    def display_url(self) -> str:
        """The database URL without its password, for messages."""
        return make_url(self.url).render_as_string(hide_password=True)

    def close(self) -> None:
        """Release the connections."""
        self.engine.dispose()

    def _create_schema(self) -> None:
        """Create the missing tables and check (or upgrade) the schema version, one process at a time.

        Processes opening a new database at once would otherwise race: on SQLite, a transaction
        that reads the catalogue and then writes to it fails at once with "database is locked"
        when another process wrote in between (the busy timeout does not apply). So the whole
        step is one transaction holding the write lock from its start (``BEGIN IMMEDIATE`` on
        SQLite, a transaction-scoped advisory lock on PostgreSQL); the others wait for it.
        """
        with self.engine.connect() as conn:
            conn.execution_options(**{_WRITE_LOCK_OPTION: True})
            with conn.begin():
                if conn.dialect.name == "postgresql":
                    conn.execute(select(func.pg_advisory_xact_lock(_SCHEMA_LOCK_KEY)))
                metadata.create_all(conn)
                _check_schema_version(conn)

    # ---------------------------------------------------------------- settings
    def get_setting(self, key: str) -> str | None:
        """A value of the store-wide settings (for example the operator token's hash)."""
        with self.engine.connect() as conn:
            return conn.scalar(select(store_info.c.value).where(store_info.c.key == key))

    def set_setting(self, key: str, value: str) -> None:
        """Set a store-wide setting (another process setting it at the same moment is no error)."""
        while True:
            with self.engine.begin() as conn:
                if conn.execute(update(store_info).where(store_info.c.key == key).values(value=value)).rowcount:
                    return
            if self.add_setting(key, value):
                return

    def add_setting(self, key: str, value: str) -> bool:
        """Store a setting that has no value yet; ``False`` (and nothing changed) if it has one."""
        try:
            with self.engine.begin() as conn:
                conn.execute(store_info.insert().values(key=key, value=value))
        except IntegrityError:
            return False
        return True

    # ------------------------------------------------------- operator sessions
    def add_operator_session(self, id_hash: str, lifetime: timedelta) -> datetime:
        """Store a new operator login by the hash of its id, valid for ``lifetime``; return its expiry.

        Logins that have expired are deleted first.
        """
        created_at = _now()
        expires_at = created_at + lifetime
        with self.engine.begin() as conn:
            conn.execute(delete(operator_sessions).where(operator_sessions.c.expires_at <= created_at))
            conn.execute(
                operator_sessions.insert().values(id_hash=id_hash, created_at=created_at, expires_at=expires_at)
            )
        return expires_at

    def operator_session(self, id_hash: str) -> tuple[str, datetime] | None:
        """The operator login with this id hash, if it has not expired: ``(stored hash, expiry)``."""
        with self.engine.connect() as conn:
            row = conn.execute(
                select(operator_sessions.c.id_hash, operator_sessions.c.expires_at).where(
                    operator_sessions.c.id_hash == id_hash, operator_sessions.c.expires_at > _now()
                )
            ).first()
        return None if row is None else (str(row.id_hash), _utc(row.expires_at))

    def revoke_operator_session(self, id_hash: str) -> None:
        """End the operator login with this id hash (logout)."""
        with self.engine.begin() as conn:
            conn.execute(delete(operator_sessions).where(operator_sessions.c.id_hash == id_hash))

    def revoke_all_operator_sessions(self) -> None:
        """End every operator login (the operator token changed)."""
        with self.engine.begin() as conn:
            conn.execute(delete(operator_sessions))

    # ---------------------------------------------------------------- sessions
    def create_session(
        self,
        *,
        name: str,
        domain: str,
        policy: str,
        budget: int,
        problem_seed: int,
        learner_seed: int,
        n_samples: int,
        learner_fingerprint: str,
    ) -> SessionRecord:
        """Store a new session; its name must be new."""
        values = {
            "name": name,
            "domain": domain,
            "policy": policy,
            "budget": budget,
            "problem_seed": problem_seed,
            "learner_seed": learner_seed,
            "n_samples": n_samples,
            "learner_fingerprint": learner_fingerprint,
            "revision": 0,
            "created_at": _now(),
        }
        try:
            with self.engine.begin() as conn:
                session_id = conn.execute(sessions.insert().values(**values).returning(sessions.c.id)).scalar_one()
        except IntegrityError as exc:
            if self.session_by_name(name) is not None:
                raise InvalidInputError("name", f"a session named {name!r} already exists") from exc
            raise
        record = self.session(int(session_id))
        assert record is not None
        return record

    def session(self, session_id: int) -> SessionRecord | None:
        """The session with this id, if any."""
        with self.engine.connect() as conn:
            row = conn.execute(select(sessions).where(sessions.c.id == session_id)).first()
        return None if row is None else _session_record(row._mapping)

    def session_by_name(self, name: str) -> SessionRecord | None:
        """The session with this name, if any."""
        with self.engine.connect() as conn:
            row = conn.execute(select(sessions).where(sessions.c.name == name)).first()
        return None if row is None else _session_record(row._mapping)

    def summaries(self) -> list[SessionSummary]:
        """Every session with its number of answers in force and of annotators, newest first."""
        in_force = (
            select(
                queries.c.session_id,
                func.count(answers.c.id).label("n_answers"),
                func.max(answers.c.answered_at).label("last"),
            )
            .select_from(
                queries.join(answers, answers.c.query_id == queries.c.id).outerjoin(
                    undos, undos.c.answer_id == answers.c.id
                )
            )
            .where(undos.c.id.is_(None))
            .group_by(queries.c.session_id)
            .subquery()
        )
        people = (
            select(annotators.c.session_id, func.count(annotators.c.id).label("n_annotators"))
            .group_by(annotators.c.session_id)
            .subquery()
        )
        statement = (
            select(sessions, in_force.c.n_answers, in_force.c.last, people.c.n_annotators)
            .select_from(
                sessions.outerjoin(in_force, in_force.c.session_id == sessions.c.id).outerjoin(
                    people, people.c.session_id == sessions.c.id
                )
            )
            .order_by(sessions.c.id.desc())
        )
        with self.engine.connect() as conn:
            rows = conn.execute(statement).all()
        return [
            SessionSummary(
                session=_session_record(row._mapping),
                n_answers=int(row.n_answers or 0),
                n_annotators=int(row.n_annotators or 0),
                last_answer_at=None if row.last is None else _utc(row.last),
            )
            for row in rows
        ]

    # -------------------------------------------------------------- annotators
    def add_annotator(self, session_id: int, name: str, token_hash: str | None) -> AnnotatorRecord:
        """Add a person to a session; ``token_hash`` is the SHA-256 of their link token (``None``: terminal)."""
        created_at = _now()
        try:
            with self.engine.begin() as conn:
                annotator_id = conn.execute(
                    annotators.insert()
                    .values(session_id=session_id, name=name, token_hash=token_hash, created_at=created_at)
                    .returning(annotators.c.id)
                ).scalar_one()
        except IntegrityError as exc:
            if self.annotator_by_name(session_id, name) is not None:
                raise InvalidInputError(
                    "annotator", f"session {session_id} already has an annotator named {name!r}"
                ) from exc
            raise
        return AnnotatorRecord(int(annotator_id), session_id, name, created_at)

    def annotator_by_name(self, session_id: int, name: str) -> AnnotatorRecord | None:
        """The session's annotator of this name, if any."""
        with self.engine.connect() as conn:
            row = conn.execute(
                select(annotators).where(annotators.c.session_id == session_id, annotators.c.name == name)
            ).first()
        return None if row is None else _annotator_record(row._mapping)

    def annotator_by_token_hash(self, token_hash: str) -> tuple[AnnotatorRecord, str] | None:
        """The annotator whose token has this hash, with the stored hash (to compare in constant time)."""
        with self.engine.connect() as conn:
            row = conn.execute(select(annotators).where(annotators.c.token_hash == token_hash)).first()
        return None if row is None else (_annotator_record(row._mapping), str(row.token_hash))

    def annotators_of(self, session_id: int) -> list[AnnotatorRecord]:
        """The session's annotators, in the order added."""
        with self.engine.connect() as conn:
            rows = conn.execute(
                select(annotators).where(annotators.c.session_id == session_id).order_by(annotators.c.id)
            ).all()
        return [_annotator_record(row._mapping) for row in rows]

    # ------------------------------------------------------------------- state
    def state(self, session_id: int) -> SessionState:
        """The session's state, read in one statement."""
        statement = (
            select(
                sessions,
                queries.c.id.label("q_id"),
                queries.c.position,
                queries.c.step,
                queries.c.shown_items,
                queries.c.shown_at,
                answers.c.id.label("a_id"),
                answers.c.annotator_id,
                answers.c.choice,
                answers.c.answered_at,
                undos.c.undone_at,
            )
            .select_from(
                sessions.outerjoin(queries, queries.c.session_id == sessions.c.id)
                .outerjoin(answers, answers.c.query_id == queries.c.id)
                .outerjoin(undos, undos.c.answer_id == answers.c.id)
            )
            .where(sessions.c.id == session_id)
            .order_by(queries.c.position)
        )
        with self.engine.connect() as conn:
            rows = conn.execute(statement).all()
        if not rows:
            raise InvalidInputError("session", f"no session with id {session_id}")
        session = _session_record(rows[0]._mapping)
        in_force: list[AnswerRecord] = []
        latest_query: QueryRecord | None = None
        latest_answer: AnswerRecord | None = None
        for row in rows:
            if row.q_id is None:
                continue
            latest_query = QueryRecord(
                row.q_id, session_id, row.position, row.step, tuple(int(i) for i in row.shown_items), _utc(row.shown_at)
            )
            latest_answer = None
            if row.a_id is not None:
                latest_answer = AnswerRecord(
                    row.a_id,
                    latest_query,
                    row.annotator_id,
                    row.choice,
                    _utc(row.answered_at),
                    None if row.undone_at is None else _utc(row.undone_at),
                )
                if latest_answer.undone_at is None:
                    in_force.append(latest_answer)
        return SessionState(session, int(rows[0].revision), tuple(in_force), latest_query, latest_answer)

    def query(self, query_id: int) -> QueryRecord | None:
        """A shown query by id, if any."""
        with self.engine.connect() as conn:
            row = conn.execute(select(queries).where(queries.c.id == query_id)).first()
        if row is None:
            return None
        return QueryRecord(
            row.id, row.session_id, row.position, row.step, tuple(int(i) for i in row.shown_items), _utc(row.shown_at)
        )

    # ------------------------------------------------------------------ writes
    @staticmethod
    def _lock(conn: Connection, session_id: int, expected_revision: int | None = None) -> None:
        """Take the session's write lock by bumping its revision (first statement of every write)."""
        statement = update(sessions).where(sessions.c.id == session_id).values(revision=sessions.c.revision + 1)
        if expected_revision is not None:
            statement = statement.where(sessions.c.revision == expected_revision)
        if conn.execute(statement).rowcount != 1:
            if expected_revision is None:
                raise InvalidInputError("session", f"no session with id {session_id}")
            raise ConflictError(f"session {session_id} changed since revision {expected_revision}")

    @staticmethod
    def _latest_query_row(conn: Connection, session_id: int) -> Any:
        return conn.execute(
            select(queries, answers.c.id.label("a_id"))
            .select_from(queries.outerjoin(answers, answers.c.query_id == queries.c.id))
            .where(queries.c.session_id == session_id)
            .order_by(queries.c.position.desc())
            .limit(1)
        ).first()

    def record_query(self, session_id: int, expected_revision: int, step: int, items: Sequence[int]) -> QueryRecord:
        """Store a newly computed query, if the session is still at ``expected_revision``."""
        shown_at = _now()
        item_list = [int(i) for i in items]
        with self.engine.begin() as conn:
            self._lock(conn, session_id, expected_revision)
            latest = self._latest_query_row(conn, session_id)
            if latest is not None and latest.a_id is None:
                raise ConflictError(f"session {session_id} already shows query {latest.id}")
            position = 0 if latest is None else latest.position + 1
            query_id = conn.execute(
                queries.insert()
                .values(session_id=session_id, position=position, step=step, shown_items=item_list, shown_at=shown_at)
                .returning(queries.c.id)
            ).scalar_one()
        return QueryRecord(int(query_id), session_id, position, step, tuple(item_list), shown_at)

    def record_answer(self, session_id: int, annotator_id: int, query_id: int, choice: int) -> AnswerRecord:
        """Store an answer to the query the session shows now.

        Raises:
            StaleQueryError: the query was answered already or withdrawn by an undo.
            InvalidInputError: ``choice`` is not an item of the query.
        """
        answered_at = _now()
        with self.engine.begin() as conn:
            self._lock(conn, session_id)
            latest = self._latest_query_row(conn, session_id)
            if latest is None or latest.id != query_id or latest.a_id is not None:
                raise StaleQueryError(f"query {query_id} is not waiting for an answer")
            items = tuple(int(i) for i in latest.shown_items)
            if choice not in items:
                raise InvalidInputError("choice", f"item {choice} is not in the shown query {list(items)}")
            answer_id = conn.execute(
                answers.insert()
                .values(query_id=query_id, annotator_id=annotator_id, choice=choice, answered_at=answered_at)
                .returning(answers.c.id)
            ).scalar_one()
        query = QueryRecord(latest.id, session_id, latest.position, latest.step, items, _utc(latest.shown_at))
        return AnswerRecord(int(answer_id), query, annotator_id, choice, answered_at, None)

    def record_undo(self, session_id: int, annotator_id: int, answer_id: int) -> QueryRecord:
        """Withdraw answer ``answer_id``, the session's last answer in force and this annotator's; show its query again.

        Naming the answer makes an undo idempotent: a duplicated or retried request finds that
        answer withdrawn and withdraws nothing more.

        Returns:
            The new shown-query row, with the withdrawn answer's items.

        Raises:
            StaleUndoError: ``answer_id`` is not the last answer in force.
            StateError: the last answer is another annotator's.
        """
        undone_at = _now()
        with self.engine.begin() as conn:
            self._lock(conn, session_id)
            last = conn.execute(
                select(answers.c.id, answers.c.annotator_id, queries.c.step, queries.c.shown_items)
                .select_from(
                    answers.join(queries, answers.c.query_id == queries.c.id).outerjoin(
                        undos, undos.c.answer_id == answers.c.id
                    )
                )
                .where(queries.c.session_id == session_id, undos.c.id.is_(None))
                .order_by(queries.c.position.desc())
                .limit(1)
            ).first()
            if last is None or last.id != answer_id:
                withdrawn = conn.scalar(select(undos.c.id).where(undos.c.answer_id == answer_id)) is not None
                raise StaleUndoError(
                    f"answer {answer_id} is not the last answer in force"
                    + (" (it was already withdrawn)" if withdrawn else "")
                )
            if last.annotator_id != annotator_id:
                raise StateError("the last answer was given by another annotator; only they can undo it")
            conn.execute(undos.insert().values(answer_id=last.id, annotator_id=annotator_id, undone_at=undone_at))
            latest = self._latest_query_row(conn, session_id)
            position = latest.position + 1
            query_id = conn.execute(
                queries.insert()
                .values(
                    session_id=session_id,
                    position=position,
                    step=last.step,
                    shown_items=list(last.shown_items),
                    shown_at=undone_at,
                )
                .returning(queries.c.id)
            ).scalar_one()
        return QueryRecord(
            int(query_id), session_id, position, int(last.step), tuple(int(i) for i in last.shown_items), undone_at
        )

    # --------------------------------------------------------------- snapshots
    def save_snapshots(self, states: Iterable[tuple[int, bytes]]) -> None:
        """Store learner snapshots ``(answer_id, state)``; one already stored is kept."""
        for answer_id, state in states:
            try:
                with self.engine.begin() as conn:
                    conn.execute(snapshots.insert().values(answer_id=answer_id, state=state))
            except IntegrityError:
                continue

    def latest_snapshot(self, answer_ids: Sequence[int]) -> tuple[int, bytes] | None:
        """The snapshot of the last answer in ``answer_ids`` that has one: ``(its index, state)``."""
        if not answer_ids:
            return None
        with self.engine.connect() as conn:
            stored = set(conn.scalars(select(snapshots.c.answer_id).where(snapshots.c.answer_id.in_(list(answer_ids)))))
            for index in range(len(answer_ids) - 1, -1, -1):
                if answer_ids[index] in stored:
                    state = conn.execute(
                        select(snapshots.c.state).where(snapshots.c.answer_id == answer_ids[index])
                    ).scalar_one()
                    return index, bytes(state)
        return None

    # ------------------------------------------------------------------ export
    def answer_log(self, session_id: int) -> list[AnswerLogRow]:
        """Every answer of the session, undone ones included, in the order given."""
        statement = (
            select(
                answers.c.id,
                sessions.c.name.label("session"),
                queries.c.id.label("query_id"),
                queries.c.position,
                queries.c.step,
                queries.c.shown_items,
                answers.c.choice,
                annotators.c.name.label("annotator"),
                queries.c.shown_at,
                answers.c.answered_at,
                undos.c.undone_at,
            )
            .select_from(
                answers.join(queries, answers.c.query_id == queries.c.id)
                .join(sessions, sessions.c.id == queries.c.session_id)
                .join(annotators, annotators.c.id == answers.c.annotator_id)
                .outerjoin(undos, undos.c.answer_id == answers.c.id)
            )
            .where(queries.c.session_id == session_id)
            .order_by(queries.c.position)
        )
        with self.engine.connect() as conn:
            rows = conn.execute(statement).all()
        return [
            AnswerLogRow(
                answer_id=row.id,
                session=row.session,
                query_id=row.query_id,
                position=row.position,
                step=row.step,
                items=tuple(int(i) for i in row.shown_items),
                choice=row.choice,
                annotator=row.annotator,
                shown_at=_utc(row.shown_at),
                answered_at=_utc(row.answered_at),
                undone_at=None if row.undone_at is None else _utc(row.undone_at),
            )
            for row in rows
        ]


def _upgrade_schema(conn: Connection, found: str) -> None:
    """Bring a database of an older schema version to :data:`SCHEMA_VERSION` (its new tables exist already).

    Version 1 to 2 only added ``operator_sessions``, which ``create_all`` has just created.
    """
    conn.execute(
        update(store_info)
        .where(store_info.c.key == "schema_version", store_info.c.value == found)
        .values(value=SCHEMA_VERSION)
    )


def _session_record(row: Any) -> SessionRecord:
    return SessionRecord(
        id=row["id"],
        name=row["name"],
        domain=row["domain"],
        policy=row["policy"],
        budget=row["budget"],
        problem_seed=row["problem_seed"],
        learner_seed=row["learner_seed"],
        n_samples=row["n_samples"],
        learner_fingerprint=row["learner_fingerprint"],
        created_at=_utc(row["created_at"]),
    )


def _annotator_record(row: Any) -> AnnotatorRecord:
    return AnnotatorRecord(row["id"], row["session_id"], row["name"], _utc(row["created_at"]))


def items_json(items: Sequence[int]) -> str:
    """Item indices as compact JSON, as the CSV export writes them."""
    return json.dumps([int(i) for i in items])
