"""A labeling history written by an older alignpref, and a description of what a store reads back from it.

The databases in ``legacy_databases/`` were made by this file run against the alignpref of
schema version 1 (commit fc3b302^) and of schema version 2 (commit 3a3c45f, the last before
Alembic), from a checkout of each:

    git archive COMMIT src | tar -x -C /tmp/alignpref-COMMIT
    PYTHONPATH=/tmp/alignpref-COMMIT/src:tests/interfaces python tests/interfaces/legacy_history.py \\
        --version N --postgres postgresql+psycopg://USER:PASSWORD@HOST:PORT/EMPTY_DATABASE

It writes, for each of SQLite and PostgreSQL, the database as SQL (SQLite's ``iterdump``;
``pg_dump --inserts`` without owners, privileges and psql's ``\\restrict`` lines) and
:func:`describe` of it as read by that older code. The tests load the SQL, open it with
today's store, which upgrades it, and compare :func:`describe` with what the old code read.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sqlite3
import subprocess
import tempfile
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
DATA = HERE / "legacy_databases"
FEATURES = "tiny_problems:feature_problem"
TEXT = "tiny_problems:text_problem"
SESSION_NAMES = ("features", "texte à deux — ✓", "empty")
TOKENS = {"alice": "legacy-alice-token", "carol": "legacy-carol-token"}
OPERATOR_TOKEN = "legacy-operator-token"
OPERATOR_LOGIN = "legacy-operator-login"
SETTING_KEYS = ("schema_version", "operator_token_sha256")


def sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def build(store: Any) -> None:
    """Write the history: three sessions, an undo and a second answer, a finished session, snapshots, a login."""
    from alignpref.interfaces.session import Labeling

    labeling = Labeling(store)
    store.set_setting("operator_token_sha256", sha256(OPERATOR_TOKEN))
    features = labeling.create_session(
        SESSION_NAMES[0], FEATURES, "mutual_information", 5, learner_seed=7, n_samples=50
    )
    alice = store.add_annotator(features.id, "alice", sha256(TOKENS["alice"]))
    bob = store.add_annotator(features.id, "bob", None)
    query = labeling.progress(features.id).query
    progress = labeling.answer(features.id, alice.id, query.id, query.items[0])
    progress = labeling.answer(features.id, alice.id, progress.query.id, progress.query.items[1])
    progress = labeling.undo(features.id, alice.id, progress.last_answer.id)
    progress = labeling.answer(features.id, alice.id, progress.query.id, progress.query.items[0])
    labeling.answer(features.id, bob.id, progress.query.id, progress.query.items[1])  # leaves a query pending

    text = labeling.create_session(SESSION_NAMES[1], TEXT, "random", 2, seed=3, learner_seed=11, n_samples=20)
    carol = store.add_annotator(text.id, "carol", sha256(TOKENS["carol"]))
    for _ in range(2):
        query = labeling.progress(text.id).query
        labeling.answer(text.id, carol.id, query.id, max(query.items))

    labeling.create_session(SESSION_NAMES[2], FEATURES, "random", 3, learner_seed=1, n_samples=10)
    if hasattr(store, "add_operator_session"):  # schema version 2
        # Expires a century after it was made, so that it is still valid when the tests read it.
        store.add_operator_session(sha256(OPERATOR_LOGIN), timedelta(days=36500))


def _time(value: datetime | None) -> str | None:
    """The time in UTC, ISO 8601 (every time a store returns knows its zone)."""
    if value is None:
        return None
    assert value.tzinfo is not None, f"{value} has no time zone"
    return value.astimezone(UTC).isoformat()


def _query(query: Any) -> dict[str, Any] | None:
    if query is None:
        return None
    return {
        "id": query.id,
        "session_id": query.session_id,
        "position": query.position,
        "step": query.step,
        "items": list(query.items),
        "shown_at": _time(query.shown_at),
    }


def _answer(answer: Any) -> dict[str, Any] | None:
    if answer is None:
        return None
    return {
        "id": answer.id,
        "query": _query(answer.query),
        "annotator_id": answer.annotator_id,
        "choice": answer.choice,
        "answered_at": _time(answer.answered_at),
        "undone_at": _time(answer.undone_at),
    }


def _session(session: Any) -> dict[str, Any]:
    names = (
        "id",
        "name",
        "domain",
        "policy",
        "budget",
        "problem_seed",
        "learner_seed",
        "n_samples",
        "learner_fingerprint",
    )
    return {name: getattr(session, name) for name in names} | {"created_at": _time(session.created_at)}


def _annotator(annotator: Any) -> dict[str, Any]:
    return {
        "id": annotator.id,
        "session_id": annotator.session_id,
        "name": annotator.name,
        "created_at": _time(annotator.created_at),
    }


def _snapshot(store: Any, answer_id: int) -> str | None:
    """SHA-256 of the learner snapshot stored for the answer, if one is."""
    found = store.latest_snapshot([answer_id])
    return None if found is None else hashlib.sha256(found[1]).hexdigest()


def describe(store: Any) -> dict[str, Any]:
    """Everything the store's reading methods return for the history, as JSON-ready values (times in UTC)."""
    described: dict[str, Any] = {"settings": {key: store.get_setting(key) for key in SETTING_KEYS}, "sessions": {}}
    for name in SESSION_NAMES:
        session = store.session_by_name(name)
        state = store.state(session.id)
        annotators = store.annotators_of(session.id)
        query_ids = [row.query_id for row in store.answer_log(session.id)]
        if state.latest_query is not None:
            query_ids.append(state.latest_query.id)
        described["sessions"][name] = {
            "session": _session(session),
            "by_id": _session(store.session(session.id)),
            "revision": state.revision,
            "answers": [_answer(answer) for answer in state.answers],
            "latest_query": _query(state.latest_query),
            "latest_answer": _answer(state.latest_answer),
            "pending": _query(state.pending),
            "complete": state.complete,
            "annotators": [_annotator(annotator) for annotator in annotators],
            "annotators_by_name": [_annotator(store.annotator_by_name(session.id, a.name)) for a in annotators],
            "queries": [_query(store.query(query_id)) for query_id in sorted(set(query_ids))],
            "log": [row.as_json() for row in store.answer_log(session.id)],
            "snapshots": {str(answer.id): _snapshot(store, answer.id) for answer in state.answers},
        }
    described["by_token"] = {}
    for person, token in TOKENS.items():
        annotator, stored_hash = store.annotator_by_token_hash(sha256(token))
        described["by_token"][person] = {"annotator": _annotator(annotator), "hash": stored_hash}
    if hasattr(store, "operator_session"):  # schema version 2
        login = store.operator_session(sha256(OPERATOR_LOGIN))
        described["operator_login"] = None if login is None else {"hash": login[0], "expires_at": _time(login[1])}
    described["summaries"] = [
        {
            "session": _session(summary.session),
            "n_answers": summary.n_answers,
            "n_annotators": summary.n_annotators,
            "last_answer_at": _time(summary.last_answer_at),
        }
        for summary in store.summaries()
    ]
    return described


def dump_postgresql(url: str) -> str:
    """The database at ``url`` as SQL that a plain SQL connection can run (psql's meta-commands left out)."""
    from sqlalchemy.engine import make_url

    parsed = make_url(url)
    command = ["pg_dump", "--inserts", "--no-owner", "--no-privileges", "--no-comments", str(parsed.database)]
    command += ["-h", str(parsed.host), "-p", str(parsed.port or 5432), "-U", str(parsed.username)]
    dumped = subprocess.run(
        command, check=True, capture_output=True, text=True, env={"PGPASSWORD": str(parsed.password)}
    ).stdout
    return "".join(line for line in dumped.splitlines(keepends=True) if not line.startswith("\\"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--version", required=True, choices=["1", "2"], help="schema version of the alignpref on PYTHONPATH"
    )
    parser.add_argument("--postgres", required=True, help="URL of an empty PostgreSQL database (its tables are made)")
    arguments = parser.parse_args()

    from alignpref.interfaces.store import SCHEMA_VERSION, Store

    assert arguments.version == SCHEMA_VERSION, f"the alignpref on PYTHONPATH has schema version {SCHEMA_VERSION}"
    DATA.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "labels.sqlite"
        store = Store(path)
        build(store)
        described = describe(store)
        store.close()
        with sqlite3.connect(path) as connection:
            dumped = "\n".join(connection.iterdump()) + "\n"
        (DATA / f"v{arguments.version}.sqlite.sql").write_text(dumped)
        (DATA / f"v{arguments.version}.sqlite.json").write_text(json.dumps(described, indent=1, ensure_ascii=False))

    store = Store(arguments.postgres)
    build(store)
    described = describe(store)
    store.close()
    (DATA / f"v{arguments.version}.postgresql.sql").write_text(dump_postgresql(arguments.postgres))
    (DATA / f"v{arguments.version}.postgresql.json").write_text(json.dumps(described, indent=1, ensure_ascii=False))


if __name__ == "__main__":
    main()
