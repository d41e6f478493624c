"""The README is a front page and the pages of docs/ hold together: the README fits a first read,
every relative link of the README and of docs/*.md leads to a file that exists (and, with an
anchor, to a heading of that page), and no page tells the history of how the project was made."""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: Longest front page, in lines.
README_MAX_LINES = 200

#: The scripts that write generated pages (docs/study.md, docs/results.md, the results summary):
#: what they print must not name project history either, or the next render brings it back.
PAGE_GENERATORS = ["examples/study.py", "examples/study_rules.py", "examples/study_page.py",
                   "examples/results.py", "examples/results_page.py"]

#: Words that tell how the project was made rather than what it does.
HISTORY = [
    re.compile(r"\bsessions?\b", re.I),
    re.compile(r"\bissues?\s*#?\d+", re.I),
    re.compile(r"\bissue's\b", re.I),
    re.compile(r"\b(?:development|review|work)\s+rounds?\b", re.I),
    re.compile(r"\brounds?\s+\d+\b", re.I),
]

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def _name(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def _prose(text: str) -> str:
    """The page without its fenced blocks and inline code (links inside code are not links)."""
    return re.sub(r"`[^`\n]*`", "", FENCE.sub("", text))


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, markup and punctuation dropped, spaces to
    hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link keeps its text
    text = unicodedata.normalize("NFKC", text).strip().lower()
    text = "".join(c for c in text if c.isalnum() or c in " -_")
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a Markdown page (GitHub numbers repeated ones -1, -2, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for line in FENCE.sub("", path.read_text(encoding="utf-8")).splitlines():
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        a = github_anchor(m.group(1))
        n = seen.get(a, 0)
        seen[a] = n + 1
        out.add(a if n == 0 else f"{a}-{n}")
    return out


def test_github_anchor_follows_github():
    assert github_anchor("Set-up: the two commands") == "set-up-the-two-commands"
    assert github_anchor("The paper's weights, read literally") == "the-papers-weights-read-literally"
    assert github_anchor("`bankc keygen`, `sign`, `verify`") == "bankc-keygen-sign-verify"


def test_the_readme_is_a_front_page():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"
    text = "\n".join(lines)
    assert "## Contents" in text and "docs/index.md" in text


def test_the_index_lists_every_page():
    index = (ROOT / "docs" / "index.md").read_text(encoding="utf-8")
    linked = {Path(t).name for t in LINK.findall(index)}
    pages = {p.name for p in (ROOT / "docs").glob("*.md")} - {"index.md"}
    assert pages <= linked, sorted(pages - linked)


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_every_relative_link_resolves(page):
    """Each relative link names an existing file or folder; an anchor, a heading of its page."""
    broken = []
    for target in LINK.findall(_prose(page.read_text(encoding="utf-8"))):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {_name(dest)}")
    assert not broken, broken


def _history(page: Path) -> list[str]:
    text = page.read_text(encoding="utf-8")
    return [f"{_name(page)}:{n}: {m.group(0)!r}" for n, line in enumerate(text.splitlines(), 1)
            for rx in HISTORY for m in rx.finditer(line)]


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_no_page_tells_project_history(page):
    found = _history(page)
    assert not found, found


@pytest.mark.parametrize("script", [ROOT / n for n in PAGE_GENERATORS], ids=_name)
def test_page_generators_write_no_project_history(script):
    found = _history(script)
    assert not found, found


def test_the_c_export_page_shows_the_mcu_benchmark_s_committed_output():
    """The MCU table of docs/c-export.md is benchmarks/results/bench_mcu.txt, pasted whole; the
    page's figures of the recommended banks are read from it."""
    page = (ROOT / "docs" / "c-export.md").read_text(encoding="utf-8")
    out = (ROOT / "benchmarks" / "results" / "bench_mcu.txt").read_text(encoding="utf-8").strip()
    assert f"```\n{out}\n```" in page
    rows = {tuple(ln.split()[:2]): ln.split() for ln in out.splitlines() if ln.startswith("flight")}
    m7, m4 = rows[("flight", "m7")], rows[("flight-m4", "m4")]
    assert f"{round(float(m7[2]))} KiB of flash, {round(float(m7[3]))} KiB of RAM" in page
    assert f"{round(float(m4[2]))} KiB of\n  flash, {round(float(m4[3]))} KiB of RAM" in page
    assert "all targets met" in " ".join(m7) and "all targets met" in " ".join(m4)


def test_the_readme_quotes_the_mcu_benchmark_s_numbers():
    """The README's flight-computer bullet: its instruction counts stand in
    benchmarks/results/bench_mcu.txt and its KiB are that file's, rounded."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    bullet = next(b for b in readme.split("\n* ") if b.startswith("on a flight computer"))
    out = (ROOT / "benchmarks" / "results" / "bench_mcu.txt").read_text(encoding="utf-8")
    counts = re.findall(r"\d{1,3}(?:,\d{3})+", bullet)
    assert len(counts) >= 2 and all(c in out for c in counts), counts
    rows = {tuple(ln.split()[:2]): ln.split() for ln in out.splitlines() if ln.startswith("flight")}
    m7, m4 = rows[("flight", "m7")], rows[("flight-m4", "m4")]
    kib = [int(k) for k in re.findall(r"(\d+) KiB", bullet)]  # M7 flash, RAM; M4F flash, RAM
    assert len(kib) == 4, kib
    assert kib[:2] == [round(float(m7[2])), round(float(m7[3]))], (kib, m7[2:4])
    assert kib[-2:] == [round(float(m4[2])), round(float(m4[3]))], (kib, m4[2:4])
