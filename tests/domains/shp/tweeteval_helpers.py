"""A tiny TweetEval in TweetEval's own layout, written by the tests (no tweet of TweetEval ships with alignpref)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from alignpref.domains.shp import TWEETEVAL_LABELS

FILLER = ("today", "the", "really", "just", "my", "this", "again", "so", "what", "people", "time", "here")

# Cue words of each class: a tweet of a class holds two or three of its cues, so the classes are separable.
CUES: dict[str, tuple[tuple[str, ...], ...]] = {
    "emotion": (
        ("furious", "rage", "hateit", "annoyed", "livid"),
        ("delighted", "laughing", "yay", "fun", "joyful"),
        ("hopeful", "believe", "tomorrow", "brighter", "onward"),
        ("crying", "lonely", "miss", "tears", "grief"),
    ),
    "hate": (
        ("neighbours", "welcome", "together", "kindness", "community"),
        ("vermin", "deport", "invaders", "scum", "filth"),
    ),
    "irony": (
        ("timetable", "platform", "station", "schedule", "arrives"),
        ("#not", "yeahright", "sooo", "lovely", "wonderfull"),
    ),
    "offensive": (
        ("thanks", "helpful", "appreciate", "kind", "answer"),
        ("idiot", "moron", "stupid", "shutup", "loser"),
    ),
    "sentiment": (
        ("awful", "worst", "terrible", "broken", "hate"),
        ("meeting", "tuesday", "report", "scheduled", "update"),
        ("love", "great", "amazing", "best", "happy"),
    ),
}

SPLIT_SIZES = {"train": 30, "val": 10, "test": 10}
"""Tweets per class in each split."""


def tiny_tweet(task: str, label: int, rng: np.random.Generator) -> str:
    """One synthetic tweet of class ``label``: two or three of its cues among filler, sometimes a mention or link."""
    words = list(rng.choice(CUES[task][label], size=int(rng.integers(2, 4)), replace=False))
    words += list(rng.choice(FILLER, size=int(rng.integers(2, 5))))
    rng.shuffle(words)
    if rng.random() < 0.3:
        words.insert(0, f"@user{int(rng.integers(100))}")
    if rng.random() < 0.2:
        words.append("https://example.org/" + str(int(rng.integers(1000))))
    return " ".join(words)


def write_tiny_tweeteval(root: Path, *, seed: int = 7) -> Path:
    """Write ``root/<task>/{split}_{text,labels}.txt`` and ``mapping.txt`` for all five tasks; return ``root``.

    Like the copy the project was built from, sentiment has no training split (only ``val`` and ``test``).
    """
    rng = np.random.default_rng(seed)
    for task, labels in TWEETEVAL_LABELS.items():
        folder = root / task
        folder.mkdir(parents=True)
        (folder / "mapping.txt").write_text("".join(f"{i}\t{name}\n" for i, name in enumerate(labels)))
        for split, per_class in SPLIT_SIZES.items():
            if task == "sentiment" and split == "train":
                continue
            ids = rng.permutation(np.repeat(np.arange(len(labels)), per_class))
            (folder / f"{split}_text.txt").write_text("".join(tiny_tweet(task, int(i), rng) + "\n" for i in ids))
            (folder / f"{split}_labels.txt").write_text("".join(f"{i}\n" for i in ids))
    return root
