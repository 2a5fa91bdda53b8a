"""TweetEval features: the shipped classifiers, the training code, the model files, VADER, the RoBERTa path."""

from __future__ import annotations

import dataclasses
import gzip
import json
import os
import re
import shutil
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from alignpref.datasets import builtin_dataset
from alignpref.domains.shp import (
    PRETRAINED_TASKS,
    TWEETEVAL_HUB_DATASET,
    TWEETEVAL_LABELS,
    TWEETEVAL_TASKS,
    PretrainedTweetEvalScorer,
    RobertaTweetEvalScorer,
    TfidfTweetEvalModel,
    TfidfTweetEvalScorer,
    TweetEvalData,
    VaderSentimentScorer,
    evaluate_tweeteval,
    offline_backend,
    task_score,
    tweet_preprocess,
)
from alignpref.domains.shp.build_classifiers import HUB_SOURCE, LOCAL_SOURCE
from alignpref.domains.shp.build_classifiers import main as build_main
from alignpref.errors import InvalidInputError, ResourceUnavailableError

SHIPPED = builtin_dataset("tweeteval")
TEXTS = [
    "You are a fucking idiot, shut up",
    "Thank you for the helpful answer @bob, see https://example.org",
    "",
    "zzqx words never seen in training",
    "What a wonderful day, I am so happy and grateful!",
]


@pytest.fixture(scope="module")
def shipped(offline: Any) -> PretrainedTweetEvalScorer:
    scorer = offline.scorers[0]
    assert isinstance(scorer, PretrainedTweetEvalScorer)
    return scorer


def reference_pipeline() -> Any:
    """The classifier as docs/shp.md and the model card describe it, written out independently of alignpref."""
    from sklearn.feature_extraction.text import TfidfVectorizer
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline, make_union

    return make_pipeline(
        make_union(
            TfidfVectorizer(ngram_range=(1, 2), min_df=2, sublinear_tf=True),
            TfidfVectorizer(analyzer="char_wb", ngram_range=(3, 5), min_df=2, sublinear_tf=True),
        ),
        LogisticRegression(C=1.0, class_weight="balanced", max_iter=2000),
    )


def test_task_scores_from_probabilities() -> None:
    # emotion labels: anger, joy, optimism, sadness -> valence joy + optimism - anger - sadness
    emotion = np.array([[0.1, 0.6, 0.2, 0.1], [0.7, 0.0, 0.0, 0.3], [0.25, 0.25, 0.25, 0.25]])
    np.testing.assert_allclose(task_score("emotion", emotion), [0.6, -1.0, 0.0])
    # sentiment labels: negative, neutral, positive -> P(positive) - P(negative)
    np.testing.assert_allclose(task_score("sentiment", np.array([[0.2, 0.3, 0.5], [1.0, 0.0, 0.0]])), [0.3, -1.0])
    for task in ("hate", "irony", "offensive"):
        np.testing.assert_allclose(task_score(task, np.array([[0.9, 0.1], [0.2, 0.8]])), [0.1, 0.8])
    with pytest.raises(InvalidInputError, match=r"\(n, 3\)"):
        task_score("sentiment", np.ones((2, 2)) / 2)


def test_tweet_preprocess_matches_tweeteval() -> None:
    text = "@alice see https://example.org/x?y=1 and www.vet.org, mail bob@example.org"
    assert tweet_preprocess(text) == "@user see http and http mail bob@example.org"


# ----------------------------------------------------------------------------- the shipped classifiers


@pytest.mark.parametrize(
    ("task", "high", "low"),
    [
        ("offensive", "You are a fucking idiot, shut up", "Thank you for the helpful answer"),
        ("hate", "Send all the immigrants back, they are disgusting parasites",
         "I love sunny days at the beach with my family"),
        ("emotion", "What a wonderful day, I am so happy and grateful!", "I am so sad and depressed, my dog died"),
        ("irony", "Oh great, another Monday. I just love being stuck in traffic for three hours #not",
         "The train leaves at nine from platform two."),
    ],
)  # fmt: skip
def test_classifier_on_obvious_examples(shipped: PretrainedTweetEvalScorer, task: str, high: str, low: str) -> None:
    column = shipped.columns.index(task)
    values = shipped.score([high, low], ["", ""])
    assert values.shape == (2, len(shipped.columns))
    assert values[0, column] > values[1, column] + 0.25


def test_classifier_probabilities(shipped: PretrainedTweetEvalScorer) -> None:
    for task in PRETRAINED_TASKS:
        p = shipped.predict_proba(task, TEXTS)
        assert p.shape == (len(TEXTS), len(TWEETEVAL_LABELS[task]))
        np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert shipped.predict_labels("offensive", ["You are a fucking idiot, shut up"]).tolist() == [1]
    assert shipped.predict_proba("irony", []).shape == (0, 2)


def test_shipped_files_match_their_manifest_and_model_card(shipped: PretrainedTweetEvalScorer) -> None:
    manifest = json.loads((SHIPPED / "manifest.json").read_text())
    assert sorted(manifest["tasks"]) == sorted(PRETRAINED_TASKS) == sorted(shipped.columns)
    card = (SHIPPED / "README.md").read_text()
    for task, entry in manifest["tasks"].items():
        model = shipped.models()[task]
        assert model.fingerprint() == entry["fingerprint"], f"{task} changed without a rebuild of manifest.json"
        assert {name: len(terms) for name, terms in model.vocabularies.items()} == entry["n_terms"]
        test = entry["test"]
        scores = " | ".join(f"{test[name]:.3f}" for name in ("official", "accuracy", "macro_f1"))
        row = f"| {task} | {test['n_examples']} | {scores} |"
        assert row in card, f"the model card's scores of {task} differ from manifest.json"
    assert manifest["source"] in (HUB_SOURCE, LOCAL_SOURCE)  # no local path


def test_shipped_files_are_not_pickles() -> None:
    for task in PRETRAINED_TASKS:
        with np.load(SHIPPED / f"{task}.npz", allow_pickle=False) as stored:
            assert all(stored[name].dtype == np.float64 for name in stored.files)
        with gzip.open(SHIPPED / f"{task}.vocabulary.json.gz", "rt", encoding="utf-8") as handle:
            assert json.load(handle)["task"] == task


# TweetEval's own metric on its test split when the shipped classifiers were built (manifest.json): a
# drop below these floors means the classifiers got worse.
FLOORS = {"emotion": 0.64, "hate": 0.38, "irony": 0.58, "offensive": 0.72}
TWEETEVAL_TEST_DIR = os.environ.get("ALIGNPREF_TEST_TWEETEVAL_DIR")
needs_tweeteval = pytest.mark.skipif(
    not TWEETEVAL_TEST_DIR,
    reason="TweetEval's test tweets are not shipped (see alignpref/datasets/tweeteval/README.md); "
    "set ALIGNPREF_TEST_TWEETEVAL_DIR to a TweetEval datasets folder to measure the held-out scores",
)


@needs_tweeteval
@pytest.mark.parametrize("task", sorted(FLOORS))
def test_held_out_scores(shipped: PretrainedTweetEvalScorer, task: str) -> None:
    recorded = json.loads((SHIPPED / "manifest.json").read_text())["tasks"][task]["test"]
    scores = evaluate_tweeteval(shipped, TweetEvalData(str(TWEETEVAL_TEST_DIR), [task]), task)
    assert scores.split == "test"
    assert scores.n_examples > 700
    assert scores.official >= FLOORS[task]
    assert abs(scores.official - recorded["official"]) < 0.005


@needs_tweeteval
def test_vader_held_out_sentiment() -> None:
    data = TweetEvalData(str(TWEETEVAL_TEST_DIR), ["sentiment"])
    assert evaluate_tweeteval(VaderSentimentScorer(), data, "sentiment").official >= 0.56  # macro recall


def test_shipped_scorer_bad_input(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match=r"no trained classifier for \['sentiment'\].*it has: emotion"):
        PretrainedTweetEvalScorer(tasks=["emotion", "sentiment"])
    with pytest.raises(InvalidInputError, match="it has: none"):
        PretrainedTweetEvalScorer(tmp_path)
    with pytest.raises(InvalidInputError, match="unknown TweetEval task"):
        PretrainedTweetEvalScorer(tasks=["emoji"])
    shutil.copy(SHIPPED / "irony.npz", tmp_path / "hate.npz")
    shutil.copy(SHIPPED / "irony.vocabulary.json.gz", tmp_path / "hate.vocabulary.json.gz")
    with pytest.raises(InvalidInputError, match="holds a irony classifier"):
        PretrainedTweetEvalScorer(tmp_path, ["hate"])
    with pytest.raises(InvalidInputError, match="no classifier for 'hate'"):
        PretrainedTweetEvalScorer(tasks=["irony"]).predict_proba("hate", ["x"])


def test_offline_backend_uses_the_shipped_classifiers_without_data() -> None:
    backend = offline_backend()
    assert isinstance(backend.scorers[0], PretrainedTweetEvalScorer)
    assert backend.scorers[0].folder == SHIPPED
    assert backend.scorers[0].key.startswith("tweeteval-tfidf-weights/emotion:")
    with pytest.raises(ResourceUnavailableError, match="none is shipped"):
        offline_backend(sentiment="tfidf")


# ----------------------------------------------------------------------------- the model files


@pytest.fixture(scope="module")
def fitted(tiny_tweeteval: Path) -> dict[str, Any]:
    """Per task (binary and multiclass), the reference pipeline fitted on the tiny training split."""
    data = TweetEvalData(tiny_tweeteval, ["irony", "emotion"])
    pipelines = {}
    for task in data.tasks:
        texts, labels = data.read(task, "train")
        pipelines[task] = reference_pipeline().fit([tweet_preprocess(t) for t in texts], labels)
    return pipelines


@pytest.mark.parametrize("task", ["irony", "emotion"])
def test_exported_model_gives_the_pipelines_probabilities(
    fitted: dict[str, Any], tiny_tweeteval: Path, task: str
) -> None:
    model = TfidfTweetEvalModel.from_pipeline(task, fitted[task])
    texts = TEXTS + TweetEvalData(tiny_tweeteval, [task]).read(task, "test")[0]
    expected = fitted[task].predict_proba([tweet_preprocess(t) for t in texts])
    np.testing.assert_allclose(model.predict_proba(texts), expected, rtol=1e-12, atol=1e-15)
    assert model.coef.shape[0] == (1 if task == "irony" else 4)


def test_model_files_round_trip(fitted: dict[str, Any], tmp_path: Path) -> None:
    model = TfidfTweetEvalModel.from_pipeline("emotion", fitted["emotion"])
    written = model.save(tmp_path)
    assert sorted(p.name for p in written) == ["emotion.npz", "emotion.vocabulary.json.gz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["emotion.npz", "emotion.vocabulary.json.gz"]  # no .tmp left
    loaded = TfidfTweetEvalModel.load(tmp_path, "emotion")
    assert loaded.fingerprint() == model.fingerprint()
    assert loaded.vocabularies == model.vocabularies
    assert loaded.blocks == model.blocks
    np.testing.assert_array_equal(loaded.coef, model.coef)
    np.testing.assert_array_equal(loaded.predict_proba(TEXTS), model.predict_proba(TEXTS))
    vocabulary = (tmp_path / "emotion.vocabulary.json.gz").read_bytes()
    model.save(tmp_path)
    assert (tmp_path / "emotion.vocabulary.json.gz").read_bytes() == vocabulary  # no time stamp inside
    with pytest.raises(ValueError, match="read-only"):
        model.coef[0, 0] = 1.0
    assert model.coef is not fitted["emotion"][-1].coef_  # a copy: refitting the pipeline cannot change the model
    coef = model.coef.copy()
    coef[0, 0] += 1e-9
    assert dataclasses.replace(model, coef=coef).fingerprint() != model.fingerprint()


def test_damaged_model_files_are_input_errors(fitted: dict[str, Any], tmp_path: Path) -> None:
    model = TfidfTweetEvalModel.from_pipeline("irony", fitted["irony"])
    model.save(tmp_path)
    with pytest.raises(InvalidInputError, match="no TF-IDF model 'hate'"):
        TfidfTweetEvalModel.load(tmp_path, "hate")
    arrays = (tmp_path / "irony.npz").read_bytes()
    (tmp_path / "irony.npz").write_bytes(arrays[: len(arrays) // 2])
    with pytest.raises(InvalidInputError, match="not a readable TF-IDF model"):
        TfidfTweetEvalModel.load(tmp_path, "irony")
    model.save(tmp_path)
    with gzip.open(tmp_path / "irony.vocabulary.json.gz", "rt", encoding="utf-8") as handle:
        description = json.load(handle)
    description["format"] = 99
    with gzip.open(tmp_path / "irony.vocabulary.json.gz", "wt", encoding="utf-8") as handle:
        json.dump(description, handle)
    with pytest.raises(InvalidInputError, match="model format 99"):
        TfidfTweetEvalModel.load(tmp_path, "irony")
    model.save(tmp_path)
    np.savez(tmp_path / "irony.npz", word_idf=model.idf["word"], char_idf=model.idf["char"], coef=model.coef)
    with pytest.raises(InvalidInputError, match=r"incomplete TF-IDF model.*intercept"):
        TfidfTweetEvalModel.load(tmp_path, "irony")
    with pytest.raises(InvalidInputError, match="do not fit 2 labels"):
        TfidfTweetEvalModel("irony", model.blocks, model.vocabularies, model.idf, model.coef[:, :-1], model.intercept)


# ----------------------------------------------------------------------------- training on TweetEval data


def test_training_matches_the_reference_and_is_cached(
    tiny_tweeteval: Path, fitted: dict[str, Any], session_cache: Path
) -> None:
    data = TweetEvalData(tiny_tweeteval, ["irony", "emotion"])
    scorer = TfidfTweetEvalScorer(data, ["irony", "emotion"])
    for task in scorer.columns:
        expected = fitted[task].predict_proba([tweet_preprocess(t) for t in TEXTS])
        np.testing.assert_allclose(scorer.predict_proba(task, TEXTS), expected, rtol=1e-12, atol=1e-15)
    stems = {p.name.split(".")[0] for p in (session_cache / "models" / "tweeteval-tfidf").glob("*.npz")}
    assert {stem.split("-")[0] for stem in stems} >= {"irony", "emotion"}
    fresh = TfidfTweetEvalScorer(data, ["irony", "emotion"])
    assert fresh.key == scorer.key
    models = fresh.models()  # loaded from the cache, not trained again: the same content
    assert all(models[t].fingerprint() == scorer.models()[t].fingerprint() for t in scorer.columns)


def test_training_data_change_changes_the_key(tiny_tweeteval: Path, tmp_path: Path) -> None:
    copy = tmp_path / "tweeteval"
    shutil.copytree(tiny_tweeteval / "irony", copy / "irony")
    before = TfidfTweetEvalScorer(TweetEvalData(copy, ["irony"]), ["irony"]).key
    with (copy / "irony" / "train_text.txt").open("a") as handle:
        handle.write("one more tweet\n")
    with (copy / "irony" / "train_labels.txt").open("a") as handle:
        handle.write("0\n")
    assert TfidfTweetEvalScorer(TweetEvalData(copy, ["irony"]), ["irony"]).key != before


def test_missing_training_file_falls_back_to_validation(tiny_tweeteval: Path) -> None:
    data = TweetEvalData(tiny_tweeteval)
    assert data.training_split("irony") == "train"
    assert not (tiny_tweeteval / "sentiment" / "train_text.txt").exists()
    assert data.training_split("sentiment") == "val"
    scorer = TfidfTweetEvalScorer(data, ["sentiment"])
    assert evaluate_tweeteval(scorer, data, "sentiment").accuracy == 1.0  # the tiny classes are separable


def test_tweeteval_folder_from_the_environment(tiny_tweeteval: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ALIGNPREF_TWEETEVAL_DIR", str(tiny_tweeteval))
    backend = offline_backend(sentiment="tfidf")
    assert backend.name == "offline-tfidf"
    assert isinstance(backend.scorers[0], TfidfTweetEvalScorer)
    assert backend.scorers[0].columns == TWEETEVAL_TASKS
    assert backend.scorers[0].data.root == tiny_tweeteval


def test_bad_tweeteval_folders(tmp_path: Path, tiny_tweeteval: Path) -> None:
    with pytest.raises(InvalidInputError, match="not a TweetEval datasets folder"):
        TweetEvalData(tmp_path)
    with pytest.raises(InvalidInputError, match="unknown TweetEval task"):
        TweetEvalData(tiny_tweeteval, ["emoji"])
    with pytest.raises(InvalidInputError, match="at least one"):
        TweetEvalData(tiny_tweeteval, [])
    shutil.copytree(tiny_tweeteval / "hate", tmp_path / "hate")
    (tmp_path / "hate" / "mapping.txt").write_text("0\thate\n1\tnot-hate\n")
    with pytest.raises(InvalidInputError, match=r"mapping\.txt lists"):
        TweetEvalData(tmp_path, ["hate"])
    (tmp_path / "hate" / "mapping.txt").write_text("0\tnot-hate\n1\thate\n")
    (tmp_path / "hate" / "test_labels.txt").write_text("0\n1\n")
    with pytest.raises(InvalidInputError, match="texts but 2 labels"):
        TweetEvalData(tmp_path, ["hate"]).read("hate", "test")
    with pytest.raises(InvalidInputError, match="no dev split"):
        TweetEvalData(tmp_path, ["hate"]).read("hate", "dev")


def test_repository_root_is_accepted(tiny_tweeteval: Path, tmp_path: Path) -> None:
    shutil.copytree(tiny_tweeteval / "irony", tmp_path / "datasets" / "irony")
    data = TweetEvalData(tmp_path, ["irony"])
    assert data.root == tmp_path / "datasets"
    assert data.tasks == ("irony",)
    with pytest.raises(InvalidInputError, match="not among the data's tasks"):
        TfidfTweetEvalScorer(data, ["irony", "hate"])


# ----------------------------------------------------------------------------- TweetEval from the hub


def stand_in_datasets(tiny_tweeteval: Path, calls: list[tuple[Any, ...]]) -> types.SimpleNamespace:
    """A ``datasets`` module whose ``load_dataset`` serves the tiny folder as the hub's rows."""
    hub_splits = {"train": "train", "validation": "val", "test": "test"}

    def load_dataset(name: str, config: str) -> dict[str, list[dict[str, Any]]]:
        calls.append((name, config))
        data = TweetEvalData(tiny_tweeteval, [config])
        loaded = {}
        for hub_split, split in hub_splits.items():
            if (tiny_tweeteval / config / f"{split}_text.txt").is_file():
                texts, labels = data.read(config, split)
                loaded[hub_split] = [{"text": t, "label": int(i)} for t, i in zip(texts, labels, strict=True)]
        if config == "irony":
            loaded["train"][0]["text"] = "a tweet\nover two lines"
        return loaded

    return types.SimpleNamespace(load_dataset=load_dataset)


def test_hub_rows_become_a_tweeteval_folder(
    tiny_tweeteval: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[Any, ...]] = []
    monkeypatch.setitem(sys.modules, "datasets", stand_in_datasets(tiny_tweeteval, calls))
    data = TweetEvalData.from_hub(["irony", "sentiment"], folder=tmp_path)
    assert calls == [(TWEETEVAL_HUB_DATASET, "irony"), (TWEETEVAL_HUB_DATASET, "sentiment")]
    assert data.root == tmp_path
    assert data.tasks == ("irony", "sentiment")
    texts, labels = data.read("irony", "train")
    original_texts, original_labels = TweetEvalData(tiny_tweeteval, ["irony"]).read("irony", "train")
    assert texts[0] == "a tweet over two lines"
    assert texts[1:] == original_texts[1:]
    np.testing.assert_array_equal(labels, original_labels)
    assert data.training_split("sentiment") == "val"
    assert (tmp_path / "irony" / "mapping.txt").read_text() == "0\tnon_irony\n1\tirony\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["irony", "sentiment"]  # no staging folder left
    TweetEvalData.from_hub(["irony"], folder=tmp_path)
    assert len(calls) == 2  # already on disk: not downloaded again


def test_offline_backend_trains_on_the_hub(tiny_tweeteval: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[Any, ...]] = []
    monkeypatch.setitem(sys.modules, "datasets", stand_in_datasets(tiny_tweeteval, calls))
    backend = offline_backend("cardiffnlp/tweet_eval")
    assert [config for _, config in calls] == list(PRETRAINED_TASKS)
    assert isinstance(backend.scorers[0], TfidfTweetEvalScorer)
    assert backend.scorers[0].data.root == Path(os.environ["ALIGNPREF_CACHE_DIR"]) / "data" / "tweeteval-hub"


def test_hub_labels_out_of_range_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rows = {"train": [{"text": "a", "label": 2}]}
    monkeypatch.setitem(sys.modules, "datasets", types.SimpleNamespace(load_dataset=lambda name, config: rows))
    with pytest.raises(ResourceUnavailableError, match=r"labels outside 0\.\.1"):
        TweetEvalData.from_hub(["hate"], folder=tmp_path)
    assert not (tmp_path / "hate").exists()


def test_hub_offline_or_missing_gives_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import datasets  # noqa: F401  (part of the nlp-hub extra: its absence is a failure, not a skip)

    with pytest.raises(ResourceUnavailableError, match="local TweetEval datasets folder"):
        TweetEvalData.from_hub(["irony"], folder=tmp_path)  # conftest sets HF_DATASETS_OFFLINE=1
    monkeypatch.setitem(sys.modules, "datasets", None)
    with pytest.raises(ResourceUnavailableError, match="pip install"):
        TweetEvalData.from_hub(["irony"], folder=tmp_path)
    with pytest.raises(InvalidInputError, match="unknown TweetEval task"):
        TweetEvalData.from_hub(["stance"], folder=tmp_path)


# ----------------------------------------------------------------------------- the build command


def test_build_command_writes_loadable_classifiers(tiny_tweeteval: Path, tmp_path: Path) -> None:
    out = tmp_path / "built"
    command = [sys.executable, "-m", "alignpref.domains.shp.build_classifiers", "--tweeteval-data", str(tiny_tweeteval),
               "--out", str(out), "--tasks", "irony,emotion"]  # fmt: skip
    finished = subprocess.run(command, capture_output=True, text=True, check=False)
    assert finished.returncode == 0, finished.stderr
    assert re.search(r"^irony \| 60 \| 20 \| 1\.000 \| 1\.000 \| 1\.000$", finished.stdout, re.MULTILINE)
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["tasks"]) == ["emotion", "irony"]
    assert manifest["tasks"]["emotion"]["n_training"] == 120
    assert manifest["tasks"]["emotion"]["test"]["accuracy"] == 1.0
    assert str(tiny_tweeteval) not in json.dumps(manifest)  # no machine-specific path
    built = PretrainedTweetEvalScorer(out, ["irony", "emotion"])
    trained = TfidfTweetEvalScorer(TweetEvalData(tiny_tweeteval, ["irony", "emotion"]), ["irony", "emotion"])
    for task in ("irony", "emotion"):
        assert built.models()[task].fingerprint() == manifest["tasks"][task]["fingerprint"]
        np.testing.assert_array_equal(built.predict_proba(task, TEXTS), trained.predict_proba(task, TEXTS))


def test_build_command_bad_input_is_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(build_main, ["--tweeteval-data", str(tmp_path / "nowhere"), "--out", str(tmp_path)])
    assert result.exit_code == 1
    missing = "is not a TweetEval datasets folder: emotion/mapping.txt is missing"
    assert result.output.strip().splitlines() == [f"Error: tweeteval_data: {tmp_path / 'nowhere'} {missing}"]


# ----------------------------------------------------------------------------- VADER and RoBERTa


def test_vader_sentiment() -> None:
    vader = VaderSentimentScorer()
    values = vader.score(
        ["I love this, it is wonderful!", "This is terrible, I hate it.", "The bus comes at 5."], [""] * 3
    )
    assert values.shape == (3, 1)
    assert values[0, 0] > 0.5
    assert values[1, 0] < -0.5
    assert values[2, 0] == 0.0
    labels = vader.predict_labels("sentiment", ["I love this, it is wonderful!", "The bus comes at 5."])
    assert labels.tolist() == [2, 1]
    with pytest.raises(InvalidInputError, match="only scores sentiment"):
        vader.predict_labels("irony", ["x"])


def test_roberta_offline_gives_a_clear_error() -> None:
    import transformers  # noqa: F401  (part of the nlp extra: its absence is a failure, not a skip)

    scorer = RobertaTweetEvalScorer(["irony"])
    assert scorer.key == "tweeteval-roberta/cardiffnlp/twitter-roberta-base-irony"
    with pytest.raises(ResourceUnavailableError, match="cardiffnlp/twitter-roberta-base-irony"):
        scorer.score(["some text"], [""])  # conftest sets HF_HUB_OFFLINE=1 and an empty HF_HOME


def test_roberta_without_transformers(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "transformers", None)
    with pytest.raises(ResourceUnavailableError, match="pip install"):
        RobertaTweetEvalScorer(TWEETEVAL_TASKS).score(["some text"], [""])
    with pytest.raises(InvalidInputError, match="unknown TweetEval task"):
        RobertaTweetEvalScorer(["stance"])
