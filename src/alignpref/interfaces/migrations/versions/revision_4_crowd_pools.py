"""Crowd labeling: a session's pool settings, its pool of queries, assignments and the order of its answers.

Revision ID: 4
Revises: 3
Create Date: 2026-12-15

``sessions.pool_size``, ``sessions.redundancy`` and ``sessions.assignment_timeout`` (seconds) are the
crowd settings; rows from before this revision get 1, 1 and 600, which is today's one query at a time.
``pool_queries`` holds the top-ups of a crowd session's pool, each with the session revision that
made it; a row of ``assignments`` makes a shown query the assignment of a pool query to one annotator
until its ``expires_at``; ``answers.revision`` orders a crowd session's answers with its top-ups (the
log that replay follows). The new columns are NULL or their defaults in the rows of older sessions,
which replay as before. Two new tables rather than columns of ``queries``: SQLite can drop neither a
column with a foreign key nor a table others point into, so the downgrade can drop them.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

from alignpref.errors import StateError

revision = "4"
down_revision: str | None = "3"
branch_labels: str | None = None
depends_on: str | None = None


def upgrade() -> None:
    """Add the settings (older sessions get today's behaviour), the pool table and the assignment columns."""
    # Constant server defaults and nullable columns: SQLite adds them in place (ALTER TABLE ADD COLUMN).
    op.add_column("sessions", sa.Column("pool_size", sa.Integer(), nullable=False, server_default="1"))
    op.add_column("sessions", sa.Column("redundancy", sa.Integer(), nullable=False, server_default="1"))
    op.add_column("sessions", sa.Column("assignment_timeout", sa.Integer(), nullable=False, server_default="600"))
    op.create_table(
        "pool_queries",
        sa.Column("id", sa.Integer(), primary_key=True),
        sa.Column("session_id", sa.Integer(), sa.ForeignKey("sessions.id"), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("step", sa.Integer(), nullable=False),
        sa.Column("items", sa.JSON(), nullable=False),
        sa.Column("added_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("withdrawn_at", sa.DateTime(timezone=True), nullable=True),
        sa.UniqueConstraint("session_id", "position", name="one_pool_query_per_position"),
    )
    op.create_table(
        "assignments",
        sa.Column("query_id", sa.Integer(), sa.ForeignKey("queries.id"), primary_key=True),
        sa.Column("pool_query_id", sa.Integer(), sa.ForeignKey("pool_queries.id"), nullable=False),
        sa.Column("annotator_id", sa.Integer(), sa.ForeignKey("annotators.id"), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=False),
    )
    op.add_column("answers", sa.Column("revision", sa.Integer(), nullable=True))
    op.execute(sa.text("UPDATE store_info SET value = :new WHERE key = 'schema_version'").bindparams(new=revision))


def downgrade() -> None:
    """Drop what :func:`upgrade` added and record version 3; refused while the database holds a crowd session.

    Version 3 knows one query at a time: a crowd session's pool, assignments and order of answers would be lost.
    """
    crowd = (
        op.get_bind().execute(sa.text("SELECT COUNT(*) FROM sessions WHERE pool_size <> 1 OR redundancy <> 1")).scalar()
    )
    if crowd:
        raise StateError(f"the database holds {crowd} crowd sessions, which schema version 3 cannot keep")
    # ALTER TABLE DROP COLUMN (SQLite 3.35 and later): a batch copy of a table that others reference would break them.
    op.drop_column("answers", "revision")
    op.drop_table("assignments")
    op.drop_table("pool_queries")
    op.drop_column("sessions", "assignment_timeout")
    op.drop_column("sessions", "redundancy")
    op.drop_column("sessions", "pool_size")
    op.execute(sa.text("UPDATE store_info SET value = :old WHERE key = 'schema_version'").bindparams(old=down_revision))
