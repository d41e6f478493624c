"""``bankc export`` (CLI), the export folder, the rendering of numbers, the modes it runs."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from stress.export_equality import ROOT
from typer.testing import CliRunner

from bankc.cli import app
from bankc.errors import BankcValueError
from bankc.export import export_bank
from bankc.export.constants import real_literal
from bankc.export.readme import example
from bankc.runtime import load_bank

TUNED = ROOT / "banks" / "tuned.h5"


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_real_literal_reads_back_exactly(v):
    assert float(real_literal(v)) == v


def test_cli_writes_the_library_and_prints_the_footprint(tmp_path):
    out = tmp_path / "c"
    res = CliRunner().invoke(app, ["export", str(TUNED), "-o", str(out), "--precision", "single",
                                   "--prefix", "quad1", "--mode", "moves", "--no-measure"])
    assert res.exit_code == 0, res.output
    bank = load_bank(TUNED)
    assert bank.content_digest in res.output and "flash, bank data" in res.output
    names = {p.name for p in out.iterdir()}
    assert names == {"quad1.h", "quad1.c", "quad1_data.h", "quad1_data.c", "example.c", "Makefile", "README.md"}
    header = (out / "quad1.h").read_text()
    assert "typedef float quad1_real;" in header and bank.content_digest in header
    assert "bkc" not in "".join(p.read_text() for p in out.glob("quad1*"))  # the prefix everywhere


def _array(text: str, prefix: str, name: str) -> np.ndarray:
    body = re.search(rf"const {prefix}_real {prefix}_{name}(\[\d+\])+ = \{{(.*?)\n\}};", text, re.S).group(2)
    return np.array([float(v) for v in re.findall(r"[-+0-9.eE]+(?=[,\s])", body + " ")])


def test_exported_arrays_are_the_runtimes_numbers(tmp_path):
    """The const initializers, parsed back from the C text, are the Python runtime's numbers
    bit for bit: each controller's gain K = -H^-1 F, its K0, and R^-1 of its Hessian (the
    packed upper triangle), checked against an independent Cholesky inverse."""
    from bankc.runtime import MMPC

    ex = export_bank(TUNED, tmp_path, prefix="t", mode="moves")
    text = (ex.directory / "t_data.c").read_text()
    bank = load_bank(TUNED)
    ctl = MMPC(bank)
    assert np.array_equal(_array(text, "t", "K"), np.ravel([w.K for w in ctl.workspaces]))
    assert np.array_equal(_array(text, "t", "K0"), bank.K0.ravel())
    rinv = _array(text, "t", "rinv").reshape(bank.n_controllers, -1)
    n = 3 * bank.n_blocks
    for c in (0, bank.n_controllers - 1):
        Rinv = np.zeros((n, n))
        Rinv[np.triu_indices(n)] = rinv[c]
        # H = R'R with R upper triangular, so H^-1 = R^-1 R^-T
        np.testing.assert_allclose(Rinv @ Rinv.T, np.linalg.inv(bank.H[c]), rtol=1e-9, atol=1e-12)
    assert ex.data_bytes == sum(ex.data_breakdown.values())


def test_a_mode_the_library_does_not_run_is_one_line_naming_it(tmp_path):
    """The committed banks' mode "models" re-condenses the QP at every switch step: refused,
    saying which modes the library runs and what to pass; nothing written."""
    res = CliRunner().invoke(app, ["export", str(TUNED), "-o", str(tmp_path / "c"), "--no-measure"])
    assert res.exit_code == 2
    assert "'models'" in res.output and "--mode moves" in res.output and len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()
    res = CliRunner().invoke(app, ["export", str(TUNED), "-o", str(tmp_path / "c"), "--mode", "weights",
                                   "--no-measure"])  # per-controller P (DARE): weights blends P
    assert res.exit_code == 2 and "'weights'" in res.output


@pytest.mark.parametrize("args,message", [
    (["--prefix", "my-bank"], "prefix"),
    (["--precision", "quad"], "precision"),
    (["--mode", "fast"], "mode"),
])
def test_cli_bad_options_exit_2(tmp_path, args, message):
    res = CliRunner().invoke(app, ["export", str(TUNED), "-o", str(tmp_path / "c"), "--no-measure",
                                   "--mode", "moves", *args])
    assert res.exit_code == 2 and message in res.output


def test_cli_untrustworthy_bank_exits_2(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    res = CliRunner().invoke(app, ["export", str(bad), "-o", str(tmp_path / "c"), "--no-measure"])
    assert res.exit_code == 2 and "not an HDF5 file" in res.output


def test_prefix_is_checked_before_anything_is_written(tmp_path):
    with pytest.raises(BankcValueError, match="prefix"):
        export_bank(TUNED, tmp_path / "c", prefix="1x")
    assert not (tmp_path / "c").exists()


def test_docs_example_is_the_one_the_suite_runs():
    """The example of docs/c-export.md ("Flight code in C") is the example program that
    tests/test_export_c.py compiles and runs."""
    text = (ROOT / "docs" / "c-export.md").read_text(encoding="utf-8")
    assert text.startswith("# Flight code in C\n")
    blocks = re.findall(r"```c\n(.*?)```", text, re.S)
    assert len(blocks) == 1 and blocks[0] == example("tuned")


def _export(out, *extra):
    return CliRunner().invoke(app, ["export", str(TUNED), "-o", str(out), "--mode", "moves", "--no-measure",
                                    *map(str, extra)])


def _one_line(res) -> str:
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1, res.output
    return res.output


def test_an_output_that_is_a_file_is_one_line_and_stays_untouched(tmp_path):
    target = tmp_path / "existing"
    target.write_bytes(b"keep me")
    assert "is not a folder" in _one_line(_export(target))
    assert target.read_bytes() == b"keep me"


def test_a_folder_holding_other_files_is_refused_and_left_as_it_was(tmp_path):
    """Another prefix's library (or anything else) is never mixed with this one."""
    out = tmp_path / "c"
    assert _export(out, "--prefix", "alpha").exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    line = _one_line(_export(out, "--prefix", "beta"))
    assert "alpha.c" in line and "'beta'" in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _export(out, "--prefix", "alpha").exit_code == 0  # its own library is replaced


def test_a_missing_parent_folder_is_refused_and_nothing_created(tmp_path):
    out = tmp_path / "missing" / "deeper" / "c"
    assert "does not exist" in _one_line(_export(out))
    assert not (tmp_path / "missing").exists()
