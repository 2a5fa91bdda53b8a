"""The data that ships inside the package is listed in pyproject.toml's package data and carries its licence."""

from __future__ import annotations

import tomllib
from pathlib import Path

from alignpref.datasets import BUILTIN_DATASETS, builtin_dataset

ROOT = Path(__file__).resolve().parents[1]


def test_every_shipped_file_is_package_data() -> None:
    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    package = ROOT / "src" / "alignpref" / "datasets"
    data = {p for p in package.rglob("*") if p.is_file() and p.suffix not in (".py", ".pyc")}
    assert len(data) > 10, "the shipped data files are missing"
    covered = {p for pattern in patterns["alignpref.datasets"] for p in package.glob(pattern)}  # setuptools' globs
    missing = sorted(p.relative_to(package).as_posix() for p in data - covered)
    assert not missing, f"not in [tool.setuptools.package-data] alignpref.datasets: {missing}"


def test_every_builtin_data_set_has_its_licence_beside_it() -> None:
    for name in BUILTIN_DATASETS:
        card = (builtin_dataset(name) / "README.md").read_text()
        assert "## Licence" in card, f"{name}/README.md has no Licence section"
