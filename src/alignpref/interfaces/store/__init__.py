"""The labeling database, split by what it stores: sessions and annotators, logs and pools, snapshots, logins.

Any SQLAlchemy database URL works; a plain path means an SQLite file (WAL mode, foreign keys on,
``synchronous=FULL``, a busy timeout, write transactions that take the write lock at their start).
:class:`Store` opens the database and holds one repository per concern:

- :attr:`Store.sessions` (:class:`~alignpref.interfaces.store.catalog.SessionRepository`): sessions and annotators;
- :attr:`Store.log` (:class:`~alignpref.interfaces.store.log.LogRepository`): each session's pool, assignments,
  answers and undos, and the answer log of the exports;
- :attr:`Store.snapshots` (:class:`~alignpref.interfaces.store.learner_snapshots.SnapshotRepository`): snapshots;
- :attr:`Store.logins` (:class:`~alignpref.interfaces.store.logins.LoginRepository`): settings, operator logins.

Its tables are the ORM classes of :mod:`alignpref.interfaces.store.records`.

Schema and upgrades: the schema is managed by the Alembic revisions of
:mod:`alignpref.interfaces.migrations`. Opening a database with :class:`Store` (which
``alignpref serve`` and ``alignpref label`` do) upgrades it to the newest revision, under the
same write lock as the creation of a new database, so servers starting at once on one database
all come up. There is no command to run: to upgrade a database made by an older alignpref
(schema version 1 or 2 included, from before Alembic), open it with this one. Keep a copy of the
file first if an older alignpref must go on reading it. A database made by a newer alignpref is
refused with a :class:`~alignpref.errors.StateError` naming its schema version.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

from sqlalchemy import Engine, create_engine, event, func, select, text, update
from sqlalchemy.engine import Connection, make_url
from sqlalchemy.exc import ArgumentError, DBAPIError, SQLAlchemyError
from sqlalchemy.orm import sessionmaker

from alignpref.errors import InvalidInputError, StateError
from alignpref.interfaces import migrations
from alignpref.interfaces.store.catalog import SessionRepository, SessionSummary
from alignpref.interfaces.store.learner_snapshots import SnapshotRepository
from alignpref.interfaces.store.log import (
    AnswerLogRow,
    Assignment,
    LearnerLog,
    LiveState,
    LogRepository,
    LogState,
    PoolEntry,
    Recorded,
    ReplayStep,
    answer_columns,
    event_key,
    items_json,
    replay_steps,
)
from alignpref.interfaces.store.logins import LoginRepository
from alignpref.interfaces.store.records import (
    DEFAULT_ASSIGNMENT_TIMEOUT,
    AnnotatorRecord,
    AnswerRecord,
    AssignmentRecord,
    Base,
    PoolQueryRecord,
    QueryRecord,
    SessionRecord,
    SnapshotRecord,
    StaleQueryError,
    StaleUndoError,
    UndoRecord,
    annotators,
    answers,
    assignments,
    metadata,
    operator_sessions,
    pool_queries,
    queries,
    sessions,
    snapshots,
    store_info,
    undos,
)

__all__ = [
    "DEFAULT_ASSIGNMENT_TIMEOUT",
    "SCHEMA_VERSION",
    "AnnotatorRecord",
    "AnswerLogRow",
    "AnswerRecord",
    "Assignment",
    "AssignmentRecord",
    "Base",
    "LearnerLog",
    "LiveState",
    "LogState",
    "PoolEntry",
    "PoolQueryRecord",
    "QueryRecord",
    "Recorded",
    "ReplayStep",
    "SessionRecord",
    "SessionSummary",
    "SnapshotRecord",
    "StaleQueryError",
    "StaleUndoError",
    "Store",
    "UndoRecord",
    "annotators",
    "answer_columns",
    "answers",
    "assignments",
    "database_problem",
    "database_url",
    "event_key",
    "items_json",
    "metadata",
    "operator_sessions",
    "pool_queries",
    "queries",
    "replay_steps",
    "sessions",
    "snapshots",
    "store_info",
    "undos",
]

SCHEMA_VERSION = migrations.head()
"""The schema version (Alembic revision) this alignpref writes."""
# Seconds an SQLite connection waits for another one's lock before it gives up.
_SQLITE_BUSY_TIMEOUT = 30
# A transaction on a connection with this execution option takes the write lock at its start (SQLite).
_WRITE_LOCK_OPTION = "alignpref_write_lock"
# Key of the PostgreSQL advisory lock held while the schema is created (the bytes "alignpre", as a bigint).
_SCHEMA_LOCK_KEY = int.from_bytes(b"alignpre", "big") >> 1
# First key of the PostgreSQL advisory locks of the sessions' learners (the second is the session id).
_LEARNER_LOCK_KEY = int.from_bytes(b"lrn", "big")


def database_url(database: str | Path) -> str:
    """A SQLAlchemy URL for ``database``: a URL as it is, a path as an SQLite file URL."""
    text = str(database)
    if text.strip() == ":memory:":
        raise InvalidInputError(
            "database", "an in-memory database would lose every answer when the command ends; give a file"
        )
    if "://" in text:
        try:
            make_url(text)
        except ArgumentError as exc:
            raise InvalidInputError("database", f"not a valid database URL: {text!r}") from exc
        return text
    return f"sqlite:///{Path(text).expanduser().resolve()}"


_PROBLEMS = (
    ("file is not a database", "it is not an SQLite database (or it is damaged)"),
    ("database disk image is malformed", "the file is damaged (malformed)"),
    ("readonly database", "it is read-only (labeling writes every answer to it)"),
    ("unable to open database file", "the file cannot be opened"),
    ("disk i/o error", "reading or writing the file failed (disk I/O error)"),
)


def database_problem(error: DBAPIError) -> str:
    """What is wrong with a database, in one line: the driver's own message without SQLAlchemy's background link."""
    message = " ".join(str(error.orig).split()) if error.orig is not None else type(error).__name__
    for found, meaning in _PROBLEMS:
        if found in message.lower():
            return meaning
    return message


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
    """The labeling database behind a SQLAlchemy engine; opening it upgrades its schema to the newest revision.

    Args:
        database: a SQLAlchemy URL, or a path of an SQLite file (created if missing; its folder must exist).

    Raises:
        InvalidInputError: an in-memory database, or a file in a folder that does not exist (naming it).
        StateError: the database cannot be opened or written (not an SQLite file, damaged, read-only, a
            server that refuses): one line naming it and what is wrong.
    """

    def __init__(self, database: str | Path) -> None:
        self.url = database_url(database)
        url = make_url(self.url)
        self.is_sqlite = url.get_backend_name() == "sqlite"
        if self.is_sqlite:
            if url.database in (None, "", ":memory:") or url.database.startswith("file::memory:"):
                raise InvalidInputError("database", "an in-memory SQLite database would lose every answer; give a file")
            folder = Path(url.database.removeprefix("file:").split("?")[0]).parent
            if not folder.is_dir():
                raise InvalidInputError(
                    "database", f"the folder {str(folder)!r} does not exist; create it, or give another file"
                )
            self.engine = create_engine(self.url, connect_args={"timeout": _SQLITE_BUSY_TIMEOUT})
            _configure_sqlite(self.engine)
        else:
            self.engine = create_engine(self.url, pool_pre_ping=True)
        # Records stay readable after their transaction ends, detached from it; writes take the write lock first.
        reads = sessionmaker(self.engine, expire_on_commit=False)
        writes = sessionmaker(self.engine.execution_options(**{_WRITE_LOCK_OPTION: True}), expire_on_commit=False)
        self._factory = _Factory(reads, writes)
        self.sessions = SessionRepository(self._factory)  # type: ignore[arg-type]
        self.log = LogRepository(self.engine, self._factory)  # type: ignore[arg-type]
        self.snapshots = SnapshotRepository(self._factory)  # type: ignore[arg-type]
        self.logins = LoginRepository(self._factory)  # type: ignore[arg-type]
        self._lock_file: int | None = None
        self._lock_guard = threading.Lock()
        self._kept_learner_locks: dict[int, _LearnerLock] = {}
        # The learner locks' connections (PostgreSQL), outside the requests' pool, which kept locks would use up:
        # as many as are kept (no overflow limit), and two idle ones for the tries (a new connection costs ~10 ms).
        self._lock_engine = (
            None if self.is_sqlite else create_engine(self.url, pool_size=2, max_overflow=-1, pool_pre_ping=True)
        )
        try:
            self._migrate()
        except DBAPIError as error:
            self.engine.dispose()
            raise StateError(f"cannot open the database {self.display_url}: {database_problem(error)}") from None

    @property
    def display_url(self) -> str:
        """The database URL without its password, for messages."""
        return make_url(self.url).render_as_string(hide_password=True)

    def close(self) -> None:
        """Release the learner locks kept, the connections and the learners' lock file."""
        with self._lock_guard:
            kept = list(self._kept_learner_locks)
        for session_id in kept:
            with contextlib.suppress(DBAPIError):
                self.release_learner_lock(session_id)
        self.engine.dispose()
        if self._lock_engine is not None:
            self._lock_engine.dispose()
        with self._lock_guard:
            if self._lock_file is not None:
                os.close(self._lock_file)
                self._lock_file = None

    def _migrate(self) -> None:
        """Create the schema of a new database or upgrade an older one, one process at a time.

        Processes opening a new database at once would otherwise race: on SQLite, a transaction
        that reads the catalogue and then writes to it fails at once with "database is locked"
        when another process wrote in between (the busy timeout does not apply). So the whole
        step is one transaction holding the write lock from its start (``BEGIN IMMEDIATE`` on
        SQLite, a transaction-scoped advisory lock on PostgreSQL); the others wait for it, then
        find the database at the newest revision.
        """
        with self.engine.connect() as conn:
            conn.execution_options(**{_WRITE_LOCK_OPTION: True})
            with conn.begin():
                if conn.dialect.name == "postgresql":
                    conn.execute(select(func.pg_advisory_xact_lock(_SCHEMA_LOCK_KEY)))
                migrations.upgrade(conn)
                # A write the store can take back: a read-only file or role is found now, not at the first answer.
                conn.execute(
                    update(store_info).where(store_info.c.key == "schema_version").values(value=SCHEMA_VERSION)
                )

    @contextmanager
    def learner_lock(self, session_id: int, *, keep: bool = False) -> Iterator[bool]:
        """Hold the right to update the learner of ``session_id`` across processes, if no other process holds it.

        Yields whether it is held: one worker at a time per session, whatever process it runs in; released when
        the block ends or its process dies (a PostgreSQL advisory lock of a connection of its own, outside the
        engine's pool of requests; on SQLite a POSIX record lock on a file beside the database). Threads of one process
        coordinate by their own lock. With ``keep`` a lock taken is kept after the block ends (until
        :meth:`release_learner_lock`, or the process's end): the worker that keeps a session's learner warm
        keeps the session, so that another process does not replay its top-ups. A lock this process keeps is
        held by every block of it, as long as the database still holds it (a PostgreSQL connection that broke
        lost it: it is taken again, if it is free).
        """
        with self._lock_guard:
            kept = self._kept_learner_locks.get(session_id)
        if kept is not None:
            if kept.alive():
                yield True
                return
            self.release_learner_lock(session_id)
        lock = self._try_learner_lock(session_id)
        if lock is None:
            yield False
            return
        try:
            yield True
        except BaseException:
            lock.release()
            raise
        if keep:
            with self._lock_guard:
                self._kept_learner_locks[session_id] = lock
        else:
            lock.release()

    def release_learner_lock(self, session_id: int) -> None:
        """Release the learner lock of ``session_id`` that a block with ``keep`` kept (nothing if none is kept)."""
        with self._lock_guard:
            lock = self._kept_learner_locks.pop(session_id, None)
        if lock is not None:
            lock.release()

    def _try_learner_lock(self, session_id: int) -> _LearnerLock | None:
        """Take the learner lock of ``session_id`` if it is free (``None``: another process holds it)."""
        if self.is_sqlite:
            descriptor = self._learner_lock_file()
            try:
                fcntl.lockf(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB, 1, session_id)
            except OSError:
                return None
            return _FileRecordLock(descriptor, session_id)
        assert self._lock_engine is not None
        connection = self._lock_engine.connect()
        try:
            held = bool(connection.scalar(select(func.pg_try_advisory_lock(_LEARNER_LOCK_KEY, session_id))))
            connection.commit()
        except BaseException:
            connection.close()
            raise
        if not held:
            connection.close()
            return None
        return _AdvisoryLock(connection, session_id)

    def _learner_lock_file(self) -> int:
        with self._lock_guard:
            if self._lock_file is None:
                database = make_url(self.url).database or ""
                path = Path(database.removeprefix("file:").split("?")[0])
                self._lock_file = os.open(path.with_name(path.name + ".learners.lock"), os.O_RDWR | os.O_CREAT, 0o644)
            return self._lock_file


class _LearnerLock(Protocol):
    """A learner lock this process holds."""

    def alive(self) -> bool:
        """Whether the database still holds it for this process."""
        ...

    def release(self) -> None:
        """Give it up."""
        ...


class _FileRecordLock:
    """A POSIX record lock on byte ``session_id`` of the learners' lock file: held until released or the file closes."""

    def __init__(self, descriptor: int, session_id: int) -> None:
        self.descriptor = descriptor
        self.session_id = session_id

    def alive(self) -> bool:
        return True

    def release(self) -> None:
        fcntl.lockf(self.descriptor, fcntl.LOCK_UN, 1, self.session_id)


class _AdvisoryLock:
    """A PostgreSQL session-level advisory lock of one connection (held until unlocked or the connection ends)."""

    def __init__(self, connection: Connection, session_id: int) -> None:
        self.connection = connection
        self.session_id = session_id

    def alive(self) -> bool:
        query = text(
            "SELECT COUNT(*) FROM pg_locks WHERE locktype = 'advisory' AND pid = pg_backend_pid() "
            "AND classid = :key AND objid = :session AND objsubid = 2 AND granted"
        )
        try:
            held = bool(self.connection.scalar(query.bindparams(key=_LEARNER_LOCK_KEY, session=self.session_id)))
            self.connection.commit()
        except SQLAlchemyError:  # the connection broke, and its lock with it
            return False
        return held

    def release(self) -> None:
        try:
            self.connection.execute(select(func.pg_advisory_unlock(_LEARNER_LOCK_KEY, self.session_id)))
            self.connection.commit()
        except SQLAlchemyError:  # a connection that broke took its lock with it
            pass
        finally:
            self.connection.close()


class _Factory:
    """A session factory whose ``begin()`` opens a write transaction (the write lock first, on SQLite)."""

    def __init__(self, reads: sessionmaker[Any], writes: sessionmaker[Any]) -> None:
        self._reads = reads
        self._writes = writes

    def __call__(self) -> Any:
        return self._reads()

    def begin(self) -> Any:
        return self._writes.begin()
