"""The conventions every bankc command shares (bankc/cli/_app.py): --version, -h, python -m
bankc, shell completion, --verbose/--quiet logging, Ctrl-C, help text that reflows, and the
small printing rules (Status by name, '-' for a missing value, advice that works anywhere)."""

from __future__ import annotations

import inspect
import os
import pty
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer.main
from typer.testing import CliRunner

import bankc
from bankc import format as fmt
from bankc.cli import app
from bankc.errors import Status

from helpers.configs import default_config, dump_toml, with_overrides

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = sorted(typer.main.get_command(app).commands)
# 3 x 2 grid, Hamiltonian solver: 15 pairs, a build of a second or two
TINY = dump_toml(with_overrides(default_config(), {
    "envelope.roll_count": 3, "envelope.pitch_count": 2, "gap.solver": "hamiltonian"}))

runner = CliRunner()


def _env(**extra):
    return {**os.environ, "PYTHONPATH": str(ROOT), **extra}


def test_the_commands_are_the_documented_ones():
    assert COMMANDS == ["build", "diff", "export", "inspect", "keygen", "sign", "simulate", "verify"]


@pytest.mark.parametrize("flag", ["--version", "-V"])
def test_version_names_the_package_and_the_bank_format(flag):
    res = runner.invoke(app, [flag])
    assert res.exit_code == 0
    assert res.stdout == f"bankc {bankc.__version__} (bank format {fmt.FORMAT_NAME} {fmt.FORMAT_VERSION})\n"


@pytest.mark.parametrize("command", [[]] + [[c] for c in COMMANDS])
def test_dash_h_is_help_everywhere(command):
    short, long = runner.invoke(app, command + ["-h"]), runner.invoke(app, command + ["--help"])
    assert short.exit_code == long.exit_code == 0
    assert short.stdout == long.stdout and "Usage:" in short.stdout


def test_python_dash_m_bankc_is_the_cli():
    out = subprocess.run([sys.executable, "-m", "bankc", "-V"], capture_output=True, text=True,
                         env=_env(), cwd=ROOT, check=True)
    assert out.stdout == f"bankc {bankc.__version__} (bank format {fmt.FORMAT_NAME} {fmt.FORMAT_VERSION})\n"


# ---- shell completion: typer's, enabled ----------------------------------------------------

def _complete(words: str, cword: int) -> list[str]:
    env = {"_BANKC_COMPLETE": "complete_bash", "COMP_WORDS": words, "COMP_CWORD": str(cword)}
    res = runner.invoke(app, [], prog_name="bankc", env=env)
    assert res.exit_code == 0, res.output
    return res.stdout.split()


def test_completion_completes_commands_and_options():
    assert _complete("bankc bu", 1) == ["build"]
    assert _complete("bankc build --so", 2) == ["--solver"]
    assert set(_complete("bankc ", 1)) == set(COMMANDS)


def test_show_completion_prints_a_script_calling_the_protocol_tested_above(monkeypatch):
    # typer detects the shell from the process tree (shellingham), which fails under a CI job
    # without a login shell; its documented switch makes --show-completion take the shell
    monkeypatch.setenv("_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION", "1")
    res = runner.invoke(app, ["--show-completion", "bash"], prog_name="bankc")
    assert res.exit_code == 0, (res.output, res.exception)
    assert "_BANKC_COMPLETE=complete_bash" in res.stdout and "complete " in res.stdout


# ---- logging: default INFO, -q WARNING, -v DEBUG ------------------------------------------

def _build(tmp_path, *app_options):
    args = ["build", str(_tiny_config(tmp_path)), "-o", str(tmp_path / "b.h5"), "-j", "1"]
    return runner.invoke(app, [*app_options, *args])


def _tiny_config(tmp_path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def test_default_logs_stage_lines_quiet_drops_them_verbose_adds_debug(tmp_path):
    default, quiet, verbose = (_build(tmp_path, *opts) for opts in ([], ["-q"], ["-v"]))
    for res in (default, quiet, verbose):
        assert res.exit_code == 0, res.output
        assert "bank summary" in res.stdout  # the table is the command's output, not a log
    assert "envelope: 6 operating points" in default.stderr and "debug:" not in default.stderr
    assert quiet.stderr == ""  # no stage lines, no progress
    assert "envelope: 6 operating points" in verbose.stderr
    assert f"debug: bankc {bankc.__version__}" in verbose.stderr


def test_verbose_and_quiet_together_is_a_usage_error():
    res = runner.invoke(app, ["-v", "-q", "inspect", "banks/tuned.h5"])
    assert res.exit_code == 2 and "not both" in res.output


def test_the_library_prints_nothing_unless_asked(tmp_path, capfd):
    from bankc.compile.pipeline import build_bank

    build_bank(TINY, tmp_path / "b.h5")
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_a_command_leaves_the_logging_setup_as_it_found_it(tmp_path):
    import logging

    logger = logging.getLogger("bankc")
    before = (logger.level, list(logger.handlers))
    assert _build(tmp_path, "-v").exit_code == 0
    assert (logger.level, list(logger.handlers)) == before


# ---- Ctrl-C ---------------------------------------------------------------------------------

def _read_until(fd, needle: bytes, deadline: float, buf: bytes = b"") -> bytes:
    while needle not in buf and time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.5)
        if ready:
            try:
                chunk = os.read(fd, 4096)
            except OSError:  # EIO: the child closed the terminal
                break
            if not chunk:
                break
            buf += chunk
    return buf


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="POSIX process groups")
def test_ctrl_c_during_a_build_ends_the_progress_line_and_exits_130(tmp_path):
    """A real Ctrl-C: SIGINT to the whole process group (parent and gap workers) while the
    progress line is open on a terminal (a pty, so the line is redrawn with \\r)."""
    master, slave = pty.openpty()
    out = tmp_path / "paper.h5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "bankc", "build", "-o", str(out), "--jobs", "2", "--solver", "hamiltonian"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave, env=_env(), cwd=tmp_path,
        start_new_session=True)
    os.close(slave)
    try:
        buf = _read_until(master, b"pairs (hamiltonian) [", time.monotonic() + 120)
        assert b"pairs (hamiltonian) [" in buf, buf.decode(errors="replace")
        time.sleep(0.5)  # let a redraw leave the line open (it ends in \r)
        os.killpg(proc.pid, signal.SIGINT)
        buf = _read_until(master, b"\x00never", time.monotonic() + 60, buf)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        os.close(master)
    text = buf.decode().replace("\r\n", "\n")
    assert rc == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text and "Aborted" not in text
    lines = text.split("\n")
    assert lines[-1] == "" and lines[-2] == "bankc: interrupted", text  # one line of its own
    assert "pairs (hamiltonian) [" in lines[-3] and lines[-3].strip(), text  # the ended progress line
    with proc.stdout:
        assert proc.stdout.read() == b""  # no table
    assert list(tmp_path.iterdir()) == []  # nothing written


# ---- a closed pipe is not an error ----------------------------------------------------------

def _into_closed_pipe(args, *, stderr_too=False, cwd=ROOT):
    """Run ``python -m bankc ARGS`` with stdout (and with ``stderr_too`` stderr) a pipe whose
    reader has gone before the first byte (``bankc ... | true``; ``| head -1`` closes it after
    the first line, the same once bankc writes more than the pipe holds)."""
    r, w = os.pipe()
    os.close(r)
    err = w if stderr_too else subprocess.PIPE
    try:
        proc = subprocess.run([sys.executable, "-m", "bankc", *map(str, args)], stdout=w, stderr=err,
                              stdin=subprocess.DEVNULL, env=_env(), cwd=cwd, timeout=600)
    finally:
        os.close(w)
    return proc.returncode, (proc.stderr or b"").decode()


@pytest.mark.parametrize("args", [["inspect", "banks/paper.h5"], ["inspect", "banks/paper.h5", "--json"],
                                  ["inspect", "banks/tuned.h5", "--validate"], ["--version"], ["build", "--help"],
                                  ["diff", "banks/tuned.h5", "banks/tuned-odd.h5"]])
def test_output_into_a_closed_pipe_ends_quietly_with_exit_0(args):
    rc, err = _into_closed_pipe(args)
    assert rc == 0 and err == "", err


def test_a_closed_pipe_does_not_hide_a_failure():
    rc, err = _into_closed_pipe(["inspect", "no-such-bank.h5"])
    assert rc == 2 and err.startswith("error:") and "Traceback" not in err, err


def test_a_build_into_closed_pipes_still_writes_its_bank(tmp_path):
    """Progress and stage lines to a closed stderr, the table to a closed stdout: the build is
    not cut short; the bank is written and verifies."""
    from bankc.runtime import load_bank

    (tmp_path / "tiny.toml").write_text(TINY)
    rc, _ = _into_closed_pipe(["build", tmp_path / "tiny.toml", "-o", tmp_path / "b.h5", "--jobs", "1"],
                              stderr_too=True, cwd=tmp_path)
    assert rc == 0
    assert load_bank(tmp_path / "b.h5").content_digest


# ---- help text: paragraphs reflow, nothing is cut mid-sentence ----------------------------

def _norm(text: str) -> str:
    return " ".join(text.split())


def _help_lines(command: list[str]) -> list[str]:
    res = runner.invoke(app, command + ["--help"], env={"COLUMNS": "1000", "TERMINAL_WIDTH": "1000"})
    assert res.exit_code == 0
    return [_norm(ln.replace("│", " ")) for ln in res.stdout.splitlines()]


@pytest.mark.parametrize("command", [[]] + [[c] for c in COMMANDS])
def test_help_paragraphs_and_option_help_reflow(command):
    """On a terminal wide enough for everything, each docstring paragraph and each option's
    help is one line: the renderer joins the source lines, so on a narrow terminal it breaks
    only where the width forces it (rich mode "rich" keeps the docstrings' line breaks)."""
    click_cmd = typer.main.get_command(app)
    if command:
        click_cmd = click_cmd.commands[command[0]]
    lines = _help_lines(command)
    texts = [p for p in inspect.cleandoc(click_cmd.help or "").split("\n\n") if p.strip()]
    texts += [p.help for p in click_cmd.params if getattr(p, "help", None)]
    assert texts
    for text in texts:
        assert any(_norm(text) in ln for ln in lines), f"{text!r} is broken across lines"


def test_help_wraps_within_a_narrow_terminal():
    res = runner.invoke(app, ["simulate", "--help"], env={"COLUMNS": "60", "TERMINAL_WIDTH": "60"})
    assert res.exit_code == 0 and max(len(ln) for ln in res.stdout.splitlines()) <= 60


# ---- small printing rules -------------------------------------------------------------------

def test_status_prints_its_name_and_formats_its_value_on_request():
    s = Status.FALLBACK_PLAN
    assert (str(s), f"{s}", "%s" % s, f"{s:>14}") == ("FALLBACK_PLAN",) * 3 + (" FALLBACK_PLAN",)
    assert (f"{s:d}", "%d" % s, f"{s:03d}", int(s)) == ("2", "2", "002", 2)
    assert s == 2 and Status(2) is s


def test_simulate_tables_print_a_dash_where_a_value_is_missing():
    from bankc.sim.metrics import format_table

    row = {"rms_error_deg": [1.0, float("nan"), 0.0], "rms_error_norm_deg": float("nan"),
           "rms_torque": [0.1, 0.2, float("inf")], "rms_torque_norm": float("inf"),
           "settling_time_max": float("nan"), "compute_ms_median": 0.01, "compute_ms_p99": 0.02}
    table = format_table({"SMC": row})
    assert "nan" not in table and "inf" not in table
    settle = next(ln for ln in table.splitlines() if ln.startswith("settle max"))
    assert settle.split()[-1] == "-"


def test_simulate_without_a_bank_suggests_a_command_that_works_outside_the_repo(tmp_path):
    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        res = runner.invoke(app, ["simulate", "--controllers", "mmpc"])
    finally:
        os.chdir(old)
    assert res.exit_code == 2
    advice = re.search(r"`(bankc build[^`]*)`", res.stderr)
    assert advice, res.stderr
    assert "examples/" not in advice.group(1)
    # the advised command runs as written in an empty folder (with the tiny config instead of
    # the embedded 100-model one, which takes a minute)
    words = advice.group(1).split()[1:]
    os.chdir(tmp_path)
    try:
        built = runner.invoke(app, ["-q", words[0], str(_tiny_config(tmp_path)), *words[1:]])
    finally:
        os.chdir(old)
    assert built.exit_code == 0, built.output
    assert (tmp_path / "paper.h5").is_file()
