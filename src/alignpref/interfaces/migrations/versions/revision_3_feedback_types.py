"""Feedback types: a session's response model, and each answer's type and full ranking.

Revision ID: 3
Revises: 2
Create Date: 2026-12-15

``sessions.feedback`` holds the session's response model as its config (JSON,
``{"model": "weak", "delta": 0.1}``); ``answers.answer_type`` the model's name at the time of the
answer; ``answers.ranking`` a ranking's items, best first (``NULL`` for the other types). The
``choice`` column keeps the answer's one item: the chosen item, ``-1`` for "about equal"
(:data:`alignpref.response.ABOUT_EQUAL`), the item ranked first. Rows from before this revision
are choices (the server defaults), which they were.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

from alignpref.errors import StateError

revision = "3"
down_revision: str | None = "2"
branch_labels: str | None = None
depends_on: str | None = None

#: What a session from before this revision used: best-of-k choices.
CHOICE_CONFIG = '{"model": "choice"}'


def upgrade() -> None:
    """Add the three columns (existing rows are choices) and record the version."""
    # A constant server default: SQLite adds such a column in place (ALTER TABLE ADD COLUMN), no table copy.
    op.add_column("sessions", sa.Column("feedback", sa.JSON(), nullable=False, server_default=CHOICE_CONFIG))
    op.add_column("answers", sa.Column("answer_type", sa.String(16), nullable=False, server_default="choice"))
    op.add_column("answers", sa.Column("ranking", sa.JSON(), nullable=True))
    op.execute(sa.text("UPDATE store_info SET value = :new WHERE key = 'schema_version'").bindparams(new=revision))


def downgrade() -> None:
    """Drop the three columns and record version 2; refused while the database holds other answers than choices.

    Version 2 knows only choices: an "about equal" (``choice = -1``) or a ranking would replay wrongly there.
    """
    others = op.get_bind().execute(sa.text("SELECT COUNT(*) FROM answers WHERE answer_type <> 'choice'")).scalar()
    if others:
        raise StateError(f"the database holds {others} answers other than choices, which schema version 2 cannot keep")
    # ALTER TABLE DROP COLUMN (SQLite 3.35 and later): a batch copy of a table that others reference would break them.
    op.drop_column("answers", "ranking")
    op.drop_column("answers", "answer_type")
    op.drop_column("sessions", "feedback")
    op.execute(sa.text("UPDATE store_info SET value = :old WHERE key = 'schema_version'").bindparams(old=down_revision))
