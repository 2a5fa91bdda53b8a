"""Strict reading of the numbers that arrive as text: form fields, URL segments, key presses.

Every number a person or a browser sends goes through :func:`parse_whole_number`. It accepts
ASCII digits only: ``str.isdigit()`` also accepts ``'²'`` and ``'①'`` (which ``int()``
refuses) and ``int()`` accepts ``'٣'``, a fullwidth ``'\\uff11'``, ``'1_000'`` and ``' +1'``, so neither is the
test. The length is checked before conversion (``int()`` refuses texts of more than 4,300
digits with a ``ValueError``), and the range after, so a value too large for the database's
integer columns (SQLite raises ``OverflowError`` from 2**63 on) never reaches it.
"""

from __future__ import annotations

import math
import re

from alignpref.errors import InvalidInputError

MAX_ID = 2**63 - 1
"""The largest row id any supported database can hold (SQLite's and PostgreSQL's 64-bit integers)."""

_ASCII_DIGITS = re.compile(r"[0-9]+")
_ASCII_DECIMAL = re.compile(r"[0-9]{1,12}(?:\.[0-9]{1,12})?")
_BLANKS = " \t"
_SHOWN_CHARACTERS = 24
_SHOWN_DIGITS = 40


def shown_value(text: str) -> str:
    """``text`` for an error message: its ``repr``, cut to a few characters when long."""
    if len(text) <= _SHOWN_CHARACTERS:
        return repr(text)
    return f"{text[:_SHOWN_CHARACTERS]!r}... ({len(text)} characters)"


def shown_number(number: int) -> str:
    """``number`` for an error message; a huge one by its size (``str()`` refuses more than 4,300 digits)."""
    if abs(number) < 10**_SHOWN_DIGITS:
        return str(number)
    return f"a number of about {round(abs(number).bit_length() * math.log10(2))} digits"


def parse_whole_number(text: str, argument: str, *, minimum: int = 0, maximum: int = MAX_ID) -> int:
    """``text`` (ASCII digits, blanks around them ignored) as an int in ``[minimum, maximum]``.

    Raises:
        InvalidInputError: naming ``argument``, when ``text`` is anything else.
    """
    expected = f"expected a whole number from {minimum} to {maximum}"
    if not isinstance(text, str):
        raise InvalidInputError(argument, f"{expected}, got {text!r}")
    digits = text.strip(_BLANKS)
    if not _ASCII_DIGITS.fullmatch(digits):
        raise InvalidInputError(argument, f"{expected}, got {shown_value(text)}")
    significant = digits.lstrip("0") or "0"
    if len(significant) > len(str(maximum)) or not minimum <= int(significant) <= maximum:
        raise InvalidInputError(argument, f"{expected}, got {shown_value(text)}")
    return int(significant)


def parse_decimal(text: str, argument: str) -> float:
    """``text`` (ASCII digits with an optional fraction, ``0.25``; blanks around it ignored) as a float >= 0.

    ``float()`` would also take ``'nan'``, ``'1e999'``, ``'1_0'`` and Unicode digits.

    Raises:
        InvalidInputError: naming ``argument``, when ``text`` is anything else.
    """
    expected = "expected a decimal number >= 0 such as 0.1"
    if not isinstance(text, str):
        raise InvalidInputError(argument, f"{expected}, got {text!r}")
    if not _ASCII_DECIMAL.fullmatch(text.strip(_BLANKS)):
        raise InvalidInputError(argument, f"{expected}, got {shown_value(text)}")
    return float(text.strip(_BLANKS))
