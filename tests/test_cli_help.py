"""What the help and the messages show a user: arguments by name, flags without a value,
every choice of an option, step times in the docs' unit, values as the user types them
(never a Python repr)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import click
import h5py
import pytest
import typer.main
from typer.testing import CliRunner

from bankc.cli import app

ROOT = Path(__file__).resolve().parents[1]
ROOT_GROUP = typer.main.get_command(app)
COMMANDS = sorted(ROOT_GROUP.commands)
#: Wide enough for one line per help row. Not TERMINAL_WIDTH: typer reads that once, when its
#: help renderer is first imported, and would keep it for every later test.
WIDE = {"COLUMNS": "1000"}

runner = CliRunner()


def _help(command: list[str]) -> str:
    res = runner.invoke(app, command + ["--help"], env=WIDE)
    assert res.exit_code == 0, res.output
    return res.stdout


def _usage(text: str) -> str:
    return next(ln for ln in text.splitlines() if "Usage:" in ln)


@pytest.mark.parametrize("name", COMMANDS)
def test_usage_names_each_argument_in_capitals_as_click_does(name):
    """``Usage: bankc inspect [OPTIONS] BANK``: the argument's name in capitals, optional ones
    in brackets, repeated ones with '...' (click's own convention, and the docs'), never a
    set-like ``{bank}``."""
    usage = _usage(_help([name]))
    assert not re.search(r"\{\w+\}", usage), usage
    for p in ROOT_GROUP.commands[name].params:
        if isinstance(p, click.Argument):
            shown = p.name.upper() + ("..." if p.nargs != 1 else "")
            assert (shown if p.required else f"[{shown}]") in usage.split(), (usage, p.name)


@pytest.mark.parametrize("command", [[]] + [[c] for c in COMMANDS])
def test_flags_show_no_value_and_options_with_a_value_do(command):
    """A flag takes no value, so its help row shows no type; an option that takes one shows
    what it takes."""
    text = _help(command)
    cmd = ROOT_GROUP if not command else ROOT_GROUP.commands[command[0]]
    rows = {ln.split()[1]: ln for ln in text.splitlines() if re.match(r"^\W+--[\w-]+", ln)}
    assert "<bool>" not in text
    for p in cmd.params:
        if isinstance(p, click.Option) and p.opts[0].startswith("--") and not p.hidden:
            row = rows[p.opts[0]]
            if p.is_flag:
                assert "<" not in row.split(p.opts[-1] if len(p.opts) > 1 else p.opts[0], 1)[1].split()[0], row
            else:
                assert re.search(r"<\w+>|[A-Z]{2,}", row), row


def test_method_help_names_every_reduction_method_of_the_config_schema():
    schema = json.loads((ROOT / "schemas" / "build-config.schema.json").read_text("utf-8"))
    methods = schema["properties"]["reduction"]["properties"]["method"]["enum"]
    row = next(ln for ln in _help(["build"]).splitlines() if "--method" in ln)
    assert methods and all(re.search(rf"\b{m}\b", row) for m in methods), (methods, row)


def test_simulate_table_gives_step_times_in_microseconds():
    """The docs quote step times in us; the table does too (the JSON keeps its ms keys)."""
    from bankc.sim.metrics import format_table

    row = {"rms_error_deg": [1.0, 1.0, 1.0], "rms_error_norm_deg": 1.0, "rms_torque": [0.1] * 3,
           "rms_torque_norm": 0.1, "compute_ms_median": 0.0125, "compute_ms_p99": 0.04}
    lines = format_table({"MMPC": row}).splitlines()
    assert next(ln for ln in lines if ln.startswith("step median")).split() == ["step", "median", "[us]", "12.5"]
    assert next(ln for ln in lines if ln.startswith("step p99")).split() == ["step", "p99", "[us]", "40"]


def test_a_bad_choice_is_listed_as_typed_not_as_a_python_list(tmp_path):
    res = runner.invoke(app, ["build", "-o", str(tmp_path / "b.h5"), "--solver", "lmi"])
    assert res.exit_code == 2
    assert "must be one of sdp, hamiltonian, got 'lmi'" in res.stderr, res.stderr
    assert "[" not in res.stderr.split("must be one of", 1)[1], res.stderr


def test_a_file_without_a_format_attribute_is_described_not_shown_as_none(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f["x"] = 1.0
    for args in (["inspect", str(path)], ["inspect", str(path), "--validate"]):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, res.output
        assert "None" not in res.stderr, res.stderr
        assert "not a bankc bank: it has no root attribute 'format'" in res.stderr, res.stderr


@pytest.mark.parametrize("call, words", [
    (lambda: __import__("bankc.runtime", fromlist=["MMPC"]).MMPC(_bank(), mode="blend"), "weights, models, moves"),
    (lambda: __import__("bankc.runtime", fromlist=["MMPC"]).MMPC(_bank(), solver="osqp"), "bankc, clarabel, daqp"),
])
def test_choice_errors_list_the_choices_as_words_not_a_python_list(call, words):
    with pytest.raises(ValueError) as exc:
        call()
    assert words in str(exc.value) and "[" not in str(exc.value) and "(" not in str(exc.value).split("got")[0]


def test_an_unknown_export_precision_lists_the_choices_as_words(tmp_path):
    from bankc.errors import BankcValueError
    from bankc.export import export_bank

    with pytest.raises(BankcValueError, match=r"one of double, single, got 'half'$"):
        export_bank(_bank(), tmp_path / "c", precision="half")


def _bank():
    from bankc.runtime import load_bank

    return load_bank(ROOT / "banks" / "tuned.h5")


def test_every_option_of_every_command_is_in_the_cli_reference():
    """docs/cli.md names each option (its long form, or the short one it shows in a synopsis),
    so a flag such as export's --measure cannot go missing from the reference again."""
    doc = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    missing = []
    for name, sub in ROOT_GROUP.commands.items():
        for p in sub.params:
            forms = [o for o in [*p.opts, *getattr(p, "secondary_opts", [])] if o.startswith("-")]
            if forms and "--help" not in forms and not any(re.search(rf"{re.escape(o)}\b", doc) for o in forms):
                missing.append(f"{name} {'/'.join(forms)}")
    assert not missing, missing
