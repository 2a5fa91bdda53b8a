"""Griffe extension for the API reference: Sphinx cross-reference roles in docstrings become links.

alignpref's docstrings name other objects the Sphinx way (``:class:`~alignpref.errors.InvalidInputError```,
``:func:`mutual_information```); mkdocstrings reads Markdown, where those would show as literal text. Before the
pages render, every role becomes an optional autorefs link with the role's title in code: a link when the target is
documented on some API page, plain code otherwise (an optional link never fails the build). The source files keep
their docstrings as they are. Loaded by mkdocs.yml (``extensions``).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from typing import Any

import griffe

#: ``:role:`target``` with the roles alignpref's docstrings use; a leading ``~`` shows only the last name.
ROLE = re.compile(r":(?:py:)?(?:attr|class|data|exc|func|meth|mod|obj):`(?P<target>[^`]+)`")


def convert_roles(text: str, resolve: Callable[[str], str | None]) -> str:
    """``text`` with each Sphinx role replaced by an optional autorefs link.

    Args:
        text: a docstring.
        resolve: the full dotted path of a name as written in the docstring, or None if it names nothing known.
    """

    def replace(match: re.Match[str]) -> str:
        written = match["target"].strip()
        short = written.startswith("~")
        name = written.lstrip("~").lstrip(".")
        title = name.rsplit(".", 1)[-1] if short else name
        identifier = resolve(name)
        if identifier is None:
            return f"`{title}`"
        return f'<autoref identifier="{identifier}" optional><code>{title}</code></autoref>'

    return ROLE.sub(replace, text)


def _resolver(obj: griffe.Object) -> Callable[[str], str | None]:
    """Resolve a name as the docstring of ``obj`` means it: a full path, or a name in the scope of ``obj``."""

    def resolve(name: str) -> str | None:
        if name.split(".", 1)[0] == obj.package.name:
            return name
        head, _, rest = name.partition(".")
        try:
            path = obj.resolve(head)
        except griffe.NameResolutionError:
            return None
        return f"{path}.{rest}" if rest else path

    return resolve


def _objects(obj: griffe.Object) -> Iterator[griffe.Object]:
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _objects(member)


class SphinxRoles(griffe.Extension):
    """Rewrite the Sphinx roles in every docstring of a loaded package (see the module docstring)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        for obj in _objects(pkg):
            if obj.docstring is not None:
                obj.docstring.value = convert_roles(obj.docstring.value, _resolver(obj))
