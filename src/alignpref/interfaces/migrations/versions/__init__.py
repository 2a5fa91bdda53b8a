"""The revisions of the labeling schema, one module each (loaded by Alembic)."""
