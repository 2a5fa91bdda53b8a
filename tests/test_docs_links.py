"""Every relative link, image and snippet include in README.md and docs/ points at a file tracked by git.

A file that exists only on one machine (an untracked figure, a folder beside the repository) is a broken link in
everyone else's clone, so "exists on disk" is not enough: the target must be in ``git ls-files``. Links are Markdown
inline links and images (``[text](target)``, ``![alt](target)``), reference definitions (``[name]: target``) and
HTML ``src``/``href`` attributes, outside code; snippet includes are pymdownx.snippets lines
(``--8<-- "path"``), resolved from the repository root as mkdocs.yml's ``base_path`` says, and read everywhere
(pymdownx expands them inside code blocks too). Absolute URLs and pure anchors are not checked here; anchors
within the site are checked by ``mkdocs build --strict``.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path, PurePosixPath
from urllib.parse import unquote

import pytest

REPO = Path(__file__).resolve().parents[1]

FENCE = re.compile(r"^\s*(```|~~~)")
CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1")
INLINE_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*(?P<target><[^>]*>|[^)\s]+)(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE_DEFINITION = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*(?P<target><[^>]*>|\S+)")
HTML_ATTRIBUTE = re.compile(r"\b(?:src|href)\s*=\s*[\"'](?P<target>[^\"']+)[\"']")
SNIPPET = re.compile(r"^\s*-{1,}8<-{1,}\s+(?P<quote>[\"']?)(?P<target>[^\"'\s]+)(?P=quote)\s*$")
SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


def tracked_files(root: Path) -> set[str] | None:
    """Paths (POSIX, relative to ``root``) of the files git tracks there; None unless ``root`` is a checkout's top."""
    try:
        top = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--show-toplevel"], capture_output=True, check=True, timeout=60
        ).stdout
        listing = subprocess.run(
            ["git", "-C", str(root), "ls-files", "-z"], capture_output=True, check=True, timeout=60
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    if Path(top.decode().strip()).resolve() != root.resolve():
        return None
    return {name for name in listing.decode("utf-8").split("\0") if name}


def link_targets(text: str) -> list[tuple[int, str]]:
    """``(line number, target)`` of every link and image in Markdown ``text``, outside fenced code and code spans."""
    targets = []
    in_fence = False
    for number, line in enumerate(text.splitlines(), start=1):
        if FENCE.match(line):
            in_fence = not in_fence
            continue
        if in_fence:
            continue
        prose = CODE_SPAN.sub("", line)
        for pattern in (INLINE_LINK, REFERENCE_DEFINITION, HTML_ATTRIBUTE):
            targets += [(number, match["target"].strip("<>")) for match in pattern.finditer(prose)]
    return targets


def snippet_targets(text: str) -> list[tuple[int, str]]:
    """``(line number, path)`` of every single-line pymdownx.snippets include in ``text``."""
    return [
        (number, match["target"])
        for number, line in enumerate(text.splitlines(), start=1)
        if (match := SNIPPET.match(line))
    ]


def _is_tracked(path: PurePosixPath, tracked: set[str]) -> bool:
    """A tracked file, or a folder holding one."""
    name = str(path)
    return name in tracked or any(file.startswith(name.rstrip("/") + "/") for file in tracked)


def _within_repository(target: str, base: PurePosixPath) -> PurePosixPath | None:
    """``target`` resolved against ``base`` (both relative to the repository root), or None if it leaves it."""
    parts: list[str] = []
    for part in (*base.parts, *PurePosixPath(target).parts):
        if part == "..":
            if not parts:
                return None
            parts.pop()
        elif part not in (".", ""):
            parts.append(part)
    return PurePosixPath(*parts) if parts else PurePosixPath(".")


def broken_links(page: Path, root: Path, tracked: set[str]) -> list[str]:
    """One message per link, image or snippet include of ``page`` whose target is not a file git tracks."""
    text = page.read_text(encoding="utf-8")
    name = page.relative_to(root).as_posix()
    folder = PurePosixPath(name).parent
    problems = []
    checks = [(number, target, folder, "link") for number, target in link_targets(text)]
    checks += [(number, target, PurePosixPath("."), "snippet") for number, target in snippet_targets(text)]
    for number, target, base, kind in checks:
        if SCHEME.match(target) or target.startswith(("#", "/")):
            continue
        path_part = unquote(target.split("#", 1)[0].split("?", 1)[0])
        if not path_part:
            continue
        resolved = _within_repository(path_part, base)
        if resolved is None:
            problems.append(f"{name}:{number}: {kind} {target!r} leaves the repository")
        elif not _is_tracked(resolved, tracked):
            problems.append(f"{name}:{number}: {kind} {target!r} -> {resolved} is not tracked by git")
    return problems


def documentation_pages(root: Path) -> list[Path]:
    """README.md and every Markdown file under docs/."""
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def _git(root: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True, timeout=60)


def test_every_relative_link_image_and_snippet_points_at_a_tracked_file():
    tracked = tracked_files(REPO)
    if tracked is None:
        pytest.skip("not a git checkout (or git is missing): 'tracked by git' cannot be checked")
    pages = documentation_pages(REPO)
    assert len(pages) > 10, f"expected README.md and the docs pages, found {[p.name for p in pages]}"
    problems = [problem for page in pages for problem in broken_links(page, REPO, tracked)]
    assert not problems, "broken links:\n" + "\n".join(problems)


def test_the_pages_have_links_to_check():
    """The checker finds the README's figure and a results page's snippet include (it is not checking nothing)."""
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert "docs/results/synthetic/figure.png" in [target for _, target in link_targets(readme)]
    results = (REPO / "docs" / "results" / "synthetic.md").read_text(encoding="utf-8")
    assert ("docs/results/synthetic/summary.md") in [target for _, target in snippet_targets(results)]


def test_broken_links_in_a_temporary_page_are_reported(tmp_path):
    """Negative control: a repository with a page that links a tracked file, an untracked one and a missing one."""
    if tracked_files(REPO) is None:
        pytest.skip("git is not usable here")
    _git(tmp_path, "init", "-q")
    (tmp_path / "docs" / "img").mkdir(parents=True)
    (tmp_path / "docs" / "img" / "tracked.png").write_bytes(b"png")
    (tmp_path / "docs" / "table.md").write_text("| a |\n|---|\n| 1 |\n")
    (tmp_path / "docs" / "other.md").write_text("# Other\n")
    _git(tmp_path, "add", "docs")
    (tmp_path / "docs" / "img" / "untracked.png").write_bytes(b"png")  # on disk, never added
    lines = [
        "# A page",
        "[fine](other.md#other) ![fine](img/tracked.png) [web](https://example.org/x.md) [anchor](#a-page)",
        "[missing](nope.md) and ![untracked](img/untracked.png)",
        '<img src="img/missing.svg" alt="">',
        "[outside](../../elsewhere.md)",
        "`[in code](not-checked.md)`",
        "```",
        "[in a fence](not-checked-either.md)",
        "```",
        '--8<-- "docs/table.md"',
        '--8<-- "docs/no-such-table.md"',
        "[ref]: missing-reference.md",
    ]
    page = tmp_path / "docs" / "page.md"
    page.write_text("\n".join(lines) + "\n")
    tracked = tracked_files(tmp_path)
    assert tracked == {"docs/img/tracked.png", "docs/table.md", "docs/other.md"}
    problems = broken_links(page, tmp_path, tracked)
    assert problems == [
        "docs/page.md:3: link 'nope.md' -> docs/nope.md is not tracked by git",
        "docs/page.md:3: link 'img/untracked.png' -> docs/img/untracked.png is not tracked by git",
        "docs/page.md:4: link 'img/missing.svg' -> docs/img/missing.svg is not tracked by git",
        "docs/page.md:5: link '../../elsewhere.md' leaves the repository",
        "docs/page.md:12: link 'missing-reference.md' -> docs/missing-reference.md is not tracked by git",
        "docs/page.md:11: snippet 'docs/no-such-table.md' -> docs/no-such-table.md is not tracked by git",
    ]
