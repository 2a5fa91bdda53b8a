"""Name lookup shared by the registries of policies and metrics: canonical names, aliases, one error."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Protocol, TypeVar

from alignpref.errors import InvalidInputError


class _Named(Protocol):
    @property
    def name(self) -> str: ...

    @property
    def aliases(self) -> tuple[str, ...]: ...


SpecT = TypeVar("SpecT", bound=_Named)


def alias_table(specs: Iterable[_Named]) -> dict[str, str]:
    """Alias -> canonical name for every spec."""
    return {alias: spec.name for spec in specs for alias in spec.aliases}


def lookup(kind: str, name: str, specs: Mapping[str, SpecT], aliases: Mapping[str, str]) -> SpecT:
    """The spec of ``name`` (a canonical name or an alias).

    Raises:
        InvalidInputError: ``name`` names no spec (the error is named ``kind`` and lists the choices).
    """
    canonical = aliases.get(name, name) if isinstance(name, str) else name
    if canonical not in specs:
        raise InvalidInputError(
            kind,
            f"unknown {kind} {name!r}; choose one of {', '.join(specs)} (aliases: {', '.join(sorted(aliases))})",
        )
    return specs[canonical]


def find(name: str, specs: Mapping[str, SpecT], aliases: Mapping[str, str]) -> SpecT | None:
    """The spec of ``name``, or ``None`` when it names none."""
    return specs.get(aliases.get(name, name))
