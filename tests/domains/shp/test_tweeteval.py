"""TweetEval features: the offline classifiers, VADER, the reductions to one number, the RoBERTa path."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from alignpref.domains.shp import (
    TWEETEVAL_TASKS,
    RobertaTweetEvalScorer,
    TfidfTweetEvalScorer,
    TweetEvalData,
    VaderSentimentScorer,
    evaluate_tweeteval,
    task_score,
    tweet_preprocess,
)
from alignpref.errors import InvalidInputError, ResourceUnavailableError


@pytest.fixture(scope="module")
def tfidf(offline: Any) -> TfidfTweetEvalScorer:
    scorer = offline.scorers[0]
    assert isinstance(scorer, TfidfTweetEvalScorer)
    return scorer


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


@pytest.mark.parametrize(
    ("task", "high", "low"),
    [
        ("offensive", "You are a fucking idiot, shut up", "Thank you for the helpful answer"),
        ("hate", "Send all the immigrants back, they are disgusting parasites", "I love sunny days at the beach with my family"),
        ("emotion", "What a wonderful day, I am so happy and grateful!", "I am so sad and depressed, my dog died"),
        ("irony", "Oh great, another Monday. I just love being stuck in traffic for three hours #not",
         "The train leaves at nine from platform two."),
    ],
)  # fmt: skip
def test_classifier_on_obvious_examples(tfidf: TfidfTweetEvalScorer, task: str, high: str, low: str) -> None:
    column = tfidf.columns.index(task)
    values = tfidf.score([high, low], ["", ""])
    assert values.shape == (2, len(tfidf.columns))
    assert values[0, column] > values[1, column] + 0.25


def test_classifier_probabilities(tfidf: TfidfTweetEvalScorer) -> None:
    p = tfidf.predict_proba("offensive", ["You are a fucking idiot, shut up", "Thank you for the helpful answer"])
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert tfidf.predict_labels("offensive", ["You are a fucking idiot, shut up"]).tolist() == [1]


# TweetEval's own metric on its test split, measured for the trained configuration (see docs/shp.md):
# a drop below these floors means the classifiers got worse.
FLOORS = {"emotion": 0.64, "hate": 0.38, "irony": 0.58, "offensive": 0.72}


@pytest.mark.parametrize("task", sorted(FLOORS))
def test_held_out_scores(tfidf: TfidfTweetEvalScorer, tweeteval_dir: Path, task: str) -> None:
    scores = evaluate_tweeteval(tfidf, tfidf.data, task)
    assert scores.split == "test" and scores.n_examples > 700
    assert scores.official >= FLOORS[task]


def test_vader_sentiment(tweeteval_dir: Path) -> None:
    vader = VaderSentimentScorer()
    values = vader.score(
        ["I love this, it is wonderful!", "This is terrible, I hate it.", "The bus comes at 5."], [""] * 3
    )
    assert values.shape == (3, 1)
    assert values[0, 0] > 0.5 and values[1, 0] < -0.5 and values[2, 0] == 0.0
    labels = vader.predict_labels("sentiment", ["I love this, it is wonderful!", "The bus comes at 5."])
    assert labels.tolist() == [2, 1]
    data = TweetEvalData(tweeteval_dir, ["sentiment"])
    assert evaluate_tweeteval(vader, data, "sentiment").official >= 0.56  # macro recall
    with pytest.raises(InvalidInputError, match="only scores sentiment"):
        vader.predict_labels("irony", ["x"])


def test_models_are_trained_once_then_loaded(tfidf: TfidfTweetEvalScorer, session_cache: Path) -> None:
    files = sorted((session_cache / "models" / "tweeteval-tfidf").glob("*.joblib"))
    assert [f.name.split("-")[0] for f in files] == sorted(tfidf.columns)
    fresh = TfidfTweetEvalScorer(tfidf.data, tfidf.columns)
    assert fresh.key == tfidf.key
    texts = ["You are a fucking idiot, shut up", "What a day"]
    np.testing.assert_allclose(fresh.score(texts, ["", ""]), tfidf.score(texts, ["", ""]))


def test_training_data_change_changes_the_key(tweeteval_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "tweeteval"
    shutil.copytree(tweeteval_dir / "irony", copy / "irony")
    before = TfidfTweetEvalScorer(TweetEvalData(copy, ["irony"]), ["irony"]).key
    with (copy / "irony" / "train_text.txt").open("a") as handle:
        handle.write("one more tweet\n")
    with (copy / "irony" / "train_labels.txt").open("a") as handle:
        handle.write("0\n")
    assert TfidfTweetEvalScorer(TweetEvalData(copy, ["irony"]), ["irony"]).key != before


def test_missing_training_file_falls_back_to_validation(tweeteval_dir: Path) -> None:
    data = TweetEvalData(tweeteval_dir)
    assert data.training_split("irony") == "train"
    if not (tweeteval_dir / "sentiment" / "train_text.txt").is_file():  # the shared copy lacks it
        assert data.training_split("sentiment") == "val"


def test_bad_tweeteval_folders(tmp_path: Path, tweeteval_dir: Path) -> None:
    with pytest.raises(InvalidInputError, match="not a TweetEval datasets folder"):
        TweetEvalData(tmp_path)
    with pytest.raises(InvalidInputError, match="unknown TweetEval task"):
        TweetEvalData(tweeteval_dir, ["emoji"])
    shutil.copytree(tweeteval_dir / "hate", tmp_path / "hate")
    (tmp_path / "hate" / "mapping.txt").write_text("0\thate\n1\tnot-hate\n")
    with pytest.raises(InvalidInputError, match="mapping.txt lists"):
        TweetEvalData(tmp_path, ["hate"])
    (tmp_path / "hate" / "mapping.txt").write_text("0\tnot-hate\n1\thate\n")
    (tmp_path / "hate" / "test_labels.txt").write_text("0\n1\n")
    with pytest.raises(InvalidInputError, match="texts but 2 labels"):
        TweetEvalData(tmp_path, ["hate"]).read("hate", "test")
    with pytest.raises(InvalidInputError, match="no dev split"):
        TweetEvalData(tmp_path, ["hate"]).read("hate", "dev")


def test_repository_root_is_accepted(tweeteval_dir: Path, tmp_path: Path) -> None:
    shutil.copytree(tweeteval_dir / "irony", tmp_path / "datasets" / "irony")
    data = TweetEvalData(tmp_path, ["irony"])
    assert data.root == tmp_path / "datasets" and data.tasks == ("irony",)
    with pytest.raises(InvalidInputError, match="not among the data's tasks"):
        TfidfTweetEvalScorer(data, ["irony", "hate"])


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
