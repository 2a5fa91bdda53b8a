"""SHP loading: local files in SHP's format, the hub path, grouping, and bad input."""

from __future__ import annotations

import gzip
import json
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shp_helpers import pair, read_records, write_jsonl

from alignpref.domains.shp import SHP_BUILTIN_DATASETS, SHP_HUB_DATASET, Community, load_shp
from alignpref.errors import InvalidInputError, ResourceUnavailableError


def check_grouping(community: Community) -> None:
    """Comments contiguous by post, every post with >= 2 comments, pairs inside one post."""
    groups = community.groups
    assert groups.shape == (community.n_comments,)
    assert np.all(np.diff(groups) >= 0)
    assert np.array_equal(np.unique(groups), np.arange(community.n_posts))
    assert np.bincount(groups).min() >= 2
    assert np.all(groups[community.pairs[:, 0]] == groups[community.pairs[:, 1]])
    assert all(text.strip() for text in community.comments)


def test_pets_file_matches_the_summary(stackexchange: Path) -> None:
    summary = json.loads((stackexchange / "summary.json").read_text())["pets"]
    pets = load_shp(stackexchange / "pets.jsonl.gz")
    assert pets.name == "pets"
    assert pets.n_posts == summary["posts_ge2_answers"] == 162
    # posts with a single answer have no pair, so never reach the file
    assert pets.n_comments == summary["answers"] - summary["answers_per_post"]["1"] == 405
    assert pets.pairs.shape == (summary["pairs"], 2)
    assert np.isnan(pets.pair_labels).sum() == summary["pairs_tied_scores"]
    assert set(pets.pair_labels[~np.isnan(pets.pair_labels)]) == {0.0, 1.0}
    assert pets.skipped == {}
    check_grouping(pets)


def test_pairs_point_at_the_right_texts_and_labels(stackexchange: Path) -> None:
    records = read_records(stackexchange / "pets.jsonl.gz")
    pets = load_shp(stackexchange / "pets.jsonl.gz")
    for k in (0, 17, len(records) - 1):
        a, b = pets.pairs[k]
        assert pets.comments[a] == records[k]["human_ref_A"]
        assert pets.comments[b] == records[k]["human_ref_B"]
        assert pets.comment_ids[a] == records[k]["c_root_id_A"]
        assert pets.comment_scores[a] == records[k]["score_A"]
        assert pets.post_texts[pets.groups[a]] == records[k]["history"]
        assert pets.post_ids[pets.groups[a]] == records[k]["post_id"]
        label = records[k]["labels"]
        assert np.isnan(pets.pair_labels[k]) if label is None else pets.pair_labels[k] == label


def test_beer_keeps_the_full_shp_metadata(stackexchange: Path) -> None:
    beer = load_shp(stackexchange / "beer.jsonl.gz")
    records = read_records(stackexchange / "beer.jsonl.gz")
    ids = {(r["post_id"], r[f"c_root_id_{s}"]) for r in records for s in "AB"}
    assert beer.n_comments == len(ids) == 1338
    assert beer.n_posts == 410
    assert not np.isnan(beer.comment_created_utc).any()
    first = records[0]
    a = beer.comment_ids.index(first["c_root_id_A"])
    b = beer.comment_ids.index(first["c_root_id_B"])
    assert beer.comment_created_utc[a] == first["created_at_utc_A"]
    assert beer.comment_created_utc[b] - beer.comment_created_utc[a] == first["seconds_difference"]
    check_grouping(beer)


def test_split_keeps_only_that_split(stackexchange: Path) -> None:
    train = load_shp(stackexchange / "pets.jsonl.gz", split="train")
    test = load_shp(stackexchange / "pets.jsonl.gz", split="test")
    assert train.pairs.shape[0] == 281
    assert test.pairs.shape[0] == 22
    assert set(train.post_splits) == {"train"}
    assert set(test.post_splits) == {"test"}
    assert not set(train.post_ids) & set(test.post_ids)


def test_folder_of_communities_and_shp_layout(stackexchange: Path, tmp_path: Path) -> None:
    from_folder = load_shp(stackexchange, subreddit="philosophy")
    from_file = load_shp(stackexchange / "philosophy.jsonl.gz")
    assert from_folder.comments == from_file.comments
    assert from_folder.name == "philosophy"
    # SHP's own layout: <subreddit>/{train,validation,test}.json, the split only in file name and domain
    records = read_records(stackexchange / "philosophy.jsonl.gz")
    for split in ("train", "validation", "test"):
        rows = [{k: v for k, v in r.items() if k != "split"} for r in records if r["split"] == split]
        write_jsonl(tmp_path / "askphilosophy" / f"{split}.json", rows)
    layout = load_shp(tmp_path, subreddit="askphilosophy")
    assert layout.name == "askphilosophy"
    assert sorted(layout.comments) == sorted(from_file.comments)
    test = load_shp(tmp_path / "askphilosophy", split="test")
    assert test.pairs.shape[0] == 18
    assert set(test.post_splits) == {"test"}


def test_builtin_name_reads_the_shipped_folder_from_anywhere(
    stackexchange: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert SHP_BUILTIN_DATASETS == ("stackexchange",)
    assert stackexchange.parent.name == "datasets"
    assert stackexchange.parent.parent.name == "alignpref"
    monkeypatch.chdir(tmp_path)
    write_jsonl(tmp_path / "stackexchange" / "pets.jsonl", [pair("local", "a", "b")])  # a local folder of that name
    shipped = load_shp("stackexchange", subreddit="pets")
    assert shipped.name == "pets"
    assert shipped.n_comments == 405
    assert shipped.comments == load_shp(stackexchange / "pets.jsonl.gz").comments
    for local in (Path("stackexchange"), "./stackexchange"):  # a Path, or a path-like string, is the local folder
        assert load_shp(local, subreddit="pets").post_ids == ("local",)
    with pytest.raises(InvalidInputError, match=r"available: beer, pets, philosophy$"):
        load_shp("stackexchange", subreddit="askvet")


def test_gzip_and_plain_files_read_the_same(stackexchange: Path, tmp_path: Path) -> None:
    records = read_records(stackexchange / "philosophy.jsonl.gz")
    plain = load_shp(write_jsonl(tmp_path / "plain" / "philosophy.jsonl", records))
    compressed = load_shp(stackexchange / "philosophy.jsonl.gz")
    assert compressed.name == plain.name == "philosophy"
    assert compressed.comments == plain.comments
    assert compressed.post_splits == plain.post_splits
    np.testing.assert_array_equal(compressed.pairs, plain.pairs)
    # SHP's layout with gzip split files
    for split in ("train", "test"):
        rows = "".join(json.dumps(r) + "\n" for r in records if r["split"] == split)
        (tmp_path / "layout").mkdir(exist_ok=True)
        (tmp_path / "layout" / f"{split}.json.gz").write_bytes(gzip.compress(rows.encode()))
    layout = load_shp(tmp_path / "layout", split="test")
    assert layout.name == "layout"
    assert layout.pairs.shape[0] == 18


def test_damaged_gzip_names_the_file(stackexchange: Path, tmp_path: Path) -> None:
    data = (stackexchange / "pets.jsonl.gz").read_bytes()
    cut = tmp_path / "pets.jsonl.gz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InvalidInputError, match=r"pets.jsonl.gz, line \d+: cannot be read"):
        load_shp(cut)
    (tmp_path / "other.jsonl.gz").write_bytes(b"not gzip at all")
    with pytest.raises(InvalidInputError, match=r"other.jsonl.gz, line 1: cannot be read"):
        load_shp(tmp_path / "other.jsonl.gz")


def test_comment_identity_falls_back_to_the_text() -> None:
    records = [
        pair("p1", "first answer", "second answer"),
        pair("p1", "first answer", "third answer", label=0),
        pair("p2", "first answer", "another answer"),  # same text under another post: another comment
    ]
    community = Community.from_records(records, name="toy")
    assert community.n_posts == 2
    assert community.n_comments == 5
    assert community.comments[:3] == ("first answer", "second answer", "third answer")
    assert community.comment_ids[0] == "first answer"
    assert community.pairs.tolist() == [[0, 1], [0, 2], [3, 4]]
    assert community.pair_labels.tolist() == [1.0, 0.0, 1.0]
    assert np.isnan(community.comment_scores).all()


def test_within_post_pairs_enumerates_same_post_pairs_only() -> None:
    records = [pair("p1", "a", "b"), pair("p1", "b", "c"), pair("p2", "d", "e")]
    community = Community.from_records(records, name="toy")
    assert community.within_post_pairs().tolist() == [[0, 1], [0, 2], [1, 2], [3, 4]]
    assert community.comments_of_post(1).tolist() == [3, 4]
    assert community.comment_post_texts == ("A question?",) * 5
    with pytest.raises(InvalidInputError, match="post"):
        community.comments_of_post(2)


def test_arrays_are_read_only(stackexchange: Path) -> None:
    pets = load_shp(stackexchange / "pets.jsonl.gz")
    with pytest.raises(ValueError, match="read-only"):
        pets.groups[0] = 3


# ----------------------------------------------------------------------------- the hub


def test_hub_rejects_an_unknown_subreddit_before_any_download() -> None:
    with pytest.raises(InvalidInputError, match="askvets"):
        load_shp(SHP_HUB_DATASET, subreddit="askvets")
    with pytest.raises(InvalidInputError, match="needs a subreddit"):
        load_shp(SHP_HUB_DATASET)


def test_hub_without_the_datasets_package(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "datasets", None)  # makes `import datasets` raise ImportError
    with pytest.raises(ResourceUnavailableError, match="pip install"):
        load_shp(SHP_HUB_DATASET, subreddit="askvet")


def test_hub_offline_gives_a_clear_error() -> None:
    import datasets  # noqa: F401  (part of the nlp-hub extra: its absence is a failure, not a skip)

    with pytest.raises(ResourceUnavailableError, match="local folder"):
        load_shp(SHP_HUB_DATASET, subreddit="askvet")  # conftest sets HF_HUB_OFFLINE=1


def test_hub_rows_become_a_community(monkeypatch: pytest.MonkeyPatch, stackexchange: Path) -> None:
    """The conversion of what ``datasets.load_dataset`` returns, with a stand-in module."""
    records = read_records(stackexchange / "pets.jsonl.gz", n_posts=5)
    last = records[-1]["post_id"]
    calls: list[tuple[str, dict[str, Any]]] = []

    def load_dataset(name: str, **kwargs: Any) -> dict[str, list[dict[str, Any]]]:
        calls.append((name, kwargs))
        rows = [{k: v for k, v in r.items() if k not in ("split", "site", "source_url")} for r in records]
        return {"train": [r for r in rows if r["post_id"] != last], "test": [r for r in rows if r["post_id"] == last]}

    monkeypatch.setitem(sys.modules, "datasets", types.SimpleNamespace(load_dataset=load_dataset))
    community = load_shp(SHP_HUB_DATASET, subreddit="askvet")
    assert calls == [(SHP_HUB_DATASET, {"data_dir": "askvet"})]
    assert community.name == "askvet"
    assert community.pairs.shape[0] == len(records)
    test = load_shp(SHP_HUB_DATASET, subreddit="askvet", split="test")
    assert test.post_ids == (last,)
    assert set(test.post_splits) == {"test"}
    assert test.pairs.shape[0] == sum(r["post_id"] == last for r in records)


# ----------------------------------------------------------------------------- bad input


def test_missing_path_and_bad_arguments(tmp_path: Path, stackexchange: Path) -> None:
    with pytest.raises(InvalidInputError, match="does not exist"):
        load_shp(tmp_path / "nowhere.jsonl")
    with pytest.raises(InvalidInputError, match="split"):
        load_shp(stackexchange / "pets.jsonl.gz", split="dev")
    with pytest.raises(InvalidInputError, match="subreddit"):
        load_shp(stackexchange / "pets.jsonl.gz", subreddit="")
    with pytest.raises(InvalidInputError, match="source"):
        load_shp(42)  # type: ignore[arg-type]


def test_unknown_community_names_what_exists(stackexchange: Path) -> None:
    with pytest.raises(InvalidInputError, match=r"available: beer, pets, philosophy$"):
        load_shp(stackexchange, subreddit="askvet")
    with pytest.raises(InvalidInputError, match="several communities"):
        load_shp(stackexchange)
    with pytest.raises(InvalidInputError, match="domains are: pets"):
        load_shp(stackexchange / "pets.jsonl.gz", subreddit="askvet")


def test_missing_field_names_file_line_and_field(tmp_path: Path) -> None:
    bad = pair("p1", "a", "b")
    del bad["human_ref_B"]
    file = write_jsonl(tmp_path / "bad.jsonl", [pair("p1", "a", "c"), bad])
    with pytest.raises(InvalidInputError, match=r"bad.jsonl, line 2: missing field\(s\) human_ref_B"):
        load_shp(file)


def test_malformed_lines(tmp_path: Path) -> None:
    file = tmp_path / "broken.jsonl"
    file.write_text(json.dumps(pair("p1", "a", "b")) + "\n{not json\n")
    with pytest.raises(InvalidInputError, match="line 2: not valid JSON"):
        load_shp(file)
    file.write_text("[1, 2]\n")
    with pytest.raises(InvalidInputError, match="line 1: expected a JSON object"):
        load_shp(file)


@pytest.mark.parametrize(
    ("record", "message"),
    [
        (pair("p1", "a", "b", label=2), "'labels' must be 0, 1 or null"),
        (pair("p1", "a", None), "'human_ref_B' must be a string"),  # type: ignore[arg-type]
        (pair("p1", "a", "b", history=None), "'history' must be a string"),  # type: ignore[arg-type]
        (pair("p1", "a", "b", score_A="many"), "'score_A' must be a number"),
    ],
)
def test_bad_field_values(record: dict[str, Any], message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        Community.from_records([record], name="toy")


def test_one_id_with_two_texts_is_an_error() -> None:
    records = [pair("p1", "a", "b", c_root_id_A="x", c_root_id_B="y"), pair("p1", "changed", "c", c_root_id_A="x")]
    with pytest.raises(InvalidInputError, match="record 2: comment 'x' has a different text"):
        Community.from_records(records, name="toy")


def test_empty_comments_and_lonely_posts_are_skipped_and_counted() -> None:
    records = [
        pair("p1", "a", "b"),
        pair("p1", "a", "   "),  # empty comment: the pair is skipped, "a" stays
        pair("p2", "c", ""),  # p2 is left with the one comment "c"
        pair("p3", "d", "d"),  # a comment against itself: p3 has one comment
        pair("p4", "e", "f", history=" "),  # a post without text
    ]
    community = Community.from_records(records, name="toy")
    assert community.post_ids == ("p1",)
    assert community.comments == ("a", "b")
    assert community.pairs.tolist() == [[0, 1]]
    assert community.skipped == {
        "pair with an empty comment": 2,
        "pair comparing a comment with itself": 1,
        "post with an empty text": 1,
        "post with fewer than 2 comments": 2,
    }


def test_a_post_with_one_comment_is_skipped() -> None:
    records = [pair("p1", "a", "b"), pair("p2", "only", "only", c_root_id_A="7", c_root_id_B="7")]
    community = Community.from_records(records, name="toy")
    assert community.post_ids == ("p1",)
    assert community.n_comments == 2
    assert community.skipped["post with fewer than 2 comments"] == 1


def test_nothing_left_is_an_error() -> None:
    with pytest.raises(InvalidInputError, match="no post with two or more comments"):
        Community.from_records([pair("p1", "a", " ")], name="toy")
    with pytest.raises(InvalidInputError, match="split"):
        Community.from_records([pair("p1", "a", "b")], name="toy", split="train")  # no split info
