"""The paper's five TweetEval features: emotion, hate, irony, offensive, sentiment.

Each task's classifier gives class probabilities over TweetEval's labels (the
ids of ``<task>/mapping.txt``, the same ids the cardiffnlp models use). One
number per comment is made from them by :func:`task_score`:

- hate, irony, offensive (binary): P(hate), P(irony), P(offensive).
- sentiment: P(positive) - P(negative), in [-1, 1]; VADER's ``compound``
  (also in [-1, 1], > 0 positive) where VADER stands in.
- emotion (anger, joy, optimism, sadness; no neutral class): the valence
  P(joy) + P(optimism) - P(anger) - P(sadness), in [-1, 1]. A signed valence
  keeps the four probabilities' main axis in one number that a linear reward
  can weigh either way; a label index would impose an arbitrary order on the
  classes, and the top probability only measures the classifier's confidence.

Backends:

- :class:`TfidfTweetEvalScorer` (offline): scikit-learn TF-IDF (word 1-2-grams
  and character 3-5-grams) + class-balanced logistic regression, trained on the
  TweetEval training split of each task (on the validation split where, as for
  sentiment in the shared copy, the training file is missing), then cached on
  disk. Needs the TweetEval data files (:class:`TweetEvalData`).
- :class:`VaderSentimentScorer` (offline): VADER's lexicon, for sentiment only.
- :class:`RobertaTweetEvalScorer` (faithful to the paper): the cardiffnlp
  ``twitter-roberta-base-<task>`` models through ``transformers``, from the
  local Hugging Face cache or the hub.

Text is prepared as for the cardiffnlp models: user mentions become ``@user``
and links ``http``.
"""

from __future__ import annotations

import hashlib
import os
import re
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from alignpref.cache import cache_dir
from alignpref.errors import InvalidInputError, ResourceUnavailableError

__all__ = [
    "TWEETEVAL_LABELS",
    "TWEETEVAL_TASKS",
    "RobertaTweetEvalScorer",
    "TfidfTweetEvalScorer",
    "TweetEvalData",
    "TweetEvalScores",
    "VaderSentimentScorer",
    "evaluate_tweeteval",
    "task_score",
    "tweet_preprocess",
]

TWEETEVAL_TASKS: tuple[str, ...] = ("emotion", "hate", "irony", "offensive", "sentiment")

TWEETEVAL_LABELS: dict[str, tuple[str, ...]] = {
    "emotion": ("anger", "joy", "optimism", "sadness"),
    "hate": ("not-hate", "hate"),
    "irony": ("non_irony", "irony"),
    "offensive": ("not-offensive", "offensive"),
    "sentiment": ("negative", "neutral", "positive"),
}
"""Label names by class id, as in each task's ``mapping.txt``."""

_MENTION = re.compile(r"(?<![\w@])@\w+")
_LINK = re.compile(r"\b(?:https?://|www\.)\S+")


def tweet_preprocess(text: str) -> str:
    """Replace user mentions with ``@user`` and links with ``http``, as TweetEval's data has them."""
    return _MENTION.sub("@user", _LINK.sub("http", text))


def task_score(task: str, probabilities: NDArray[np.float64]) -> NDArray[np.float64]:
    """One number per text from class probabilities ``(n, n_labels)`` of ``task``: ``(n,)``.

    See the module docstring for the choice per task.
    """
    p = np.asarray(probabilities, dtype=np.float64)
    labels = TWEETEVAL_LABELS[task]
    if p.ndim != 2 or p.shape[1] != len(labels):
        raise InvalidInputError("probabilities", f"expected shape (n, {len(labels)}) for {task}, got {p.shape}")
    column = {name: p[:, i] for i, name in enumerate(labels)}
    if task == "emotion":
        return column["joy"] + column["optimism"] - column["anger"] - column["sadness"]
    if task == "sentiment":
        return column["positive"] - column["negative"]
    return p[:, 1]


class TweetEvalData:
    """TweetEval's data files: ``<root>/<task>/{train,val,test}_{text,labels}.txt`` and ``mapping.txt``.

    ``root`` is the ``datasets`` folder of the TweetEval repository, or the
    repository itself; ``tasks`` are the tasks checked and used. Get it with
    ``git clone --depth 1 https://github.com/cardiffnlp/tweeteval`` and pass
    ``tweeteval/datasets``.
    """

    def __init__(self, root: str | Path, tasks: Sequence[str] = TWEETEVAL_TASKS) -> None:
        if not tasks:
            raise InvalidInputError("tasks", "name at least one TweetEval task")
        path = Path(root)
        if (path / "datasets" / tasks[0]).is_dir():
            path = path / "datasets"
        for task in tasks:
            if task not in TWEETEVAL_LABELS:
                raise InvalidInputError(
                    "tasks", f"unknown TweetEval task {task!r}; known: {', '.join(TWEETEVAL_TASKS)}"
                )
            if not (path / task / "mapping.txt").is_file():
                raise InvalidInputError(
                    "tweeteval_data", f"{path} is not a TweetEval datasets folder: {task}/mapping.txt is missing"
                )
            mapping = self._read_lines(path / task / "mapping.txt")
            names = tuple(line.split("\t")[1].strip() for line in mapping if line.strip())
            if names != TWEETEVAL_LABELS[task]:
                raise InvalidInputError(
                    "tweeteval_data", f"{task}/mapping.txt lists {names}, expected {TWEETEVAL_LABELS[task]}"
                )
        self.root = path
        self.tasks = tuple(tasks)

    @staticmethod
    def _read_lines(path: Path) -> list[str]:
        lines = path.read_text(encoding="utf-8").split("\n")
        return lines[:-1] if lines and lines[-1] == "" else lines

    def training_split(self, task: str) -> str:
        """``"train"``, or ``"val"`` when the training file is missing."""
        return "train" if (self.root / task / "train_text.txt").is_file() else "val"

    def read(self, task: str, split: str) -> tuple[list[str], NDArray[np.intp]]:
        """Texts ``(n,)`` and class ids ``(n,)`` of one split (``"train"``, ``"val"``, ``"test"``)."""
        text_file, label_file = self.root / task / f"{split}_text.txt", self.root / task / f"{split}_labels.txt"
        if not text_file.is_file() or not label_file.is_file():
            raise InvalidInputError("split", f"TweetEval {task} has no {split} split in {self.root}")
        texts = self._read_lines(text_file)
        labels = np.array([int(line) for line in self._read_lines(label_file)], dtype=np.intp)
        if len(texts) != len(labels):
            raise InvalidInputError("tweeteval_data", f"{task}/{split}: {len(texts)} texts but {len(labels)} labels")
        return texts, labels

    def fingerprint(self, task: str) -> str:
        """Hash of the training files of ``task``: identifies a model trained on them."""
        split = self.training_split(task)
        digest = hashlib.sha256(split.encode())
        for name in ("mapping.txt", f"{split}_text.txt", f"{split}_labels.txt"):
            digest.update((self.root / task / name).read_bytes())
        return digest.hexdigest()


def _tfidf_pipeline() -> Any:
    """The unfitted scikit-learn pipeline of one task: TF-IDF + logistic regression."""
    from sklearn.feature_extraction.text import TfidfVectorizer
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline, make_union

    features = make_union(
        TfidfVectorizer(ngram_range=(1, 2), min_df=2, sublinear_tf=True),
        TfidfVectorizer(analyzer="char_wb", ngram_range=(3, 5), min_df=2, sublinear_tf=True),
    )
    return make_pipeline(features, LogisticRegression(C=1.0, class_weight="balanced", max_iter=2000))


def _tfidf_config() -> str:
    """The pipeline's plain parameters, as text: part of a trained model's cache key."""
    params = _tfidf_pipeline().get_params(deep=True)
    plain = {k: v for k, v in params.items() if v is None or isinstance(v, (bool, int, float, str, tuple))}
    return repr(sorted(plain.items()))


def _train_tfidf(texts: list[str], labels: NDArray[np.intp]) -> Any:
    """The pipeline fitted on one task's training texts and class ids."""
    return _tfidf_pipeline().fit([tweet_preprocess(t) for t in texts], labels)


class _LabelPredictor(Protocol):
    def predict_labels(self, task: str, texts: Sequence[str]) -> NDArray[np.intp]: ...


class _TweetEvalClassifier(ABC):
    """Shared by the TweetEval classifiers: labels and feature scores from ``predict_proba``."""

    columns: tuple[str, ...]

    @abstractmethod
    def predict_proba(self, task: str, texts: Sequence[str]) -> NDArray[np.float64]:
        """Class probabilities ``(n, n_labels)`` of ``task`` for each text."""

    def predict_labels(self, task: str, texts: Sequence[str]) -> NDArray[np.intp]:
        """Most probable class id ``(n,)`` of ``task`` for each text."""
        return np.argmax(self.predict_proba(task, texts), axis=1).astype(np.intp)

    def score(self, comments: Sequence[str], posts: Sequence[str]) -> NDArray[np.float64]:
        """``(n_comments, n_tasks)`` :func:`task_score` of each task, in ``columns`` order."""
        del posts
        return np.column_stack([task_score(t, self.predict_proba(t, comments)) for t in self.columns]).reshape(
            len(comments), len(self.columns)
        )


class TfidfTweetEvalScorer(_TweetEvalClassifier):
    """TF-IDF + logistic regression per task, trained on TweetEval once and cached on disk.

    Models live in ``cache_dir("models", "tweeteval-tfidf")``, one file per task,
    named by a hash of the training files, the configuration and the
    scikit-learn version; a changed input trains a new model. Missing models
    are trained in parallel (one process per task, joblib).
    """

    uses_post = False

    def __init__(self, data: TweetEvalData, tasks: Sequence[str] = TWEETEVAL_TASKS) -> None:
        unchecked = [task for task in tasks if task not in data.tasks]
        if unchecked:
            raise InvalidInputError("tasks", f"{unchecked} not among the data's tasks {data.tasks}")
        self.data = data
        self.columns = tuple(tasks)
        config = f"{_tfidf_config()}|{_MENTION.pattern}|{_LINK.pattern}|scikit-learn=={version('scikit-learn')}"
        self._names = {
            task: hashlib.sha256(f"{config}|{data.fingerprint(task)}".encode()).hexdigest()[:20]
            for task in self.columns
        }
        self.key = "tweeteval-tfidf/" + ",".join(f"{t}:{self._names[t]}" for t in self.columns)
        self._models: dict[str, Any] = {}

    def _model_file(self, task: str) -> Path:
        return cache_dir("models", "tweeteval-tfidf") / f"{task}-{self._names[task]}.joblib"

    def models(self) -> dict[str, Any]:
        """The fitted pipeline of each task, loading or training (then saving) it on first use."""
        import joblib

        for task in self.columns:
            if task not in self._models and self._model_file(task).is_file():
                self._models[task] = joblib.load(self._model_file(task))
        missing = [task for task in self.columns if task not in self._models]
        if missing:
            splits = [self.data.read(task, self.data.training_split(task)) for task in missing]
            fitted = joblib.Parallel(n_jobs=min(len(missing), os.cpu_count() or 1))(
                joblib.delayed(_train_tfidf)(texts, labels) for texts, labels in splits
            )
            for task, model in zip(missing, fitted):
                target = self._model_file(task)
                partial = target.with_suffix(f".{os.getpid()}.tmp")
                joblib.dump(model, partial)
                os.replace(partial, target)
                self._models[task] = model
        return self._models

    def predict_proba(self, task: str, texts: Sequence[str]) -> NDArray[np.float64]:
        """Class probabilities ``(n, n_labels)`` of ``task`` for each text."""
        return np.asarray(self.models()[task].predict_proba([tweet_preprocess(t) for t in texts]), dtype=np.float64)



class VaderSentimentScorer:
    """Sentiment as VADER's ``compound`` score in [-1, 1] (lexicon and rules; no training data)."""

    columns: tuple[str, ...] = ("sentiment",)
    uses_post = False
    threshold = 0.05
    """VADER's documented cut-off: compound >= 0.05 is positive, <= -0.05 negative, else neutral."""

    def __init__(self) -> None:
        from vaderSentiment.vaderSentiment import SentimentIntensityAnalyzer

        self._analyzer = SentimentIntensityAnalyzer()
        self.key = f"sentiment/vaderSentiment=={version('vaderSentiment')}"

    def compound(self, texts: Sequence[str]) -> NDArray[np.float64]:
        """VADER's compound score ``(n,)`` of each text."""
        return np.array([self._analyzer.polarity_scores(t)["compound"] for t in texts], dtype=np.float64)

    def predict_labels(self, task: str, texts: Sequence[str]) -> NDArray[np.intp]:
        """TweetEval sentiment class ids ``(n,)`` (0 negative, 1 neutral, 2 positive) by VADER's cut-offs."""
        if task != "sentiment":
            raise InvalidInputError("task", f"VADER only scores sentiment, not {task!r}")
        c = self.compound(texts)
        return np.where(c >= self.threshold, 2, np.where(c <= -self.threshold, 0, 1)).astype(np.intp)

    def score(self, comments: Sequence[str], posts: Sequence[str]) -> NDArray[np.float64]:
        """``(n_comments, 1)`` compound sentiment."""
        del posts
        return self.compound(comments).reshape(-1, 1)


class RobertaTweetEvalScorer(_TweetEvalClassifier):
    """The cardiffnlp ``twitter-roberta-base-<task>`` classifiers (the paper's TweetEval models).

    Loaded through ``transformers`` from the local Hugging Face cache or the hub
    (``HF_HUB_OFFLINE=1`` keeps it to the cache). Texts longer than
    ``max_length`` tokens are truncated.
    """

    uses_post = False
    model_name = "cardiffnlp/twitter-roberta-base-{task}"

    def __init__(
        self,
        tasks: Sequence[str] = TWEETEVAL_TASKS,
        *,
        device: str = "cpu",
        batch_size: int = 16,
        max_length: int = 512,
    ) -> None:
        for task in tasks:
            if task not in TWEETEVAL_LABELS:
                raise InvalidInputError(
                    "tasks", f"unknown TweetEval task {task!r}; known: {', '.join(TWEETEVAL_TASKS)}"
                )
        self.columns = tuple(tasks)
        self.device, self.batch_size, self.max_length = device, batch_size, max_length
        self.key = "tweeteval-roberta/" + ",".join(self.model_name.format(task=t) for t in self.columns)
        self._loaded: dict[str, tuple[Any, Any]] = {}

    def _load(self, task: str) -> tuple[Any, Any]:
        if task not in self._loaded:
            name = self.model_name.format(task=task)
            try:
                from transformers import AutoModelForSequenceClassification, AutoTokenizer
            except ImportError as exc:
                raise ResourceUnavailableError(
                    "the 'roberta' backend needs transformers and torch: pip install 'alignpref[nlp]'"
                ) from exc
            try:
                tokenizer = AutoTokenizer.from_pretrained(name)
                model = AutoModelForSequenceClassification.from_pretrained(name).to(self.device).eval()
            except OSError as exc:  # not in the local cache and the hub unreachable (or offline mode)
                raise ResourceUnavailableError(
                    f"cannot load {name}: {str(exc).rstrip('.')}. It needs the Hugging Face hub once (then the local cache); "
                    "offline, use backend='offline'"
                ) from exc
            if model.config.num_labels != len(TWEETEVAL_LABELS[task]):
                raise ResourceUnavailableError(
                    f"{name} has {model.config.num_labels} labels, expected {TWEETEVAL_LABELS[task]}"
                )
            self._loaded[task] = (tokenizer, model)
        return self._loaded[task]

    def predict_proba(self, task: str, texts: Sequence[str]) -> NDArray[np.float64]:
        """Class probabilities ``(n, n_labels)`` of ``task`` for each text."""
        import torch

        tokenizer, model = self._load(task)
        batches = []
        with torch.inference_mode():
            for start in range(0, len(texts), self.batch_size):
                batch = [tweet_preprocess(t) for t in texts[start : start + self.batch_size]]
                encoded = tokenizer(
                    batch, truncation=True, max_length=self.max_length, padding=True, return_tensors="pt"
                )
                logits = model(**encoded.to(self.device)).logits
                batches.append(torch.softmax(logits, dim=-1).cpu().numpy())
        n_labels = len(TWEETEVAL_LABELS[task])
        return np.concatenate(batches).astype(np.float64) if batches else np.empty((0, n_labels))



@dataclass(frozen=True)
class TweetEvalScores:
    """Held-out scores of a classifier on one TweetEval task and split.

    ``official`` is TweetEval's own metric for the task: macro-F1 for emotion,
    hate and offensive, F1 of the ironic class for irony, macro-averaged recall
    for sentiment (the leaderboard's numbers, as fractions).
    """

    task: str
    split: str
    n_examples: int
    accuracy: float
    macro_f1: float
    official: float


def evaluate_tweeteval(scorer: _LabelPredictor, data: TweetEvalData, task: str, split: str = "test") -> TweetEvalScores:
    """Score ``scorer``'s predicted labels against TweetEval's gold labels of ``task`` / ``split``."""
    from sklearn.metrics import accuracy_score, f1_score, recall_score

    texts, gold = data.read(task, split)
    predicted = scorer.predict_labels(task, texts)
    macro_f1 = float(f1_score(gold, predicted, average="macro"))
    if task == "irony":
        official = float(f1_score(gold, predicted, pos_label=1, average="binary"))
    elif task == "sentiment":
        official = float(recall_score(gold, predicted, average="macro"))
    else:
        official = macro_f1
    return TweetEvalScores(task, split, len(texts), float(accuracy_score(gold, predicted)), macro_f1, official)
