"""What the labeling tests share besides fixtures: the CI switch, subprocess environments, servers, databases.

The PostgreSQL tests need ``$ALIGNPREF_TEST_POSTGRES_URL`` (``.ci/run`` starts a server and sets
it) and the browser tests need Debian's ``chromium``. Without them the tests are skipped on a
developer's machine and FAIL under CI (``$CI`` set), so a CI run can never pass without them.
"""

from __future__ import annotations

import functools
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
POSTGRES_ENV_VAR = "ALIGNPREF_TEST_POSTGRES_URL"
CHROMIUM = "/usr/bin/chromium"


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def require(condition: object, reason: str) -> None:
    """Skip the test when ``condition`` is false, or fail it under CI."""
    if not condition:
        if in_ci():
            pytest.fail(f"{reason} (CI must run this test)")
        pytest.skip(reason)


def subprocess_env(**extra: str) -> dict[str, str]:
    """The environment for an ``alignpref`` subprocess that can import ``tiny_problems``."""
    env = {
        key: value for key, value in os.environ.items() if key not in ("ALIGNPREF_DATABASE", "ALIGNPREF_OPERATOR_TOKEN")
    }
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))
    env.update(extra)
    return env


def process_alive(pid: int) -> bool:
    """Whether the process ``pid`` still runs."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def alignpref_executable() -> str:
    """The ``alignpref`` script of the Python running the tests."""
    return str(Path(sys.executable).with_name("alignpref"))


@contextmanager
def running_server(
    database: Path | str, *options: str, operator_token: str = "server-test-operator-token", log_dir: Path | None = None
) -> Iterator[tuple[subprocess.Popen[str], str]]:
    """``alignpref serve`` on a free port: the process and its base URL.

    ``database``: an SQLite file or a database URL. The server's errors go to ``server.log`` in ``log_dir``
    (default: beside the SQLite file).
    """
    folder = log_dir if log_dir is not None else Path(database).parent
    with (folder / "server.log").open("a") as log:
        process = subprocess.Popen(
            [alignpref_executable(), "serve", "--port", "0", "--db", str(database), *options],
            env=subprocess_env(ALIGNPREF_OPERATOR_TOKEN=operator_token),
            stdout=subprocess.PIPE,
            stderr=log,
            text=True,
        )
    try:
        assert process.stdout is not None
        line = process.stdout.readline()
        found = re.search(r"on (http://127\.0\.0\.1:\d+) from", line)
        assert found, f"server did not start: {line!r}; see {folder / 'server.log'}"
        yield process, found.group(1)
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(30)


def postgres_url() -> str:
    """The PostgreSQL database of this test process: ``$ALIGNPREF_TEST_POSTGRES_URL``'s, or one per xdist worker.

    Under pytest-xdist (``-n``) the workers run tests at the same time, and each test empties the labeling
    tables first (:func:`fresh_postgres`), so every worker has a database of its own: the base URL's name
    with the worker's id appended (``alignpref_test_gw0``), created on first use on the same server (the
    role needs CREATEDB) and kept for the next run.
    """
    url = os.environ.get(POSTGRES_ENV_VAR)
    require(url, f"${POSTGRES_ENV_VAR} is not set: no PostgreSQL server to test against")
    assert url is not None
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    return url if not worker else _worker_database(url, worker)


@functools.cache
def _worker_database(url: str, worker: str) -> str:
    """The URL of the database ``<base name>_<worker>`` on the server of ``url``, created if it does not exist."""
    from sqlalchemy import create_engine, make_url, text
    from sqlalchemy.exc import ProgrammingError

    base = make_url(url)
    name = f"{base.database}_{worker}"
    engine = create_engine(base, isolation_level="AUTOCOMMIT")  # CREATE DATABASE cannot run in a transaction
    try:
        with engine.connect() as conn:
            if conn.execute(text("SELECT 1 FROM pg_database WHERE datname = :name"), {"name": name}).first() is None:
                conn.execute(text(f"CREATE DATABASE {engine.dialect.identifier_preparer.quote(name)}"))
    except ProgrammingError as error:  # the role lacks CREATEDB
        require(False, f"cannot create {name}, the database of xdist worker {worker} ({error.orig}); -n 0 needs none")
    finally:
        engine.dispose()
    return base.set(database=name).render_as_string(hide_password=False)


def fresh_postgres(url: str) -> str:
    """Drop the labeling tables and Alembic's version table so the test starts from an empty database."""
    from sqlalchemy import create_engine, text

    from alignpref.interfaces.store import metadata

    engine = create_engine(url)
    metadata.drop_all(engine)
    with engine.begin() as conn:
        conn.execute(text("DROP TABLE IF EXISTS alembic_version"))
    engine.dispose()
    return url


def preferred(problem: object, query: np.ndarray, weights: np.ndarray) -> int:
    """The item of ``query`` a person with linear weights ``weights`` prefers."""
    features = np.asarray(problem.source_items)[np.asarray(query)]  # type: ignore[attr-defined]
    return int(np.asarray(query)[np.argmax(features @ weights)])


def given_query(store: object, session_id: int, annotator_id: int, items: list[int]) -> object:
    """Put the query ``items`` in the session's pool, as the learner's top-up, and give it to ``annotator_id``."""
    log = store.log  # type: ignore[attr-defined]
    added = log.add_top_ups(log.learner_log(session_id), [items])
    assert added is not None, "the pool has no room"
    assignment = log.assign(session_id, annotator_id)
    assert assignment.query is not None, assignment
    assert assignment.query.items == tuple(items), assignment
    return assignment.query


def shown_to(labeling: object, session_id: int, name: str = "terminal") -> object:
    """The progress of the session's annotator ``name`` (added without a link if new): their query, given now."""
    person = labeling.annotator(session_id, name)  # type: ignore[attr-defined]
    return labeling.progress_for(session_id, person.id)  # type: ignore[attr-defined]
