"""Helpers of the SHP domain tests: reading and writing SHP records."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any


def read_records(path: Path, n_posts: int | None = None) -> list[dict[str, Any]]:
    """The SHP records of ``path`` (JSON lines, gzip if it ends in ``.gz``), only those of its first
    ``n_posts`` posts if given."""
    raw = path.read_bytes()
    text = (gzip.decompress(raw) if path.name.endswith(".gz") else raw).decode("utf-8")
    records = [json.loads(line) for line in text.split("\n") if line.strip()]
    if n_posts is None:
        return records
    posts = list(dict.fromkeys(r["post_id"] for r in records))[:n_posts]
    return [r for r in records if r["post_id"] in posts]


def write_jsonl(path: Path, records: list[dict[str, Any]]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    return path


def pair(
    post: str, a: str, b: str, *, history: str = "A question?", label: int | None = 1, **extra: Any
) -> dict[str, Any]:
    """A minimal SHP record comparing comment texts ``a`` and ``b`` of post ``post``."""
    return {"post_id": post, "history": history, "human_ref_A": a, "human_ref_B": b, "labels": label, **extra}
