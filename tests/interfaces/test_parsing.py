"""The one strict parser of whole numbers sent as text: ASCII digits, bounded, never an error other than ours."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from alignpref.errors import InvalidInputError
from alignpref.interfaces.parsing import MAX_ID, parse_whole_number, shown_number, shown_value


@pytest.mark.parametrize(
    "text",
    # The look-alike digits (superscripts, circled, Arabic-Indic, fullwidth) are what the test refuses.
    ["²", "①", "¹", "٣", "１", "1²", "-1", "+1", "1.0", "1e3", "0x1f", "1_000", "", " ", "\x00", "nan", "1 2", "\n1"],  # noqa: RUF001
)
def test_anything_but_ascii_digits_is_refused(text: str) -> None:
    with pytest.raises(InvalidInputError, match=r"^count: expected a whole number from 0 to"):
        parse_whole_number(text, "count")


@pytest.mark.parametrize("text", [str(MAX_ID + 1), str(2**64), str(10**30), "9" * 5000, "1" + "0" * 4301])
def test_numbers_beyond_the_range_are_refused_with_a_short_message(text: str) -> None:
    with pytest.raises(InvalidInputError, match="count: expected a whole number from 0 to") as refused:
        parse_whole_number(text, "count")
    assert len(str(refused.value)) < 120


def test_blanks_around_and_leading_zeros_are_accepted() -> None:
    assert parse_whole_number(" 007\t", "count") == 7
    assert parse_whole_number("0" * 5000 + "12", "count") == 12
    assert parse_whole_number(str(MAX_ID), "count") == MAX_ID
    assert parse_whole_number("3", "count", minimum=3, maximum=3) == 3
    with pytest.raises(InvalidInputError, match="from 1 to 5, got '6'"):
        parse_whole_number("6", "count", minimum=1, maximum=5)
    with pytest.raises(InvalidInputError, match="from 1 to 5, got '0'"):
        parse_whole_number("0", "count", minimum=1, maximum=5)


def test_shown_value_cuts_long_texts_and_numbers() -> None:
    assert shown_value("ab") == "'ab'"
    assert shown_value("x" * 1000) == repr("x" * 24) + "... (1000 characters)"
    assert shown_number(10**39) == "1" + "0" * 39
    assert shown_number(-(10**40)) == "a number of about 40 digits"
    assert shown_number(10**5000) == "a number of about 5000 digits"


@given(st.integers(min_value=0, max_value=MAX_ID))
def test_every_number_in_range_reads_back(number: int) -> None:
    assert parse_whole_number(str(number), "n") == number


# Look-alike digits (superscripts, circled, Arabic-Indic, fullwidth) are the point of these texts.
NUMBER_LIKE_TEXT = st.one_of(st.text(max_size=40), st.text(alphabet="0123456789²①¹٣１ \t+-_.e", max_size=30))  # noqa: RUF001


@given(NUMBER_LIKE_TEXT, st.integers(min_value=0, max_value=10**6), st.integers(min_value=0, max_value=MAX_ID))
def test_any_text_gives_a_number_in_range_or_our_error(text: str, minimum: int, span: int) -> None:
    maximum = min(minimum + span, MAX_ID)
    try:
        number = parse_whole_number(text, "n", minimum=minimum, maximum=maximum)
    except InvalidInputError as error:
        assert error.argument == "n"  # noqa: PT017 - any text may be refused, so the error is an outcome, not expected
        return
    assert minimum <= number <= maximum
    stripped = text.strip(" \t")
    assert stripped.isascii()
    assert stripped.isdigit()
    assert int(stripped) == number
