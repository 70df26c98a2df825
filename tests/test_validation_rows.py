"""Issue 17 (4): every row of the README's Validation table is proved by a named test.

Each row has an id (V1, V2, ...); the tests that assert it carry the comment
``# Validation Vn (README)`` right above their ``def`` (or its decorators). This test fails
when a row has no test, when a tag names a row that does not exist, when an id is used twice,
or when a tag does not stand above a test function.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TAG = re.compile(r"^# Validation ((?:V\d+, )*V\d+) \(README\)$")


def _readme_rows() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Validation\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| (V\d+) \|", section, flags=re.M)


def _tags() -> dict[str, list[str]]:
    """Row id -> the tests (file::function) tagged with it."""
    found: dict[str, list[str]] = {}
    for path in sorted((ROOT / "tests").glob("test_*.py")):
        lines = path.read_text().splitlines()
        for k, line in enumerate(lines):
            m = TAG.match(line)
            if not m:
                assert not line.startswith("# Validation"), f"{path.name}:{k + 1}: malformed tag"
                continue
            j = k + 1
            # the decorators of the test, then its def
            while j < len(lines) and not lines[j].startswith("def "):
                assert lines[j].startswith(("@", " ", ")")), \
                    f"{path.name}:{k + 1}: the tag is not above a test"
                j += 1
            fn = re.match(r"def (test_\w+)\(", lines[j]) if j < len(lines) else None
            assert fn, f"{path.name}:{k + 1}: the tag is not above a test function"
            for row in m.group(1).split(", "):
                found.setdefault(row, []).append(f"{path.name}::{fn.group(1)}")
    return found


def test_every_validation_row_has_a_tagged_test() -> None:
    rows = _readme_rows()
    assert len(rows) > 50, "the README's Validation table was not found"
    twice = sorted({r for r in rows if rows.count(r) > 1})
    assert not twice, f"ids used twice: {twice}"
    tags = _tags()
    untested = [r for r in rows if r not in tags]
    assert not untested, f"README Validation rows without a tagged test: {untested}"
    unknown = sorted(set(tags) - set(rows))
    assert not unknown, f"tags naming no README row: {unknown}"
