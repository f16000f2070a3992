"""Every reference a docstring or comment makes to docs/reference/ names a page and a section that exist."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CITATION = re.compile(r"docs/reference/(\w+)\.md(?: ?§(\d+)(?:[-/]§?(\d+))?)?")
SPEC_NAMES = re.compile(r"(?<![/\w.])(formats|datasets|com|oracles|model_training|simulator|metrics)\.md\b")


def _sources() -> list[Path]:
    return sorted([*REPO.glob("vnla_tools/**/*.py"), REPO / "cli.py", *REPO.glob("benchmarks/*.py")])


def test_every_citation_resolves() -> None:
    missing = []
    count = 0
    for path in _sources():
        for match in CITATION.finditer(path.read_text(encoding="utf-8")):
            count += 1
            page = REPO / "docs" / "reference" / f"{match.group(1)}.md"
            if not page.is_file():
                missing.append(f"{path.name}: {match.group(0)} (no page)")
                continue
            headings = set(re.findall(r"^## §(\d+)", page.read_text(encoding="utf-8"), flags=re.M))
            for section in (match.group(2), match.group(3)):
                if section is not None and section not in headings:
                    missing.append(f"{path.name}: {match.group(0)} (no §{section})")
    assert count > 50 and missing == []


def test_no_citation_of_a_page_outside_the_repository() -> None:
    bare = [f"{p.name}: {m.group(0)}" for p in _sources() for m in SPEC_NAMES.finditer(p.read_text(encoding="utf-8"))]
    assert bare == []
