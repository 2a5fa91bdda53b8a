"""Readability scores against values computed by hand from the formulas."""

from __future__ import annotations

import numpy as np
import pytest

from alignpref.domains.shp import READABILITY_FEATURES, ReadabilityScorer


@pytest.fixture(scope="module")
def scorer() -> ReadabilityScorer:
    return ReadabilityScorer()


def test_a_sentence_of_one_syllable_words(scorer: ReadabilityScorer) -> None:
    # "The cat sat on the mat.": W = 6 words, S = 1 sentence, Y = 6 syllables, L = 17 letters,
    # C = 18 characters without spaces (the full stop counts), D = 0 words off the easy list.
    w, s, y, letters, chars = 6, 1, 6, 17, 18
    expected = [
        0.39 * w / s + 11.8 * y / w - 15.59,  # Flesch-Kincaid grade: -1.45
        206.835 - 1.015 * w / s - 84.6 * y / w,  # Flesch reading ease: 116.145
        0.0496 * w / s,  # Dale-Chall, no difficult word: 0.2976
        0.058 * 100 * letters / w - 0.296 * 100 * s / w - 15.8,  # Coleman-Liau: -4.3
        4.71 * chars / w + 0.5 * w / s - 21.43,  # automated readability index: -4.3
    ]
    values = scorer.score(["The cat sat on the mat."], [""])
    assert values.shape == (1, len(READABILITY_FEATURES))
    np.testing.assert_allclose(values[0], expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(values[0], [-1.45, 116.145, 0.2976, -4.3, -4.3], atol=1e-9)


def test_long_hard_words(scorer: ReadabilityScorer) -> None:
    # Phi-lo-soph-i-cal (5) e-pis-te-mol-o-gy (6) in-ves-ti-gates (4) jus-ti-fi-ca-tion (5): Y = 20, W = 4,
    # S = 1, and all four words are off the Dale-Chall list (100% difficult, so + 3.6365).
    grade, ease, dale_chall = scorer.score(["Philosophical epistemology investigates justification."], [""])[0, :3]
    assert grade == pytest.approx(0.39 * 4 + 11.8 * 20 / 4 - 15.59)  # 44.97
    assert ease == pytest.approx(206.835 - 1.015 * 4 - 84.6 * 20 / 4)  # -220.225
    assert dale_chall == pytest.approx(0.1579 * 100 + 0.0496 * 4 + 3.6365)  # 19.6249


def test_scores_depend_on_ratios_only(scorer: ReadabilityScorer) -> None:
    one, two = scorer.score(["The cat sat on the mat.", "The cat sat on the mat. The dog ate a big bone."], ["", ""])
    np.testing.assert_allclose(one, two, atol=1e-9)


def test_global_textstat_settings_do_not_leak_in(scorer: ReadabilityScorer) -> None:
    import textstat

    textstat.set_rounding_points(0)
    try:
        assert scorer.score(["The cat sat on the mat."], [""])[0, 1] == pytest.approx(116.145)
    finally:
        textstat.set_rounding_points(None)
