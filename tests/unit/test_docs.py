"""The docs hold together: every citation of the code names a real page and heading, every relative
link of README.md and docs/*.md resolves, and the two entry pages stay short (docs/ARCHITECTURE.md)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
CODE_DIRS = ("common", "server", "searcher", "target", "tests", "scripts", "experiments")
ARCHITECTURE_MAX_BYTES = 20_000
README_MAX_BYTES = 15_000

CITATION = re.compile(r'docs/([A-Za-z0-9_.-]+\.md), "([^"\n]+)"')
HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
FENCE = re.compile(r"^ {0,3}(```|~~~)")
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^()\s]+)(?:\s+\"[^\"]*\")?\)|!\[[^\]]*\]\(([^()\s]+)\)")
INLINE_CODE = re.compile(r"`[^`\n]*`")


def headings(text: str) -> list[str]:
    """The headings of a markdown text, ``#`` stripped, outside fenced code blocks."""
    found, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
        elif not fenced and (m := HEADING.match(line)):
            found.append(m.group(2))
    return found


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation but ``-`` and ``_`` dropped, spaces to ``-``."""
    text = heading.strip().lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Every anchor GitHub makes for the headings of ``text`` (a repeated slug gets ``-1``, ``-2``, ...)."""
    seen: dict[str, int] = {}
    result = set()
    for heading in headings(text):
        base = slug(heading)
        n = seen.get(base, 0)
        seen[base] = n + 1
        result.add(base if n == 0 else f"{base}-{n}")
    return result


def citations(root: Path = ROOT) -> list[tuple[str, str, str]]:
    """``(file:line, page, heading)`` for every ``docs/<page>.md, "<Heading>"`` in the code's *.py files."""
    found = []
    for folder in CODE_DIRS:
        for path in sorted((root / folder).rglob("*.py")):
            if path == Path(__file__).resolve():  # its examples of broken citations are on purpose
                continue
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                for m in CITATION.finditer(line):
                    found.append((f"{path.relative_to(root)}:{n}", m.group(1), m.group(2)))
    return found


def citation_errors(root: Path = ROOT) -> list[str]:
    errors = []
    for where, page, heading in citations(root):
        path = root / "docs" / page
        if not path.is_file():
            errors.append(f"{where}: docs/{page} does not exist")
        elif heading not in headings(path.read_text(encoding="utf-8")):
            errors.append(f'{where}: docs/{page} has no heading "{heading}"')
    return errors


def links(text: str) -> list[str]:
    """The targets of the markdown links and images of ``text``, outside code."""
    found, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if fenced:
            continue
        for m in LINK.finditer(INLINE_CODE.sub("", line)):
            found.append(m.group(1) or m.group(2))
    return found


def link_errors(pages: list[Path]) -> list[str]:
    errors = []
    for page in pages:
        for target in links(page.read_text(encoding="utf-8")):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
                continue
            file_part, _, anchor = target.partition("#")
            dest = (page.parent / file_part).resolve() if file_part else page
            name = f"{page.relative_to(ROOT) if page.is_relative_to(ROOT) else page}: {target}"
            if not dest.exists():
                errors.append(f"{name}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text(encoding="utf-8")):
                errors.append(f"{name}: no heading with anchor #{anchor}")
    return errors


def doc_pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def test_the_code_cites_pages_and_headings_that_exist():
    assert citations(), "no citation found: the pattern no longer matches the code's"
    errors = citation_errors()
    assert not errors, "\n".join(errors)


def test_every_relative_link_of_the_docs_resolves():
    assert sum(len(links(p.read_text(encoding="utf-8"))) for p in doc_pages()) > 50
    errors = link_errors(doc_pages())
    assert not errors, "\n".join(errors)


def test_the_entry_pages_stay_short():
    assert (DOCS / "ARCHITECTURE.md").stat().st_size <= ARCHITECTURE_MAX_BYTES
    assert (ROOT / "README.md").stat().st_size <= README_MAX_BYTES


@pytest.mark.parametrize(("heading", "anchor"), [
    ("E5: sensitivity (beyond the paper)", "e5-sensitivity-beyond-the-paper"),
    ("Why `mts run` is slower than `mts sim` on two cores", "why-mts-run-is-slower-than-mts-sim-on-two-cores"),
    ("The launcher's line protocol", "the-launchers-line-protocol"),
    ("Nothing beyond 127.0.0.1", "nothing-beyond-127001"),
    ("Container faults (docker compose)", "container-faults-docker-compose"),
])
def test_anchors_follow_githubs_slug_rule(heading, anchor):
    assert slug(heading) == anchor


def test_a_broken_citation_and_a_broken_link_are_caught(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "page.md").write_text("# Page\n\n## Real heading\n\n```\n## Not a heading\n```\n"
                                              "[ok](#real-heading) [bad](#no-such) [gone](missing.md)\n")
    (tmp_path / "common").mkdir()
    (tmp_path / "common" / "mod.py").write_text('"""See docs/page.md, "Real heading"; docs/page.md, "Real"; '
                                                'docs/page.md, "Not a heading"; docs/other.md, "Page"."""\n')
    assert citation_errors(tmp_path) == [
        'common/mod.py:1: docs/page.md has no heading "Real"',
        'common/mod.py:1: docs/page.md has no heading "Not a heading"',
        "common/mod.py:1: docs/other.md does not exist",
    ]
    errors = link_errors([tmp_path / "docs" / "page.md"])
    assert [e.split(": ", 1)[1] for e in errors] == ["#no-such: no heading with anchor #no-such",
                                                     "missing.md: no such file"]
    repeated = "# A\n## Same\n## Same\n"
    assert anchors(repeated) == {"a", "same", "same-1"}
