"""Links into the docs resolve: every relative link of the README and the changelog, and
every ``docs/<page>.md#anchor`` named in the code, points to a file and a section that
exist. (Links between the docs pages are checked by ``make docs``: mkdocs --strict.)

Anchors are GitHub's (lower case, punctuation dropped, spaces to hyphens). The design
page's section titles must give the same anchor on GitHub and on the docs site, since the
code links to them; that is checked too, against Python-Markdown's slug rule.
"""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LINK = re.compile(r"\]\(([^)\s]+)\)")
DOC_REF = re.compile(r"\bdocs/([\w/.-]+\.md)#([\w-]+)")
SOURCES = ("*.py", "*.toml", "*.md", "*.service", "*.json5", "*.yaml", "Makefile")
SKIP = {".git", ".venv", "site", "out", "build", "dist", "__pycache__", ".pytest_cache"}


def headings(path: Path) -> list[str]:
    """The section titles of a Markdown file, outside fenced code blocks."""
    out, fenced = [], False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced and (m := re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)):
            out.append(m.group(1))
    return out


def github_slug(title: str) -> str:
    text = re.sub(r"[^\w\- ]", "", title.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def markdown_slug(title: str) -> str:
    """Python-Markdown's toc slugify (what the docs site's anchors are)."""
    text = unicodedata.normalize("NFKD", title.replace("`", "")).encode("ascii", "ignore")
    text = re.sub(r"[^\w\s-]", "", text.decode("ascii")).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def anchors(path: Path) -> set[str]:
    return {github_slug(h) for h in headings(path)}


def check_link(source: Path, target: str) -> str | None:
    """What is wrong with one relative link, or None."""
    if re.match(r"[a-z]+:", target):  # a URL: not ours to check
        return None
    file_part, _, anchor = target.partition("#")
    dest = (source.parent / file_part).resolve() if file_part else source
    if not dest.exists():
        return f"{source.relative_to(ROOT)}: {target}: no file {file_part}"
    if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
        return f"{source.relative_to(ROOT)}: {target}: no section #{anchor} in {file_part}"
    return None


def test_readme_and_changelog_links_resolve():
    problems, count = [], 0
    for name in ("README.md", "CHANGELOG.md"):
        path = ROOT / name
        for target in LINK.findall(path.read_text(encoding="utf-8")):
            count += 1
            if (problem := check_link(path, target)) is not None:
                problems.append(problem)
    assert count > 10  # the README links to the docs pages
    assert problems == []


def test_the_changelog_links_nothing_the_docs_site_cannot_resolve():
    """The docs site includes CHANGELOG.md as docs/changelog.md, where a link written from
    the top of the repository (``docs/x.md``) points nowhere: the strict build refuses it."""
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    relative = [t for t in LINK.findall(text) if not re.match(r"[a-z]+://|#", t)]
    assert relative == []


def test_a_broken_link_is_found():
    page = ROOT / "docs" / "design.md"
    assert check_link(page, "design.md#packages-and-the-direction-of-their-imports") is None
    assert check_link(page, "design.md#no-such-section") is not None
    assert check_link(page, "no_such_page.md") is not None


def test_design_anchors_named_in_the_code_exist():
    refs = []
    for pattern in SOURCES:
        for path in ROOT.rglob(pattern):
            if SKIP.intersection(path.relative_to(ROOT).parts) or not path.is_file():
                continue
            for page, anchor in DOC_REF.findall(path.read_text(encoding="utf-8", errors="replace")):
                refs.append((path.relative_to(ROOT), page, anchor))
    missing = [(str(src), page, anchor) for src, page, anchor in refs
               if not (ROOT / "docs" / page).exists()
               or anchor not in anchors(ROOT / "docs" / page)]
    assert refs  # the README links to a section of the design page at least
    assert missing == []


def test_design_anchors_are_the_same_on_github_and_the_docs_site():
    titles = headings(ROOT / "docs" / "design.md")
    assert any(t.startswith("3. ") for t in titles)  # the paper's numbered points
    assert [github_slug(t) for t in titles] == [markdown_slug(t) for t in titles]
