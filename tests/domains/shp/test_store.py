"""The SQLite feature store: vectors keyed by (scorer, item), read back in chunks below SQLite's parameter limit."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from alignpref.domains.shp._store import FeatureStore, item_key


def test_vectors_come_back_exactly_across_several_query_chunks(tmp_path: Path, rng: np.random.Generator) -> None:
    store = FeatureStore(tmp_path / "features.sqlite3")
    keys = [item_key(f"comment {i}") for i in range(1201)]  # three chunks of at most 500 parameters
    values = {key: rng.standard_normal(3) * 10.0 ** rng.integers(-300, 300) for key in keys}
    store.put("readability/textstat==0.7.8", values)
    missing = item_key("never stored")
    found = store.get("readability/textstat==0.7.8", [*keys, missing])
    assert set(found) == set(keys)
    for key in keys:
        np.testing.assert_array_equal(found[key], values[key])


def test_scorers_are_kept_apart_and_a_put_replaces(tmp_path: Path) -> None:
    path = tmp_path / "features.sqlite3"
    key = item_key("a comment")
    FeatureStore(path).put("sentiment/vader==3.3.2", {key: np.array([1.0, 2.0])})
    reopened = FeatureStore(path)  # the table survives reopening
    assert reopened.get("readability/textstat==0.7.8", [key]) == {}
    reopened.put("sentiment/vader==3.3.2", {key: np.array([3.0])})
    np.testing.assert_array_equal(reopened.get("sentiment/vader==3.3.2", [key])[key], [3.0])


def test_the_key_of_a_comment_depends_on_its_post() -> None:
    assert item_key("text") == item_key("text")
    assert item_key("text") != item_key("text", post="a post")
    assert item_key("text", post="a post") != item_key("text", post="another post")
