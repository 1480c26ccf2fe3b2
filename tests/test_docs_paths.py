"""The repository stands alone: no text in it points outside it, and every relative link in the
Markdown pages names a file that exists."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("README.md", "docs", "src", "tests", "bench", "examples", "Makefile", "pyproject.toml")
SUFFIXES = {".md", ".py", ".toml", ".txt", ".cfg", ".ini", ""}
# spelled in pieces so that this file does not match itself
OUTSIDE = [re.compile(p) for p in (
    r"\.\./" + "shared", r"/wo" + r"rk/(shared|wt|main|team)", "ARCHITECTURE" + r"\.md",
    "STYLE" + r"\.md",
    # an absolute path on the author's machine (a temporary folder, a home, a checkout)
    r"(^|[\s`'\"(=])/" + r"(tmp|home|work|root|Users|mnt)/",
)]
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)\s]*)?\)")


def _files():
    for name in SCANNED:
        path = ROOT / name
        found = [path] if path.is_file() else sorted(path.rglob("*"))
        for f in found:
            if f.is_file() and f.suffix in SUFFIXES and "__pycache__" not in f.parts:
                yield f


def test_no_text_points_outside_the_repository():
    hits = []
    for f in _files():
        for i, line in enumerate(f.read_text(encoding="utf-8", errors="replace").splitlines()):
            if any(p.search(line) for p in OUTSIDE):
                hits.append(f"{f.relative_to(ROOT)}:{i + 1}: {line.strip()}")
    assert not hits, "\n".join(hits)


@pytest.mark.parametrize(
    "page", sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md"),
                    *(ROOT / "tests").rglob("*.md")]), ids=lambda p: p.name
)
def test_relative_links_name_existing_files(page):
    missing = []
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
            continue
        path = (page.parent / target).resolve()
        if not path.exists() or not path.is_relative_to(ROOT):  # in the repository, and there
            missing.append(target)
    assert not missing, f"{page.name} links to missing {missing}"


def test_the_outside_patterns_match_what_they_must():
    # the scan is only as good as its patterns: each one catches its kind of reference
    samples = ["see ../" "shared/design", "/wo" "rk/shared/paper", "ARCHITECTURE" ".md",
               "the STYLE" ".md rules", "--out /" "tmp/m"]
    for sample, pattern in zip(samples, OUTSIDE, strict=True):
        assert pattern.search(sample), (sample, pattern)
    assert not any(p.search("docs/architecture.md") for p in OUTSIDE)
