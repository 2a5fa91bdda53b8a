"""The API reference's griffe extension (docs/griffe_sphinx_roles.py): Sphinx roles in docstrings become links."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("griffe", reason="the docs extra (pip install -e '.[docs]') is not installed")

_PATH = Path(__file__).resolve().parents[1] / "docs" / "griffe_sphinx_roles.py"
_SPEC = importlib.util.spec_from_file_location("griffe_sphinx_roles", _PATH)
assert _SPEC is not None
assert _SPEC.loader is not None
roles = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(roles)

KNOWN = {"mutual_information": "alignpref.acquisition.mutual_information", "Learner": "alignpref.learner.Learner"}


def test_a_known_name_becomes_an_optional_link_with_the_written_title():
    text = "See :func:`mutual_information` and :class:`Learner`."
    assert roles.convert_roles(text, KNOWN.get) == (
        'See <autoref identifier="alignpref.acquisition.mutual_information" optional>'
        "<code>mutual_information</code></autoref> and "
        '<autoref identifier="alignpref.learner.Learner" optional><code>Learner</code></autoref>.'
    )


def test_a_tilde_shows_the_last_name_and_an_unknown_name_stays_code():
    def resolve(name: str) -> str | None:
        return name if name.startswith("alignpref.") else None

    text = ":class:`~alignpref.errors.InvalidInputError` or :meth:`sklearn.Pipeline.fit`; ``x`` stays"
    assert roles.convert_roles(text, resolve) == (
        '<autoref identifier="alignpref.errors.InvalidInputError" optional><code>InvalidInputError</code></autoref>'
        " or `sklearn.Pipeline.fit`; ``x`` stays"
    )


def test_the_extension_resolves_names_in_the_scope_of_the_docstring():
    griffe = pytest.importorskip("griffe")
    package = griffe.load("alignpref.acquisition", search_paths=[str(Path(__file__).resolve().parents[1] / "src")])
    roles.SphinxRoles().on_package(pkg=package)
    text = package.docstring.value
    assert ":func:" not in text
    assert ":class:" not in text
    assert '<autoref identifier="alignpref.acquisition.mutual_information" optional>' in text
