"""${message}

Revision ID: ${up_revision}
Revises: ${down_revision | comma,n}
Create Date: ${create_date}
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
${imports if imports else ""}

revision = ${repr(up_revision)}
down_revision = ${repr(down_revision)}
branch_labels = ${repr(branch_labels)}
depends_on = ${repr(depends_on)}


def upgrade() -> None:
    """${message}."""
    ${upgrades if upgrades else "pass"}
    op.execute(sa.text("UPDATE store_info SET value = :new WHERE key = 'schema_version'").bindparams(new=revision))


def downgrade() -> None:
    """Undo :func:`upgrade`."""
    ${downgrades if downgrades else "pass"}
    op.execute(
        sa.text("UPDATE store_info SET value = :old WHERE key = 'schema_version'").bindparams(old=down_revision)
    )
