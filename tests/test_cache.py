"""The cache root: ``$ALIGNPREF_CACHE_DIR``, else ``$XDG_CACHE_HOME/alignpref``, else ``~/.cache/alignpref``."""

from __future__ import annotations

from pathlib import Path

import pytest

from alignpref.cache import cache_dir


@pytest.fixture
def clean_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> pytest.MonkeyPatch:
    monkeypatch.delenv("ALIGNPREF_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    return monkeypatch


def test_the_alignpref_setting_wins_over_xdg(clean_environment: pytest.MonkeyPatch, tmp_path: Path) -> None:
    clean_environment.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    clean_environment.setenv("ALIGNPREF_CACHE_DIR", str(tmp_path / "mine"))
    assert cache_dir("models", "x") == tmp_path / "mine" / "models" / "x"
    assert not (tmp_path / "xdg").exists()


def test_xdg_then_home(clean_environment: pytest.MonkeyPatch, tmp_path: Path) -> None:
    assert cache_dir("data") == tmp_path / "home" / ".cache" / "alignpref" / "data"
    clean_environment.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir("data") == tmp_path / "xdg" / "alignpref" / "data"
    clean_environment.setenv("ALIGNPREF_CACHE_DIR", "")  # set but empty: as if unset
    assert cache_dir() == tmp_path / "xdg" / "alignpref"


def test_the_folder_is_created_and_reused(clean_environment: pytest.MonkeyPatch, tmp_path: Path) -> None:
    clean_environment.setenv("ALIGNPREF_CACHE_DIR", str(tmp_path / "cache"))
    made = cache_dir("features", "deep")
    assert made.is_dir()
    (made / "kept").write_text("x")
    assert cache_dir("features", "deep") == made
    assert (made / "kept").read_text() == "x"
