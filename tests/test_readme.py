"""The README and the pages of docs/ say what the code does: every console command they show
runs, the README's test command is the one CI runs, the closed-loop section of
docs/results-summary.md is what ``examples/results.py --snippet`` prints from the committed numbers
(and the README's summary quotes it), their Python blocks run as written, and their measured figures
are the benchmark and campaign outputs.

Console commands run in a scratch folder holding links to the repository's ``banks/`` and
``examples/``, through ``python -m bankc`` (the same CLI as the ``bankc`` script).
"""

from __future__ import annotations

import math
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
TEXT = (ROOT / "README.md").read_text(encoding="utf-8")
#: The README and every page of docs/, in order: the console and Python blocks may stand on any.
PAGES = {p.relative_to(ROOT).as_posix(): p.read_text(encoding="utf-8")
         for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]}
RESULTS_SUMMARY = (ROOT / "docs" / "results-summary.md").read_text(encoding="utf-8")
SNIPPET_START = "<!-- the section below is printed by"
SNIPPET_END = "<!-- end of results.py --snippet -->"


def blocks(lang: str) -> list[str]:
    """The fenced blocks of one language on every page, in order."""
    return [b for text in PAGES.values() for b in re.findall(rf"^```{lang}\n(.*?)^```", text, re.S | re.M)]


def console_blocks() -> list[list[str]]:
    """The commands of each console block, in order."""
    return [[line[2:] for line in b.splitlines() if line.startswith("$ ")] for b in blocks("console")]


def console_commands() -> list[str]:
    return [c for b in console_blocks() for c in b]


def python_block(first_line: str) -> str:
    found = [b for b in blocks("python") if b.startswith(first_line)]
    assert len(found) == 1, f"one python block starting {first_line!r}, found {len(found)}"
    return found[0]


def scratch(tmp_path: Path) -> Path:
    for name in ("banks", "examples"):
        (tmp_path / name).symlink_to(ROOT / name, target_is_directory=True)
    return tmp_path


def test_the_readme_shows_commands():
    cmds = console_commands()
    assert len(cmds) >= 9 and all(c.split()[0] == "bankc" for c in cmds), cmds


def _expectations(command: str, d: Path) -> list[str]:
    """What a command's output must show beyond exit 0 (from the README's own words)."""
    args = shlex.split(command)[1:]
    problems = []
    if "-o" in args:
        out = d / args[args.index("-o") + 1]
        if not out.exists():
            problems.append(f"{out.name} was not written")
        elif out.is_dir():
            prefix = args[args.index("--prefix") + 1]
            for f in (f"{prefix}.h", f"{prefix}.c", f"{prefix}_data.c", "example.c", "Makefile"):
                if not (out / f).is_file():
                    problems.append(f"{out.name}/{f} missing")
    if "--plot" in args and not list((d / args[args.index("--plot") + 1]).glob("*.png")):
        problems.append("no figure written")
    if args[0] == "keygen" and not (d / f"{args[1]}.pub").is_file():
        problems.append("no public key written")
    return problems


def _same_cover_as_committed(command: str, d: Path) -> None:
    """A build of examples/tuned.toml (the quick start's uses the Hamiltonian solver) keeps the
    controllers of the committed SDP build, banks/tuned.h5."""
    from bankc.runtime import load_bank

    args = shlex.split(command)
    built, committed = load_bank(d / args[args.index("-o") + 1]), load_bank(ROOT / "banks" / "tuned.h5")
    assert np.array_equal(built.representatives, committed.representatives)
    assert np.array_equal(built.assignment, committed.assignment)


@pytest.mark.parametrize("block", console_blocks(), ids=lambda b: b[0][:40])
def test_console_block_runs(block, tmp_path):
    """Every command of the block, in order, in a fresh folder: exit 0, no traceback, the
    files it names written."""
    d = scratch(tmp_path)
    for command in block:
        args = shlex.split(command)
        r = subprocess.run([sys.executable, "-m", "bankc", *args[1:]], cwd=d, capture_output=True,
                           text=True, timeout=900)
        assert r.returncode == 0, f"{command}: exit {r.returncode}\n{r.stderr[-3000:]}"
        assert "Traceback" not in r.stderr, r.stderr[-3000:]
        assert not _expectations(command, d), _expectations(command, d)
        if args[1] == "build" and "examples/tuned.toml" in args:
            _same_cover_as_committed(command, d)


def test_the_test_command_is_the_one_ci_runs():
    """The command under "Install with the test extras" is a line of .ci/run, and so is the
    slow set the README names."""
    after = TEXT.split("Install with the test extras", 1)[1]
    command = next(line.strip() for line in after.splitlines() if line.startswith("    "))
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert command in ci, command
    assert command.endswith('python -m pytest -m "not slow"')
    assert "python -m pytest -m slow" in ci and "`python -m pytest -m slow`" in TEXT


def test_the_main_job_command_builds_the_embedded_config():
    """The set-up's first command is `pip install . && bankc build ...` with no config: the
    embedded paper config (the same file as examples/paper.toml)."""
    after = TEXT.split("Build the paper's bank", 1)[1]
    command = next(line.strip() for line in after.splitlines() if line.startswith("    "))
    assert command.startswith("pip install . && bankc build -o ")
    embedded = (ROOT / "bankc" / "data" / "paper.toml").read_text()
    assert embedded == (ROOT / "examples" / "paper.toml").read_text()


def _snippet_now(tmp_path) -> str:
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "results.py"), "--load",
                        str(ROOT / "benchmarks" / "results" / "closed_loop.json"), "--snippet",
                        "--out", str(tmp_path / "results.md")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout.strip()


def _relative_to_docs(markdown: str) -> str:
    """The snippet's links (written from the repository root) as seen from docs/: `docs/X` is `X`,
    any other relative path `../path`."""
    def move(m):
        target = m.group(1)
        if target.startswith(("http:", "https:", "#")):
            return m.group(0)
        return "](" + (target[len("docs/"):] if target.startswith("docs/") else "../" + target) + ")"
    return re.sub(r"\]\(([^)\s]+)\)", move, markdown)


def test_closed_loop_section_is_the_generated_one(tmp_path):
    section = RESULTS_SUMMARY.split(SNIPPET_START, 1)[1].split("-->", 1)[1].split(SNIPPET_END, 1)[0]
    assert section.strip() == _relative_to_docs(_snippet_now(tmp_path))


def test_the_summary_quotes_the_measured_numbers(tmp_path):
    """Every number of the summary's closed-loop bullet appears in the generated section."""
    summary = TEXT.split("\n## What to expect\n", 1)[1].split("\n## ", 1)[0]
    bullet = next(b for b in summary.split("\n* ") if "banks/flight.h5" in b and "scenario 1" in b)
    snippet = _snippet_now(tmp_path)
    numbers = re.findall(r"(?<![\w.])\d+(?:\.\d+)?(?= ?(?:deg|m\b|%|x\b| vs))", bullet)
    assert len(numbers) >= 6, bullet
    missing = [n for n in numbers if not re.search(rf"(?<![\d.]){re.escape(n)}(?![\d])", snippet)]
    assert not missing, (missing, bullet)


def test_the_flight_loop_runs_as_written(tmp_path, monkeypatch):
    """The README's flight loop (its quick start), with stand-ins for the estimator, the position controller and
    the motors: every torque finite and inside the rotor polytope at the commanded thrust."""
    from bankc.runtime import load_bank

    code = python_block("from bankc.runtime import MMPC, Status, load_bank")
    (tmp_path / "bank.h5").symlink_to(ROOT / "banks" / "flight.h5")
    monkeypatch.chdir(tmp_path)
    bank = load_bank(ROOT / "banks" / "flight.h5")
    rotors, rng = bank.rotors, np.random.default_rng(3)
    applied = []

    class Loop:
        n = 0

        def __bool__(self):
            self.n += 1
            return self.n <= 200

    class Stub:
        def state(self):
            return np.concatenate([rng.uniform(-0.8, 0.8, 3), rng.normal(0, 1, 3)])

        def attitude(self):
            return rng.uniform(-0.8, 0.8, 3)

        def thrust(self):
            return float(rng.uniform(0.5, 1.8) * bank.hover_thrust)

        def apply(self, thrust, u):
            applied.append((thrust, np.array(u)))

        def warning(self, *args):
            pass

    stub = Stub()
    ns = {"flying": Loop(), "estimator": stub, "position_controller": stub, "motors": stub,
          "log": stub, "wait_for_next_tick": lambda: None}
    exec(compile(code, "README flight loop", "exec"), ns)
    assert len(applied) == 200
    for thrust, u in applied:
        assert np.all(np.isfinite(u)) and rotors.contains(thrust, u), (thrust, u)


def test_the_gap_example_prints_what_it_says():
    """The nu-gap of 1/s^2 and 1/s: docs/python-api.md's 1/sqrt(2) at 1 rad/s, against the pointwise
    chordal distance on a frequency grid (both plants' winding numbers agree, so the nu-gap is
    its supremum)."""
    ns = {}
    exec(compile(python_block("import control"), "docs/python-api.md gap example", "exec"), ns)
    w = np.logspace(-3, 3, 20001)
    s = 1j * w
    p1, p2 = 1 / s**2, 1 / s
    kappa = np.abs(p1 - p2) / np.sqrt((1 + np.abs(p1) ** 2) * (1 + np.abs(p2) ** 2))
    assert ns["nugap"](ns["P1"], ns["P2"]) == pytest.approx(kappa.max(), abs=1e-6)
    assert kappa.max() == pytest.approx(1 / math.sqrt(2), abs=1e-8)
    assert ns["info"].value == pytest.approx(1 / math.sqrt(2), abs=1e-6)
    assert ns["info"].peak_frequency == pytest.approx(w[kappa.argmax()], rel=1e-3)
    assert "0.70710678 = 1/sqrt(2)" in python_block("import control")


@pytest.mark.slow
def test_the_python_api_block_runs(tmp_path, monkeypatch, capsys):
    """The Python API block of docs/python-api.md as written (two SDP-free-of-caps builds), in a
    scratch folder; its long calls say how far they are (progress lines on stderr)."""
    (tmp_path / "examples").symlink_to(ROOT / "examples", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(python_block("import bankc\n"), "docs/python-api.md Python API", "exec"), ns)
    assert ns["path"].is_file() and (tmp_path / "robust.h5").is_file()
    assert ns["gaps"].matrix.shape == (100, 100)
    assert len(ns["red"].representatives) == 19
    assert float(np.max(ns["res"].reduction.worst_case_gap)) < 0.2
    assert capsys.readouterr().err.count("4950/4950") >= 2  # bankc.build and compute_gap_matrix


# ---- measured figures come from the benchmark and campaign outputs ------------------------

RESULTS = ROOT / "benchmarks" / "results"


def _page(name: str) -> str:
    return PAGES[f"docs/{name}"]


def test_every_output_block_of_the_benchmarks_page_is_a_results_file_s():
    """The code blocks and tables of docs/benchmarks.md are pasted benchmark outputs: each
    one's lines stand, in order and contiguous, in a file of benchmarks/results/."""
    section = _page("benchmarks.md")
    pieces = re.findall(r"```\n(.*?)```", section, flags=re.S)
    pieces += ["\n".join(t) for t in _tables(section)]
    outputs = {p.name: p.read_text(encoding="utf-8") for p in RESULTS.glob("*.txt")}
    assert len(pieces) >= 6
    for piece in pieces:
        lines = [ln.rstrip() for ln in piece.strip("\n").splitlines()]
        found = [name for name, text in outputs.items()
                 if "\n".join(lines) in "\n".join(ln.rstrip() for ln in text.splitlines())]
        assert found, f"docs/benchmarks.md block not in benchmarks/results: {lines[0]!r}"


def _tables(section: str) -> list[list[str]]:
    tables, cur = [], []
    for ln in section.splitlines() + [""]:
        if ln.startswith("|"):
            cur.append(ln.rstrip())
        elif cur:
            tables.append(cur)
            cur = []
    return tables


#: Numbers in the reliability table that are tolerances or targets, not counts.
STATED_BOUNDS = {"1e-9", "2", "500"}


def test_every_count_of_the_reliability_table_is_in_its_campaign_output():
    """Each campaign row's 'tried' and 'handled' figures appear in the output file of the
    campaign its command runs (benchmarks/results/reliability-NAME.txt), so none is typed."""
    rows = [r for t in _tables(_page("reliability.md")) for r in t if "tests.stress." in r]
    assert len(rows) >= 10
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        name = re.search(r"tests\.stress\.(\w+)", cells[1]).group(1).replace("_", "-")
        path = next(p for p in (RESULTS / f"reliability-{name}.txt", RESULTS / f"{name}.txt") if p.exists())
        text = re.sub(r"e-0(\d)", r"e-\1", path.read_text(encoding="utf-8").replace(",", ""))  # 2.03e-09
        numbers = re.findall(r"\d[\d,]*(?:\.\d+)?(?:e-?\d+)?", " ".join(cells[2:4]))
        missing = [n for n in numbers if n.replace(",", "") not in text and n not in STATED_BOUNDS]
        assert not missing, f"{path.name}: docs/reliability.md states {missing} which the output does not hold"


@pytest.mark.slow  # the margins of two banks on the build's fine grid: ~15 s
@pytest.mark.parametrize("name", ["flight", "flight-m4"])
def test_the_stability_margins_quoted_are_the_banks(name):
    """The README's margins sentence, recomputed from the committed bank (bank_margins on the
    grid `bankc build` and `inspect --margins` use)."""
    from bankc.compile.margins import REFINE, bank_margins
    from bankc.runtime import load_bank

    w = bank_margins(load_bank(ROOT / "banks" / f"{name}.h5"), REFINE).worst
    m, d = w["mimo"], w["delay"]
    flat = " ".join(TEXT.split())
    para = flat.split("**Stability margins**", 1)[1].split("**", 1)[0]
    sentence = para.split(f"`banks/{name}.h5`", 1)[1][:120]
    assert f"{m['disk']:.3f}" in sentence and f"{m['gain_db']:.2f} dB, {m['phase_deg']:.1f} deg" in sentence
    assert f"{d['seconds'] * 1e3:.2f} ms ({d['samples']:.2f} samples)" in sentence


def test_the_runtime_readme_steps_with_the_thrust_and_its_example_flies(tmp_path):
    """runtime/README.md's example passes the collective thrust (the torque limits depend on
    it), and runs as written on a committed bank with a state, a reference and a thrust."""
    from bankc.runtime import load_bank

    text = (ROOT / "runtime" / "README.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(.*?)```", text, flags=re.S).group(1)
    assert "ctl.step(x, x_ref, thrust)" in code
    bank = load_bank(ROOT / "banks" / "flight.h5")
    (tmp_path / "bank.h5").write_bytes((ROOT / "banks" / "flight.h5").read_bytes())
    ns = {"x": np.radians([10.0, -5.0, 0.0, 0.0, 0.0, 0.0]), "x_ref": np.zeros(3),
          "thrust": 1.2 * bank.hover_thrust}
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        exec(compile(code, "runtime/README.md", "exec"), ns)
    finally:
        os.chdir(cwd)
    assert np.all(np.isfinite(ns["res"].u)) and ns["res"].status.name == "OK"
