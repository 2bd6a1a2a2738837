"""The project speaks of itself by dates, versions, commits and commands: no line of the
code, the tests or the docs names a working session or a numbered issue by its number.

The pattern is built from pieces so that this file does not match it.
"""

from __future__ import annotations

import re
from pathlib import Path

from conftest import REPO

#: Where the project's own text lives (what a reader of the repository reads).
SCANNED = ("runtime", "training", "export", "tests", "docs", "benchmarks", "clients", "README.md")

#: Files another rewrite owns right now (2026-12-21); their lines are left to it. Empty this
#: set as each one is rewritten; the test then holds them too.
PENDING: set[str] = set()

_SESSION, _ISSUE = "sess" + "ion", "iss" + "ue"
#: "<word> 8", "<word>-8", "<word>8", "<word> #8" (any case).
SELF_REFERENCE = re.compile(rf"{_SESSION}[ -]?[0-9]|{_ISSUE} #?[0-9]", re.IGNORECASE)


def _text_files() -> list[Path]:
    files: list[Path] = []
    for name in SCANNED:
        p = REPO / name
        files += [p] if p.is_file() else sorted(f for f in p.rglob("*") if f.is_file() and "__pycache__" not in f.parts
                                                and "node_modules" not in f.parts)   # npm's, not ours
    return files


def self_references(text: str) -> list[tuple[int, str]]:
    """(line number, line) of every line of ``text`` that matches :data:`SELF_REFERENCE`."""
    return [(i, line) for i, line in enumerate(text.splitlines(), 1) if SELF_REFERENCE.search(line)]


def test_the_pattern_finds_each_spelling_and_passes_the_words_alone():
    for s in (f"the {_SESSION} 8 graph", f"{_SESSION.title()}-11 run", f"{_ISSUE.upper()} 15", f"{_ISSUE} #3",
              f"({_SESSION}8)"):
        assert self_references(s) == [(1, s)], s
    for s in (f"every {_SESSION} of the runtime", f"the {_ISSUE} is the bake", "SessionOptions", "2026-12-17",
              f"an {_ISSUE}: 3 more"):
        assert not self_references(s), s


def test_no_line_names_a_session_or_an_issue_by_number():
    files = _text_files()
    rel = {f: f.relative_to(REPO).as_posix() for f in files}
    assert {"README.md", "docs/architecture.md", "tests/test_self_reference.py"} <= set(rel.values())
    assert not PENDING - set(rel.values()), "a PENDING file no longer exists: drop it from the set"
    found = []
    for f in files:
        if rel[f] in PENDING:
            continue
        data = f.read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary (images, arrays, graphs)
        text = data.decode("utf-8", errors="replace")
        found += [f"{rel[f]}:{i}: {line.strip()[:100]}" for i, line in self_references(text)]
    assert not found, ("name the date, version, commit or command instead of the working session or issue:\n"
                       + "\n".join(found))
