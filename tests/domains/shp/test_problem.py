"""The NLP experiment's problem: features normalized with source statistics, queries within posts."""

from __future__ import annotations

import gzip
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

import alignpref as ap
from alignpref.domains.shp.problem import SHPData, SHPSettings, prepare_shp, shp_problem
from alignpref.errors import InvalidInputError
from alignpref.problems import learner_for


def _first_posts(source: Path, target: Path, n_posts: int) -> None:
    posts: dict[str, list[str]] = {}
    for line in gzip.decompress(source.read_bytes()).decode("utf-8").splitlines():
        record = json.loads(line)
        posts.setdefault(record["post_id"], []).append(line)
    kept = [line for lines in list(posts.values())[:n_posts] for line in lines]
    target.write_text("\n".join(kept) + "\n")


@pytest.fixture(scope="module")
def small_data(stackexchange: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("shp-small")
    _first_posts(stackexchange / "pets.jsonl.gz", folder / "pets.jsonl", 8)
    _first_posts(stackexchange / "philosophy.jsonl.gz", folder / "philosophy.jsonl", 6)
    return folder


def test_prepare_normalizes_with_source_statistics(small_data: Path) -> None:
    settings = SHPSettings(data=str(small_data), source="pets", target="philosophy")
    data = prepare_shp(settings)
    assert data.source_features.shape[1] == 11
    assert data.target_features.shape[1] == 11
    varying = data.source_features.std(axis=0) > 0
    np.testing.assert_allclose(data.source_features.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(data.source_features.std(axis=0)[varying], 1.0, rtol=1e-9)
    assert len(data.source_comments) == len(data.source_posts) == data.source_features.shape[0]
    problem = shp_problem(0, settings, data)
    assert (data.source_groups[problem.candidates[:, 0]] == data.source_groups[problem.candidates[:, 1]]).all()
    targets = problem.target.queries
    assert (data.target_groups[targets[:, 0]] == data.target_groups[targets[:, 1]]).all()
    assert ap.agreement(problem.true_item_rewards(), problem.candidates, problem.beta) == pytest.approx(0.95, abs=1e-3)


def _toy_data(rng: np.random.Generator) -> SHPData:
    groups = np.repeat(np.arange(6), [2, 3, 2, 3, 1, 2])
    return SHPData(
        source_features=rng.standard_normal((len(groups), 11)),
        source_groups=groups,
        source_comments=tuple(f"comment {i}" for i in range(len(groups))),
        source_posts=tuple(f"post {g}" for g in groups),
        target_features=rng.standard_normal((7, 11)) + 1.0,
        target_groups=np.array([0, 0, 1, 1, 1, 2, 2]),
        feature_names=tuple(f"f{i}" for i in range(11)),
    )


def test_a_problem_is_determined_by_its_seed(rng: np.random.Generator) -> None:
    data = _toy_data(rng)
    first, again, other = (
        shp_problem(2, SHPSettings(), data),
        shp_problem(2, SHPSettings(), data),
        shp_problem(3, SHPSettings(), data),
    )
    np.testing.assert_array_equal(first.true_params, again.true_params)
    assert not np.array_equal(first.true_params, other.true_params)
    assert first.candidates.shape == (1 + 3 + 1 + 3 + 1, 2)  # the post with one comment gives no query
    assert first.target.queries.shape == (1 + 3 + 1, 2)
    assert first.display.texts[0] == "comment 0"
    assert first.display.contexts[2] == "post 1"


def test_settings_are_checked() -> None:
    with pytest.raises(InvalidInputError, match="max_source_posts"):
        SHPSettings(max_source_posts=-1)


def test_labeling_problem_reads_its_config(small_data: Path, tmp_path: Path, monkeypatch) -> None:
    from alignpref.domains.shp.problem import LABELING_CONFIG_ENV, labeling_problem

    config = tmp_path / "shp.toml"
    config.write_text(f'[settings]\ndata = "{small_data}"\nsource = "pets"\ntarget = "philosophy"\n')
    monkeypatch.setenv(LABELING_CONFIG_ENV, str(config))
    problem = labeling_problem(1)
    assert problem.true_params is None
    assert problem.domain == "shp"
    assert len(problem.display.texts) == problem.source_items.shape[0]
    assert learner_for(problem, "rho", n_samples=50, random_state=0).ask().shape == (2,)


def test_the_offline_config_reads_only_what_ships(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """configs/shp-stackexchange.toml from another directory: the shipped communities and classifiers."""
    from alignpref.domains.shp import PretrainedTweetEvalScorer, load_shp, offline_backend

    config = tomllib.loads((Path(__file__).resolve().parents[3] / "configs" / "shp-stackexchange.toml").read_text())
    settings = SHPSettings(**config["settings"])
    assert config["experiment"] == "shp"
    assert settings.data == "stackexchange"
    assert settings.tweeteval_data == ""
    monkeypatch.chdir(tmp_path)
    assert load_shp(settings.data, subreddit=settings.source).n_comments == 405
    assert load_shp(settings.data, subreddit=settings.target).n_comments == 245
    assert isinstance(offline_backend(settings.tweeteval_data or None).scorers[0], PretrainedTweetEvalScorer)
