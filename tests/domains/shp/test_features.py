"""compute_features: the 11 columns, the on-disk cache, normalization and bad input."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from shp_helpers import pair, read_records

from alignpref.domains.shp import (
    FEATURE_NAMES,
    Community,
    FeatureBackend,
    FeatureScaling,
    FeatureTable,
    ReadabilityScorer,
    VaderSentimentScorer,
    compute_features,
    normalize,
    offline_backend,
)
from alignpref.errors import InvalidInputError, ResourceUnavailableError


@dataclass
class Counting:
    """Wraps a scorer and records every text it is asked to score."""

    inner: Any
    seen: list[str] = field(default_factory=list)

    @property
    def key(self) -> str:
        return self.inner.key

    @property
    def columns(self) -> tuple[str, ...]:
        return self.inner.columns

    @property
    def uses_post(self) -> bool:
        return self.inner.uses_post

    def score(self, comments: Sequence[str], posts: Sequence[str]) -> NDArray[np.float64]:
        self.seen.extend(comments)
        return self.inner.score(comments, posts)


@dataclass
class PostLength:
    """A post-dependent toy feature: the length of the comment's post."""

    key: str = "toy/post-length"
    columns: tuple[str, ...] = ("post_length",)
    uses_post: bool = True
    calls: int = 0

    def score(self, comments: Sequence[str], posts: Sequence[str]) -> NDArray[np.float64]:
        self.calls += 1
        return np.array([[len(p)] for p in posts], dtype=np.float64).reshape(-1, 1)


@pytest.fixture
def fresh_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("ALIGNPREF_CACHE_DIR", str(tmp_path))
    return tmp_path


@pytest.fixture(scope="module")
def small_pets(stackexchange: Path) -> Community:
    return Community.from_records(read_records(stackexchange / "pets.jsonl.gz", n_posts=6), name="pets")


def test_offline_features_of_real_comments(offline: FeatureBackend, small_pets: Community) -> None:
    table = compute_features(small_pets, offline)
    assert table.names == FEATURE_NAMES
    assert len(FEATURE_NAMES) == 11
    assert table.values.shape == (small_pets.n_comments, 11)
    assert np.isfinite(table.values).all()
    assert table.backend == "offline-vader"
    for name in ("emotion", "sentiment"):
        assert np.all(np.abs(table.column(name)) <= 1)
    for name in ("hate", "irony", "offensive"):
        assert np.all((table.column(name) >= 0) & (table.column(name) <= 1))
    assert np.all(table.column("relevance") > 0.1)  # answers to the question asked
    expected = ReadabilityScorer().score([small_pets.comments[0]], [""])[0]
    np.testing.assert_allclose(table.values[0, 5:10], expected)


def test_second_call_reads_the_cache(offline: FeatureBackend, small_pets: Community, fresh_cache: Path) -> None:
    scorers = [Counting(s) for s in offline.scorers]
    counting = FeatureBackend("offline-vader", tuple(scorers))
    first = compute_features(small_pets, counting)
    assert all(len(s.seen) == small_pets.n_comments for s in scorers)
    assert (fresh_cache / "features" / "features.sqlite3").is_file()
    for s in scorers:
        s.seen.clear()
    second = compute_features(small_pets, counting)
    assert all(s.seen == [] for s in scorers)
    np.testing.assert_array_equal(first.values, second.values)


def test_only_new_texts_are_computed(fresh_cache: Path) -> None:
    vader = Counting(VaderSentimentScorer())
    backend = FeatureBackend("toy", (vader,))
    compute_features(Community.from_records([pair("p1", "good answer", "bad answer")], name="a"), backend)
    again = Community.from_records([pair("p1", "good answer", "new answer"), pair("p2", "x y", "bad answer")], name="b")
    vader.seen.clear()
    compute_features(again, backend)
    assert sorted(vader.seen) == ["new answer", "x y"]


def test_duplicate_texts_are_computed_once(fresh_cache: Path) -> None:
    vader = Counting(VaderSentimentScorer())
    community = Community.from_records([pair("p1", "same", "other"), pair("p2", "same", "third")], name="dup")
    table = compute_features(community, FeatureBackend("toy", (vader,)), cache=False)
    assert sorted(vader.seen) == ["other", "same", "third"]
    assert table.values[0, 0] == table.values[2, 0]
    assert not (fresh_cache / "features").exists()  # cache=False neither reads nor writes


def test_post_dependent_features_are_keyed_by_the_post(fresh_cache: Path) -> None:
    toy = PostLength()
    records = [pair("p1", "same", "b", history="short?"), pair("p2", "same", "c", history="a longer question?")]
    table = compute_features(Community.from_records(records, name="toy"), FeatureBackend("toy", (toy,)))
    assert table.column("post_length").tolist() == [6, 6, 18, 18]
    compute_features(Community.from_records(records, name="toy"), FeatureBackend("toy", (toy,)))
    assert toy.calls == 1


def test_scorers_with_another_key_do_not_share_values(fresh_cache: Path) -> None:
    community = Community.from_records([pair("p1", "a b c", "d e f")], name="toy")
    compute_features(community, FeatureBackend("toy", (PostLength(),)))
    other = PostLength(key="toy/post-length-v2")
    compute_features(community, FeatureBackend("toy", (other,)))
    assert other.calls == 1


def test_a_scorer_returning_the_wrong_shape_is_reported(fresh_cache: Path) -> None:
    class Broken(PostLength):
        def score(self, comments: Sequence[str], posts: Sequence[str]) -> NDArray[np.float64]:
            return np.zeros((len(comments), 2))

    with pytest.raises(InvalidInputError, match="returned shape"):
        compute_features(Community.from_records([pair("p1", "a", "b")], name="t"), FeatureBackend("t", (Broken(),)))


def test_bad_arguments(small_pets: Community, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(InvalidInputError, match="community"):
        compute_features(["a comment"])  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="backend"):
        compute_features(small_pets, "bert")
    with pytest.raises(InvalidInputError, match="backend"):
        compute_features(small_pets, 3)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="tweeteval_data"):
        compute_features(small_pets, "roberta", tweeteval_data="somewhere")
    monkeypatch.delenv("ALIGNPREF_TWEETEVAL_DIR", raising=False)
    with pytest.raises(ResourceUnavailableError, match="none is shipped"):
        offline_backend(sentiment="tfidf")  # no sentiment classifier ships: it needs TweetEval data
    with pytest.raises(InvalidInputError, match="sentiment"):
        offline_backend("anywhere", sentiment="roberta")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="not a TweetEval datasets folder"):
        compute_features(small_pets, tweeteval_data=Path("nowhere"))


def test_backend_columns_from_a_tweeteval_folder(tiny_tweeteval: Path) -> None:
    backend = offline_backend(tiny_tweeteval, sentiment="tfidf")
    assert backend.names == FEATURE_NAMES
    assert backend.name == "offline-tfidf"
    assert backend.scorers[0].columns == ("emotion", "hate", "irony", "offensive", "sentiment")
    assert offline_backend(tiny_tweeteval).names == offline_backend().names == FEATURE_NAMES


# ----------------------------------------------------------------------------- normalization


def table(values: Any, names: tuple[str, ...] = ("a", "b")) -> FeatureTable:
    return FeatureTable(np.asarray(values, dtype=np.float64), names, "toy")


def test_normalize_uses_the_source_statistics_for_both() -> None:
    source = table([[1.0, 10.0], [3.0, 10.0], [5.0, 10.0]])  # means (3, 10); std (sqrt(8/3), 0)
    target = table([[3.0, 12.0], [7.0, 8.0]])
    z_source, z_target = normalize(source, target)
    std = np.sqrt(8 / 3)
    np.testing.assert_allclose(z_source.values, [[-2 / std, 0], [0, 0], [2 / std, 0]])
    np.testing.assert_allclose(z_target.values, [[0, 2], [4 / std, -2]])  # constant column: centred, scale 1
    np.testing.assert_allclose(z_source.values.mean(axis=0), 0, atol=1e-12)
    assert z_target.names == ("a", "b")
    assert z_target.backend == "toy+z-score"
    scaling = FeatureScaling.fit(source)
    np.testing.assert_allclose(scaling.mean, [3, 10])
    np.testing.assert_allclose(scaling.scale, [std, 1])


def test_normalize_real_features_is_unit_variance_on_the_source(offline: FeatureBackend, small_pets: Community) -> None:
    features = compute_features(small_pets, offline)
    z, _ = normalize(features, features)
    varying = features.values.std(axis=0) > 0
    np.testing.assert_allclose(z.values.std(axis=0)[varying], 1.0)


def test_normalize_bad_input() -> None:
    with pytest.raises(InvalidInputError, match="do not match"):
        normalize(table([[1, 2], [3, 4]]), table([[1, 2]], ("a", "c")))
    with pytest.raises(InvalidInputError, match="at least 2 comments"):
        normalize(table([[1, 2]]), table([[1, 2]]))
    with pytest.raises(InvalidInputError, match="target"):
        normalize(table([[1, 2], [3, 4]]), np.zeros((2, 2)))  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="names"):
        table([[1, 2, 3]])
    with pytest.raises(InvalidInputError, match="non-finite"):
        table([[1, np.nan]])
    with pytest.raises(InvalidInputError, match="no feature"):
        table([[1, 2]]).column("c")
