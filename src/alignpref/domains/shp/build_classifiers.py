"""Build the offline TweetEval classifiers that ship in ``alignpref/datasets/tweeteval``.

From a clone of the repository, with TweetEval obtained either way::

    git clone --depth 1 https://github.com/cardiffnlp/tweeteval
    python -m alignpref.domains.shp.build_classifiers --tweeteval-data tweeteval/datasets \\
        --out src/alignpref/datasets/tweeteval
    python -m alignpref.domains.shp.build_classifiers --tweeteval-data cardiffnlp/tweet_eval \\
        --out src/alignpref/datasets/tweeteval          # the hub, through `datasets` (alignpref[nlp-hub])

For each task (default emotion, hate, irony, offensive) it trains the classifier of
:class:`~alignpref.domains.shp.TfidfTweetEvalScorer` on the training split (reusing
a model already in the cache for the same data, configuration and scikit-learn
version), writes it as ``<task>.npz`` and ``<task>.vocabulary.json.gz``
(:class:`~alignpref.domains.shp.TfidfTweetEvalModel`), loads what it wrote back and
scores that on the task's test split, and records everything in ``manifest.json``:
the training data's SHA-256 and size, the model's content fingerprint, the library
versions and the test scores. The folder's README.md (the model card) is written by
hand; the command prints the scores to copy into it.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Sequence
from dataclasses import asdict
from importlib.metadata import version
from pathlib import Path
from typing import Any

import click

from alignpref.domains.shp.tweeteval import (
    PRETRAINED_TASKS,
    TWEETEVAL_HUB_DATASET,
    PretrainedTweetEvalScorer,
    TfidfTweetEvalScorer,
    TweetEvalData,
    evaluate_tweeteval,
)
from alignpref.errors import AlignprefError

__all__ = ["build_classifiers", "tweeteval_data"]

MANIFEST = "manifest.json"
HUB_SOURCE = f"{TWEETEVAL_HUB_DATASET} (Hugging Face hub)"
LOCAL_SOURCE = "local folder in TweetEval's layout (github.com/cardiffnlp/tweeteval)"


def tweeteval_data(source: str | Path, tasks: Sequence[str]) -> tuple[TweetEvalData, str]:
    """The TweetEval data of ``source`` (a local folder, or :data:`TWEETEVAL_HUB_DATASET`) and how to name it.

    The name is :data:`HUB_SOURCE` or :data:`LOCAL_SOURCE`, never a local path (it would
    say nothing on another machine; the training files' hashes identify the data).
    """
    if isinstance(source, str) and source.lower() == TWEETEVAL_HUB_DATASET.lower():
        return TweetEvalData.from_hub(tasks), HUB_SOURCE
    return TweetEvalData(source, tasks), LOCAL_SOURCE


def build_classifiers(
    data: TweetEvalData, out: str | Path, *, tasks: Sequence[str] = PRETRAINED_TASKS, source: str
) -> dict[str, Any]:
    """Train, write, reload and score the classifiers of ``tasks``; write and return the manifest.

    Args:
        data: the TweetEval data to train (and test) on.
        out: the folder to write ``<task>.npz``, ``<task>.vocabulary.json.gz`` and ``manifest.json`` to.
        tasks: the tasks to build.
        source: where the data came from, recorded in the manifest.
    """
    out = Path(out)
    trained = TfidfTweetEvalScorer(data, tasks).models()
    for task in tasks:
        trained[task].save(out, task)
    shipped = PretrainedTweetEvalScorer(out, tasks)
    entries: dict[str, Any] = {}
    for task in tasks:
        split = data.training_split(task)
        texts, _ = data.read(task, split)
        model = shipped.models()[task]
        has_test = (data.root / task / "test_text.txt").is_file()
        scores = asdict(evaluate_tweeteval(shipped, data, task, "test")) if has_test else None
        entries[task] = {
            "training_split": split,
            "n_training": len(texts),
            "training_sha256": data.fingerprint(task),
            "n_terms": {name: len(terms) for name, terms in model.vocabularies.items()},
            "fingerprint": model.fingerprint(),
            "test": scores,
        }
    manifest = {
        "source": source,
        "python": platform.python_version(),
        "versions": {name: version(name) for name in ("scikit-learn", "numpy", "scipy")},
        "pipeline": "TF-IDF word 1-2-grams + char_wb 3-5-grams (min_df=2, sublinear tf, l2 per block), "
        "LogisticRegression(C=1.0, class_weight='balanced', max_iter=2000)",
        "tasks": entries,
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return manifest


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option(
    "--tweeteval-data",
    "source",
    required=True,
    help=f"TweetEval's datasets folder (github.com/cardiffnlp/tweeteval layout), or {TWEETEVAL_HUB_DATASET}.",
)
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Folder to write.")
@click.option("--tasks", default=",".join(PRETRAINED_TASKS), show_default=True, help="Comma-separated tasks.")
def main(source: str, out: Path, tasks: str) -> None:
    """Build the offline TweetEval classifiers (see the module docstring)."""
    names = [task.strip() for task in tasks.split(",") if task.strip()]
    try:
        data, description = tweeteval_data(source, names)
        manifest = build_classifiers(data, out, tasks=names, source=description)
    except AlignprefError as exc:
        raise click.ClickException(str(exc)) from exc
    click.echo(f"wrote {len(names)} classifiers and {MANIFEST} to {out}")
    click.echo("task | training examples | test examples | official | accuracy | macro-F1")
    for task, entry in manifest["tasks"].items():
        test = entry["test"]
        scores = (
            f"{test['n_examples']} | {test['official']:.3f} | {test['accuracy']:.3f} | {test['macro_f1']:.3f}"
            if test
            else "no test split"
        )
        click.echo(f"{task} | {entry['n_training']} | {scores}")


if __name__ == "__main__":
    main()
