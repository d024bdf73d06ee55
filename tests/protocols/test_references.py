"""References ship with the repository: nothing cites the project's private notes, and every
``docs/references/<page>.md#<anchor>`` a file cites exists.

The project was built from notes that never shipped (a reference compilation and four "seed"
documents); docs/references/ now holds the numbers and protocol facts they gave, each cited by
paper, table or official file. These tests keep it so.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
REFS = ROOT / "docs" / "references"
THIS = Path(__file__).resolve().relative_to(ROOT).as_posix()

# Citations a reader who clones the repository cannot follow: the unshipped compilations
# (papers.md and lidar.md under shared/reference/, cited by section sign) and the seed-document
# labels ("seed 001"). docs/references/lidar.md and replications/lidar.md are cited by path.
UNSHIPPED = re.compile(r"papers\.md|shared/reference|seed 00[0-9]|(?<![\w/])lidar\.md §", re.IGNORECASE)
# Where the unshipped names may appear: the references themselves (their index says which seed
# label became which citation), the list of Python lines still to rewrite, and this test.
ALLOWED = ("docs/references/", "PY_CITATIONS.txt", THIS)
CITED = re.compile(r"docs/references/([A-Za-z0-9_.-]+\.md)(?:#([A-Za-z0-9_-]+))?")
LINK = re.compile(r"\]\(([A-Za-z0-9_.-]*\.md)?(?:#([A-Za-z0-9_-]+))?\)")


def tracked_files() -> list[str]:
    """Files git tracks here, plus untracked ones it does not ignore (new files count too)."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "--cached", "--others", "--exclude-standard"],
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return sorted({p for p in out.splitlines() if (ROOT / p).is_file()})


def text_of(rel: str) -> str:
    return (ROOT / rel).read_text(encoding="utf-8", errors="replace")


def scanned(py: bool) -> list[str]:
    files = [p for p in tracked_files() if not p.startswith(ALLOWED) and p not in ALLOWED]
    files = [p for p in files if not p.endswith((".csv", ".npz", ".png", ".jpg", ".pdf"))]
    return [p for p in files if p.endswith(".py") == py]


def offending_lines(files: list[str]) -> list[str]:
    return [f"{rel}:{n}: {line.strip()[:120]}"
            for rel in files for n, line in enumerate(text_of(rel).splitlines(), 1) if UNSHIPPED.search(line)]


def slug(heading: str) -> str:
    """GitHub's anchor for a markdown heading."""
    s = re.sub(r"<[^>]+>", "", heading).strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = page.read_text(encoding="utf-8")
    found = set(re.findall(r'<a id="([A-Za-z0-9_-]+)"', text))
    found |= {slug(h) for h in re.findall(r"^#{1,6} (.+)$", text, flags=re.MULTILINE)}
    return found


def test_no_file_but_python_cites_unshipped_notes():
    bad = offending_lines(scanned(py=False))
    assert not bad, "cite docs/references/<paper>.md instead of the unshipped notes:\n" + "\n".join(bad)


def test_python_files_cite_no_unshipped_notes():
    bad = offending_lines(scanned(py=True))
    assert not bad, "cite docs/references/<paper>.md instead of the unshipped notes:\n" + "\n".join(bad)


def test_every_cited_reference_anchor_exists():
    missing = []
    for rel in tracked_files():
        if rel.endswith((".csv", ".npz", ".png", ".jpg", ".pdf")) or rel.startswith("docs/references/"):
            continue
        for page, anchor in CITED.findall(text_of(rel)):
            target = REFS / page
            if not target.is_file():
                missing.append(f"{rel}: docs/references/{page} does not exist")
            elif anchor and anchor not in anchors(target):
                missing.append(f"{rel}: docs/references/{page}#{anchor} has no such anchor")
    assert not missing, "\n".join(missing)


def test_protocols_cite_the_references():
    # Every protocol that takes a number or setting from outside the repository points at its page.
    for toml in sorted((ROOT / "protocols").glob("*.toml")):
        if toml.stem.endswith("_expected"):
            continue
        assert "docs/references/" in toml.read_text(encoding="utf-8"), toml.name


def test_links_between_reference_pages_resolve():
    pages = sorted(REFS.glob("*.md"))
    assert {p.name for p in pages} >= {"README.md", "rad.md", "drq.md", "drqv2.md", "redq.md", "droq.md", "lidar.md"}
    index = (REFS / "README.md").read_text(encoding="utf-8")
    missing = [f"README.md does not list {p.name}" for p in pages if p.name != "README.md" and f"({p.name})" not in index]
    for page in pages:
        for target, anchor in LINK.findall(page.read_text(encoding="utf-8")):
            dest = REFS / target if target else page
            if not dest.is_file():
                missing.append(f"{page.name}: {target} does not exist")
            elif anchor and anchor not in anchors(dest):
                missing.append(f"{page.name}: {target or page.name}#{anchor} has no such anchor")
    assert not missing, "\n".join(missing)
