"""On-disk store of computed feature values: SQLite, keyed by (scorer, item).

``scorer`` names the scorer and its model/version (e.g.
``readability/textstat==0.7.8``); ``item`` is the SHA-256 of the comment text
(of post and comment for features that read the post). A value is the
float64 vector of the scorer's columns for that item.
"""

from __future__ import annotations

import hashlib
import sqlite3
from collections.abc import Iterator, Mapping, Sequence
from contextlib import closing, contextmanager
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

_CHUNK = 500  # SQLite limits the number of '?' parameters of one statement


def item_key(comment: str, post: str | None = None) -> str:
    """Cache key of one comment (and its post, for features that depend on it)."""
    text = comment if post is None else f"{post}\x00{comment}"
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


class FeatureStore:
    """Feature vectors in one SQLite file, created on first use."""

    def __init__(self, path: Path) -> None:
        self.path = path
        with self._connect() as db:
            db.execute(
                "CREATE TABLE IF NOT EXISTS features ("
                " scorer TEXT NOT NULL, item TEXT NOT NULL, vec BLOB NOT NULL, PRIMARY KEY (scorer, item))"
            )

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        with closing(sqlite3.connect(self.path, timeout=60)) as db, db:
            yield db

    def get(self, scorer: str, items: Sequence[str]) -> dict[str, NDArray[np.float64]]:
        """Stored vectors of those ``items`` that are stored."""
        found: dict[str, NDArray[np.float64]] = {}
        with self._connect() as db:
            for start in range(0, len(items), _CHUNK):
                chunk = items[start : start + _CHUNK]
                rows = db.execute(
                    f"SELECT item, vec FROM features WHERE scorer = ? AND item IN ({','.join('?' * len(chunk))})",
                    (scorer, *chunk),
                )
                found.update((item, np.frombuffer(vec, dtype=np.float64)) for item, vec in rows)
        return found

    def put(self, scorer: str, values: Mapping[str, NDArray[np.float64]]) -> None:
        """Store (or replace) the vectors of ``values``."""
        with self._connect() as db:
            db.executemany(
                "INSERT OR REPLACE INTO features (scorer, item, vec) VALUES (?, ?, ?)",
                ((scorer, item, np.asarray(vec, dtype=np.float64).tobytes()) for item, vec in values.items()),
            )
