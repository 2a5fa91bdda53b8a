"""Migrations of the labeling database (Alembic), run by :class:`~alignpref.interfaces.store.Store` when it opens one.

A revision's id is the schema version it makes. The first, ``2``, is the schema of version 2
as alignpref made it before it used Alembic (``versions/revision_2_labeling_tables.py``).
Every revision also writes its id to ``store_info.schema_version``, the key an alignpref from
before Alembic compares with the one version it knows, so such a release refuses a database
that a newer revision changed.

:func:`upgrade` brings a database to the newest revision: a new database gets every table; a
database made before Alembic (no ``alembic_version`` table) is adopted by its stored schema
version, version 1 first getting the one table version 2 added (``operator_sessions``); a
database at an older revision runs the revisions after it. It is called with the store's
write lock held, inside that transaction, so that processes opening one database at once
migrate it once.

Adding a revision, for a developer: on an SQLite file at the newest revision (opened once by a
``Store``), let Alembic compare it with the ORM classes of :mod:`alignpref.interfaces.store`::

    from alembic import command
    from sqlalchemy import create_engine
    from alignpref.interfaces import migrations

    with create_engine("sqlite:///labels.sqlite").begin() as connection:
        command.revision(migrations.config(connection), "what changed", autogenerate=True, rev_id="3")

(``script.py.mako`` makes its ``upgrade`` and ``downgrade`` also set ``store_info.schema_version``),
then check the new file and add a test that upgrades a database of the revision before it.
"""

from __future__ import annotations

import functools

from alembic import command
from alembic.config import Config
from alembic.operations import Operations
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util import CommandError
from sqlalchemy import inspect, text
from sqlalchemy.engine import Connection

from alignpref.errors import StateError
from alignpref.interfaces.migrations.versions import revision_2_labeling_tables

# The revision a database made before Alembic, at schema version 1 or 2, is adopted as.
_ADOPTED_AS = revision_2_labeling_tables.revision


def config(connection: Connection | None = None) -> Config:
    """Alembic's configuration for the migrations of this package, running on ``connection``."""
    settings = Config()
    settings.set_main_option("script_location", "alignpref.interfaces:migrations")
    settings.set_main_option("file_template", "revision_%%(rev)s_%%(slug)s")
    settings.attributes["connection"] = connection
    return settings


@functools.cache
def _script() -> ScriptDirectory:
    return ScriptDirectory.from_config(config())


def head() -> str:
    """The newest revision: the schema version this alignpref writes."""
    newest = _script().get_current_head()
    assert newest is not None
    return newest


def stored_schema_version(connection: Connection) -> str | None:
    """The schema version in ``store_info`` (``None``: a new database)."""
    if not inspect(connection).has_table("store_info"):
        return None
    found = connection.execute(text("SELECT value FROM store_info WHERE key = 'schema_version'")).scalar()
    return None if found is None else str(found)


def upgrade(connection: Connection) -> None:
    """Bring the database on ``connection`` to :func:`head` (call it in a transaction holding the write lock).

    Raises:
        StateError: the database has a schema version this alignpref does not know (a newer
            alignpref made it), or its two records of the version disagree.
    """
    newest = head()
    current = MigrationContext.configure(connection).get_current_revision()
    if current is None:
        found = stored_schema_version(connection)
        if found is not None:
            _adopt(connection, found)
            command.stamp(config(connection), _ADOPTED_AS)
            current = _ADOPTED_AS
    if current != newest:
        if current is not None:
            try:
                _script().get_revision(current)
            except CommandError as error:
                raise StateError(
                    f"the database has schema version {current}, newer than this alignpref knows ({newest}); "
                    "open it with the alignpref that made it"
                ) from error
        command.upgrade(config(connection), "head")
    found = stored_schema_version(connection)
    if found != newest:
        raise StateError(f"the database has schema version {found}, this alignpref needs {newest}")


def _adopt(connection: Connection, found: str) -> None:
    """Bring a database made before Alembic, at schema version ``found``, to the revision it is adopted as."""
    if found == "1":
        with Operations.context(MigrationContext.configure(connection)):
            revision_2_labeling_tables.create_operator_sessions()
        connection.execute(
            text("UPDATE store_info SET value = :new WHERE key = 'schema_version'"), {"new": _ADOPTED_AS}
        )
    elif found != _ADOPTED_AS:
        raise StateError(f"the database has schema version {found}, this alignpref needs {head()}")
